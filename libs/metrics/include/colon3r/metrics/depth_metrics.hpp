// Depth accuracy of one evaluation window, METHOD.md §6: AbsRel and delta_1 against ground truth,
// without any scale alignment (the paper evaluates metric depth as predicted).
#pragma once

#include <ATen/ATen.h>

#include <cstdint>

#include "colon3r/core/status.hpp"

namespace colon3r::metrics {

// delta_1 counts a pixel as accurate when max(d/d*, d*/d) < kDelta1Threshold.
inline constexpr double kDelta1Threshold = 1.25;

struct DepthMetrics {
  double abs_rel = 0;        // mean |d - d*| / d*
  double delta1 = 0;         // fraction in [0,1] of pixels with max(d/d*, d*/d) < 1.25
  int64_t valid_pixels = 0;  // number of pixels the means pool over
};

// AbsRel and delta_1 of predicted depth against ground truth for one window of S frames, pooled
// over all valid pixels of all frames (not averaged per frame first).
//
//   pred_depth [S,H,W]  predicted camera-axis depth d (same unit as the ground truth, cm)
//   gt_depth   [S,H,W]  ground-truth camera-axis depth d*
//   gt_valid   [S,H,W]  bool or uint8 (non-zero = valid) ground-truth mask; undefined = all valid
//
// Any floating or integer dtype; computed in float64. A pixel is valid when gt_valid is set AND d*
// is finite AND d* > 0. The prediction is never masked: a non-positive or non-finite d at a valid
// pixel counts as a delta_1 failure, and its AbsRel term uses the value as is (so d = 0 adds 1,
// and a NaN or infinite d makes AbsRel NaN or infinite) — a broken prediction shows in the numbers
// rather than being silently dropped.
//
// Errors: InvalidArgument naming the tensor and the expected shape when shapes disagree or are not
// [S,H,W]; InvalidArgument when the window has no valid pixel.
Result<DepthMetrics> ComputeDepthMetrics(const at::Tensor& pred_depth, const at::Tensor& gt_depth,
                                         const at::Tensor& gt_valid = at::Tensor());

}  // namespace colon3r::metrics
