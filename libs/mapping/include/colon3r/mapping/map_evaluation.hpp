// Map quality against ground truth (simulator sequences, C3VD): the trajectory's absolute error
// after a Sim(3) alignment, the chamfer distance of the fused cloud to the ground-truth surface
// the camera saw, and the coverage of that surface. What `colon3r eval-map` prints.
//
//   ASSIGN_OR_RETURN(FusedCloud cloud, ReadPointCloudPly(dir + "/map.ply"));
//   ASSIGN_OR_RETURN(auto trajectory, ReadTumTrajectory(dir + "/trajectory.txt"));
//   ASSIGN_OR_RETURN(MapQuality q, EvaluateMap(cloud, trajectory, sequence, {}));
//
// Method.
//  1. Association: every trajectory camera is matched to the ground-truth frame whose timestamp
//     is nearest, when within `timestamp_tolerance_s` (GT frame timestamps: see MapGroundTruth).
//  2. Alignment: gt_from_map = Umeyama with scale (geometry::Umeyama) of the matched map camera
//     centres onto the ground-truth camera centres (world, cm). The map's scale is arbitrary
//     (the first window's), so only a similarity is meaningful.
//  3. ATE (cm) = RMSE over matched frames of |gt_from_map(c_map) - c_gt|.
//  4. The ground-truth surface is the surface the camera SAW: the GT depth (valid pixels) of every
//     frame unprojected with the GT camera and pose into world, voxel-downsampled (centroid per
//     voxel of `gt_sample_voxel_cm`). Not the simulator's / C3VD's mesh: it spans the whole lumen,
//     far beyond the field of view of the frames, and a map can only be complete where the camera
//     looked; the voxel grid gives every surface patch one vote whatever its distance to the
//     camera (near walls are seen by many more pixels).
//  5. With the cloud mapped by gt_from_map: accuracy = mean nearest-neighbour distance map -> GT,
//     completeness = mean nearest-neighbour distance GT -> map, chamfer = (accuracy +
//     completeness) / 2 (cm), coverage = fraction of GT samples with a map point within
//     `coverage_threshold_cm` (2 mm by default, the definition).
// Nearest neighbours are exact (k-d trees, nanoflann). Not thread-safe across shared builders;
// EvaluateMap itself is a pure function.
#pragma once

#include <Eigen/Core>

#include <cstdint>
#include <string>
#include <unordered_map>
#include <vector>

#include "colon3r/core/status.hpp"
#include "colon3r/data/sequence.hpp"
#include "colon3r/geometry/se3.hpp"
#include "colon3r/mapping/global_map.hpp"

namespace colon3r::mapping {

struct MapEvalOptions {
  double coverage_threshold_cm = 0.2;    // a GT sample is covered within this distance (> 0)
  double gt_sample_voxel_cm = 0.1;       // voxel edge of the GT surface samples (> 0)
  double timestamp_tolerance_s = 0.005;  // largest |t_map - t_gt| of a match (>= 0)
  // Timestamp of GT frame i when the sequence has no timestamps_s (C3VD, SimCol3D): i times this
  // (> 0). 1: the frame index, what `colon3r reconstruct` and the mapper write for such sources.
  double gt_frame_period_s = 1.0;
  int min_matched_frames = 3;  // fewer matches: FailedPrecondition (>= 3, Umeyama's minimum)

  // InvalidArgument "<field> = <value>: <constraint>" for the first violated constraint.
  Status Validate() const;
};

// A sequence's ground truth reduced to what map quality needs (a few MB for any sequence).
struct MapGroundTruth {
  std::string sequence;
  std::vector<double> timestamps_s;             // [F] per frame (see gt_frame_period_s)
  std::vector<Eigen::Vector3d> camera_centres;  // [F] world, cm
  Eigen::Matrix3Xd surface;                     // [3,M] seen-surface samples, world, cm
};

// Accumulates MapGroundTruth over consecutive chunks of one sequence (read with a FrameRange),
// so that a long full-resolution sequence never has to be in memory at once.
class MapGroundTruthBuilder {
 public:
  MapGroundTruthBuilder(double voxel_cm, double frame_period_s);

  // Appends frames; their indices continue from the previous chunk's. FailedPrecondition when
  // the chunk lacks depth or poses, InvalidArgument (naming the frame) for inconsistent sizes or
  // a camera that cannot unproject (unknown calibration).
  Status Add(const data::Sequence& frames);
  int64_t frames() const { return static_cast<int64_t>(timestamps_.size()); }
  // The samples sorted by voxel (deterministic).
  MapGroundTruth Build(std::string sequence) const;

 private:
  struct Voxel {
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    int64_t count = 0;
  };
  double voxel_cm_, frame_period_s_;
  std::vector<double> timestamps_;
  std::vector<Eigen::Vector3d> centres_;
  std::unordered_map<uint64_t, Voxel> voxels_;
};

// Builds MapGroundTruth of a whole in-memory sequence (errors of MapGroundTruthBuilder::Add).
Result<MapGroundTruth> BuildMapGroundTruth(const data::Sequence& sequence, double voxel_cm,
                                           double frame_period_s = 1.0);

struct MapQuality {
  double ate_cm = 0;              // RMSE of the aligned camera centres
  double ate_max_cm = 0;          // largest aligned centre error
  double chamfer_cm = 0;          // (accuracy + completeness) / 2
  double accuracy_cm = 0;         // mean NN distance map -> GT (aligned map)
  double completeness_cm = 0;     // mean NN distance GT -> map
  double coverage = 0;            // fraction of GT samples within coverage_threshold_cm, [0, 1]
  int64_t frames_matched = 0;     // trajectory cameras associated with a GT frame
  int64_t trajectory_frames = 0;  // cameras in the trajectory
  int64_t gt_frames = 0;          // frames of the GT sequence
  int64_t map_points = 0;
  int64_t gt_points = 0;       // GT surface samples
  geometry::Sim3 gt_from_map;  // the alignment (map units -> world cm); s = cm per map unit
};

// The evaluation of the Method above. InvalidArgument for invalid options, an empty cloud or a
// cloud that is not [N,3]; FailedPrecondition when fewer than min_matched_frames cameras match
// a GT frame (naming both timestamp ranges) or the GT surface is empty; Umeyama's errors for
// degenerate (coincident / collinear) centres.
Result<MapQuality> EvaluateMap(const FusedCloud& cloud, const std::vector<FramePose>& trajectory,
                               const MapGroundTruth& ground_truth, const MapEvalOptions& options);
// The same on a sequence with ground truth (depth, valid, poses, camera).
Result<MapQuality> EvaluateMap(const FusedCloud& cloud, const std::vector<FramePose>& trajectory,
                               const data::Sequence& ground_truth, const MapEvalOptions& options);

}  // namespace colon3r::mapping
