// Camera-pose accuracy of one evaluation window, METHOD.md §6: relative pose error (RPE) over the
// T-1 consecutive frame pairs, without alignment.
#pragma once

#include <ATen/ATen.h>

#include <cstdint>

#include "colon3r/core/status.hpp"

namespace colon3r::metrics {

struct PoseMetrics {
  double rpe_rot_deg = 0;  // mean rotation error over consecutive pairs, degrees
  double rpe_trans = 0;    // mean translation error over consecutive pairs, unit of the data (cm)
  int64_t pairs = 0;       // S - 1
};

// RPE of predicted against ground-truth camera poses for one window of S >= 2 frames.
//
//   pred_extrinsics [S,3,4] or [S,4,4]  world-to-camera [R|t] (X_cam = R X_world + t)
//   gt_extrinsics   same shape
//
// For each consecutive pair (i, i+1) and each of prediction and ground truth, the relative motion
// is X_rel = X_{i+1} X_i^{-1} (4x4 homogeneous; X_i^{-1} is the exact matrix inverse, equal to
// [R^T | -R^T t] for a rotation). Then
//   rotation error    = angle of R_gt_rel^T R_pred_rel = acos(clamp((trace - 1)/2, -1, 1)), in
//   degrees translation error = || t_pred_rel - t_gt_rel ||
// and both are averaged over the S-1 pairs. Computed in float64 from any floating dtype.
//
// Errors: InvalidArgument naming the tensor and the expected shape when shapes disagree, are not
// [S,3,4] / [S,4,4], or S < 2.
Result<PoseMetrics> ComputeRelativePoseError(const at::Tensor& pred_extrinsics,
                                             const at::Tensor& gt_extrinsics);

}  // namespace colon3r::metrics
