// The global map: overlapping windows of one sequence chained by robust Sim(3)s into one frame
// (the first window's), their cameras composed into a trajectory, their confident points fused
// into a bounded voxel grid. Fed by colon3r-mapper (live windows) and `colon3r reconstruct`
// (a dataset's windows); both write the same files with WriteMap (map_io.hpp).
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <ATen/Tensor.h>
#include <Eigen/Core>

#include "colon3r/core/status.hpp"
#include "colon3r/geometry/se3.hpp"

namespace colon3r::config {
class MapConfig;
}

namespace colon3r::mapping {

// MapConfig (idl/mapping_config.proto) as plain values; `window_frames` from window.frames.
struct MapOptions {
  int window_frames = 8;
  int stride = 4;
  double confidence_quantile = 0.5;
  double voxel_cm = 0.1;
  int64_t max_points = 2000000;
  int ransac_iterations = 128;
  double inlier_fraction = 0.05;
  int min_correspondences = 64;
  int max_correspondences = 4096;
  bool surface = true;
  double tsdf_voxel_cm = 0.15;
  double tsdf_truncation_cm = 0.6;
  uint64_t seed = 0;  // RANSAC sampling (deterministic)
  static MapOptions FromConfig(const config::MapConfig& config, int window_frames, uint64_t seed);
  // The stride in frames (stride 0 = half a window, at least 1).
  int EffectiveStride() const;
  // InvalidArgument naming the field and the violated constraint (the same as the configuration's
  // map block: config.cpp).
  Status Validate() const;
};

// One window's prediction in its own frame (first camera = identity), CPU. Frame ids are the
// frames' indices in their sequence, strictly increasing; consecutive windows share frame ids.
// A map holds one sequence: every window of a GlobalMap has the first window's `sequence`.
struct WindowPrediction {
  std::string sequence;
  std::vector<int64_t> frame_ids;  // [S]
  std::vector<double> timestamps;  // [S] seconds (TUM timestamps)
  at::Tensor points;               // [S,H,W,3] float32, window frame
  at::Tensor confidence;           // [S,H,W] float32, point confidence (> 1)
  at::Tensor colors;               // [S,H,W,3] uint8 RGB
  at::Tensor extrinsics;           // [S,3,4] float32, window-frame-to-camera (OpenCV axes)
  at::Tensor intrinsics;           // [S,3,3] float32 (pixels of H x W)
  at::Tensor depth;                // [S,H,W] float32 camera-axis depth; undefined: none (no TSDF)
  int64_t teacher_version = 0;     // the weights that predicted it (MapSummary)
};

// A camera of the trajectory: camera-to-map as a similarity (the map's scale is the first
// window's; `pose.s` is the scale of the window the frame came from).
struct FramePose {
  int64_t frame_id = 0;
  double timestamp = 0;
  geometry::Sim3 map_from_camera;
  int fragment = 0;
};

// How one window joined the map.
struct ChainLink {
  int64_t window = 0;            // running window number
  bool new_fragment = false;     // no (or too few) shared inliers: placed at the last window's pose
  int correspondences = 0;       // shared-frame confident correspondences tried
  int inliers = 0;
  double residual_cm = 0;        // inlier RMS residual after the fit (map frame)
  geometry::Sim3 map_from_window;
};

struct MapSummary {
  int64_t frames = 0, windows = 0, points = 0, fragments = 0;
  Eigen::Vector3d extent_min = Eigen::Vector3d::Zero(), extent_max = Eigen::Vector3d::Zero();
  double drift_cm = 0;  // sum of the links' inlier RMS residuals: error accumulated along chains
  int64_t teacher_version = 0;
  double voxel_cm = 0;  // current fusion voxel edge (grows when the point bound is reached)
};

// The fused cloud: one point per occupied voxel, confidence-weighted mean position and colour.
struct FusedCloud {
  at::Tensor points;      // [N,3] float32 (map frame)
  at::Tensor colors;      // [N,3] uint8 RGB
  at::Tensor confidence;  // [N] float32: summed confidence weight of the voxel
};

// Not thread-safe: one thread adds windows; const methods may run concurrently with each other.
class GlobalMap {
 public:
  // COLON3R_CHECKs options.Validate() (configurations are validated when read).
  explicit GlobalMap(MapOptions options);
  ~GlobalMap();
  GlobalMap(GlobalMap&&) noexcept;
  GlobalMap& operator=(GlobalMap&&) noexcept;

  // Chains `window` to the previous one (Sim(3) on the confident points of their shared frames)
  // and fuses its confident points (and, with a surface, integrates its confident depth).
  // Correspondences: the same pixel of a shared frame where both windows are confident,
  // destination = the previous window's point in the map; at most max_correspondences, taken at
  // a constant step. Fewer than min_correspondences RANSAC inliers (or no shared frame) starts a
  // new fragment placed at the previous window's Sim(3) (a warning is logged). InvalidArgument
  // naming the field for bad shapes / dtypes, non-increasing frame ids or another sequence.
  Result<ChainLink> AddWindow(const WindowPrediction& window);

  const std::vector<ChainLink>& links() const;
  // Camera-to-map poses, one per frame id (the first window that saw the frame places it).
  std::vector<FramePose> Trajectory() const;
  FusedCloud Cloud() const;
  MapSummary Summary() const;
  const MapOptions& options() const;

  // True when this build has a surface (Open3D).
  static bool SurfaceSupported();
  // The surface mesh (TSDF of the windows' depth, marching cubes) when built with Open3D and
  // options().surface and a window had depth; std::nullopt otherwise. Extracted on each call.
  struct Mesh {
    at::Tensor vertices;  // [V,3] float32
    at::Tensor colors;    // [V,3] uint8
    at::Tensor faces;     // [F,3] int32
  };
  std::optional<Mesh> Surface() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace colon3r::mapping
