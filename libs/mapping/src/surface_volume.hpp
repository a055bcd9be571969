// The map's surface (private to colon3r::mapping): TSDF fusion of the windows' predicted depth
// (Curless & Levoy 1996) and marching cubes, by Open3D's ScalableTSDFVolume where the build has
// Open3D (surface_open3d.cpp, the only file that includes Open3D). Without it every call is a
// no-op and Extract() gives std::nullopt.
#pragma once

#include <ATen/Tensor.h>
#include <Eigen/Core>

#include <memory>
#include <optional>

#include "colon3r/geometry/se3.hpp"
#include "colon3r/mapping/global_map.hpp"

namespace colon3r::mapping {

class SurfaceVolume {
 public:
  // True when built with Open3D.
  static bool Available();

  // Voxel edge and truncation distance in map units (cm at the first window's scale).
  SurfaceVolume(double voxel_cm, double truncation_cm);
  ~SurfaceVolume();
  SurfaceVolume(SurfaceVolume&&) noexcept;
  SurfaceVolume& operator=(SurfaceVolume&&) noexcept;

  // One frame: depth [H,W] float32 (camera-axis z in the window's units; <= 0 or non-finite =
  // no measurement), colours [H,W,3] uint8 RGB, pinhole `intrinsics` (pixels) and the camera's
  // pose in the map as a similarity (its scale multiplies the depth).
  void Integrate(const at::Tensor& depth, const at::Tensor& colors,
                 const Eigen::Matrix3d& intrinsics, const geometry::Sim3& map_from_camera);

  // Marching cubes of the volume (map frame); std::nullopt without Open3D or before any frame.
  std::optional<GlobalMap::Mesh> Extract() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace colon3r::mapping
