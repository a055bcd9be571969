// Pointmap accuracy of one evaluation window, METHOD.md §6: mean and 95th-percentile Euclidean
// error between scale-normalised predicted and ground-truth pointmaps in the first camera's frame.
#pragma once

#include <ATen/ATen.h>

#include <cstdint>
#include <vector>

#include "colon3r/core/status.hpp"

namespace colon3r::metrics {

struct PointmapMetrics {
  double l2_mean = 0;        // mean ||P_hat - P*_hat|| over valid pixels (unitless)
  double l2_p95 = 0;         // 95th percentile of the same distances (numpy's linear rule)
  double pred_scale = 0;     // mean ||P|| of the prediction over valid pixels (its unit)
  double gt_scale = 0;       // mean ||P*|| of the ground truth over valid pixels (cm)
  int64_t valid_pixels = 0;  // number of pixels pooled
};

// Normalised pointmap error for one window of S frames, pooled over all valid pixels of all frames.
// Each pointmap is divided by its own mean distance to the origin (the first camera's centre) over
// the valid pixels: P_hat = P / mean_valid ||P||, P*_hat = P* / mean_valid ||P*||. The result is
// therefore invariant to a global scale of either pointmap.
//
//   pred_points [S,H,W,3]  predicted pointmap, first-camera frame (OpenCV axes)
//   gt_points   [S,H,W,3]  ground-truth pointmap, same frame
//   gt_valid    [S,H,W]    bool or uint8 (non-zero = valid); undefined = all valid
//
// Any floating dtype; computed in float64. A pixel is valid when gt_valid is set AND all three
// coordinates of P* are finite. The prediction is never masked: non-finite predicted points (or a
// prediction whose mean distance is 0) make the result NaN rather than being dropped.
//
// Errors: InvalidArgument naming the tensor and the expected shape for a shape mismatch; for a
// window without valid pixels; and for a ground truth whose mean distance over the valid pixels is
// not finite and > 0 (normalisation undefined).
Result<PointmapMetrics> ComputePointmapMetrics(const at::Tensor& pred_points,
                                               const at::Tensor& gt_points,
                                               const at::Tensor& gt_valid = at::Tensor());

// The q-th percentile (q in [0,100]) of `values` with numpy's default ("linear") rule:
// position p = q/100 * (n-1) in the sorted values, linearly interpolated between the neighbours
// floor(p) and floor(p)+1. NaN when any value is NaN (as numpy). InvalidArgument when `values` is
// empty or q is outside [0,100].
Result<double> Percentile(std::vector<double> values, double q);

}  // namespace colon3r::metrics
