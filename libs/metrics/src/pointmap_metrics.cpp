#include "colon3r/metrics/pointmap_metrics.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "tensor_checks.hpp"

namespace colon3r::metrics {

Result<double> Percentile(std::vector<double> values, double q) {
  if (values.empty()) return InvalidArgumentError("Percentile: no values");
  if (!(q >= 0 && q <= 100)) {
    return InvalidArgumentError("Percentile: q = " + std::to_string(q) + ", expected [0,100]");
  }
  for (double v : values) {
    if (std::isnan(v)) return std::numeric_limits<double>::quiet_NaN();
  }
  std::sort(values.begin(), values.end());
  const double position = (q / 100.0) * static_cast<double>(values.size() - 1);
  const size_t below = static_cast<size_t>(std::floor(position));
  const size_t above = std::min(below + 1, values.size() - 1);
  const double t = position - static_cast<double>(below);
  const double a = values[below];
  const double b = values[above];
  // numpy's _lerp: interpolate from the nearer end so that t = 1 gives b exactly.
  return t >= 0.5 ? b - (b - a) * (1.0 - t) : a + (b - a) * t;
}

Result<PointmapMetrics> ComputePointmapMetrics(const at::Tensor& pred_points,
                                               const at::Tensor& gt_points,
                                               const at::Tensor& gt_valid) {
  const std::string where = "ComputePointmapMetrics";
  RETURN_IF_ERROR(internal::CheckRank(where, pred_points, "pred_points", 4, "[S,H,W,3]"));
  if (pred_points.size(3) != 3) {
    return InvalidArgumentError(where + ": pred_points has shape " +
                                internal::ShapeOf(pred_points) + ", expected [S,H,W,3]");
  }
  RETURN_IF_ERROR(
      internal::CheckSizes(where, gt_points, "gt_points", pred_points.sizes(), "like pred_points"));
  const at::IntArrayRef pixel_sizes = pred_points.sizes().slice(0, 3);
  ASSIGN_OR_RETURN(at::Tensor valid, internal::ValidMask(where, gt_valid, "gt_valid", pixel_sizes,
                                                         "like pred_points[...,0]"));
  const at::Tensor pred = pred_points.to(at::kCPU, at::kDouble);
  const at::Tensor gt = gt_points.to(at::kCPU, at::kDouble);
  valid = valid & at::isfinite(gt).all(-1);
  const int64_t n = valid.sum().item<int64_t>();
  if (n == 0) {
    return InvalidArgumentError(where +
                                ": no valid pixel in the window (gt_valid set and gt_points "
                                "finite), shape " +
                                internal::ShapeOf(pred_points));
  }
  const at::Tensor valid3 = valid.unsqueeze(-1).expand_as(pred);
  const at::Tensor p = pred.masked_select(valid3).view({n, 3});
  const at::Tensor g = gt.masked_select(valid3).view({n, 3});
  PointmapMetrics out;
  out.valid_pixels = n;
  out.pred_scale = p.pow(2).sum(-1).sqrt().mean().item<double>();
  out.gt_scale = g.pow(2).sum(-1).sqrt().mean().item<double>();
  if (!(std::isfinite(out.gt_scale) && out.gt_scale > 0)) {
    return InvalidArgumentError(where + ": gt_points have mean distance " +
                                std::to_string(out.gt_scale) +
                                " to the origin over the valid pixels, expected finite and > 0");
  }
  const at::Tensor distance =
      (p / out.pred_scale - g / out.gt_scale).pow(2).sum(-1).sqrt().contiguous();
  out.l2_mean = distance.mean().item<double>();
  const double* begin = distance.data_ptr<double>();
  ASSIGN_OR_RETURN(out.l2_p95, Percentile(std::vector<double>(begin, begin + n), 95.0));
  return out;
}

}  // namespace colon3r::metrics
