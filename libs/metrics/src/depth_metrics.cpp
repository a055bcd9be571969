#include "colon3r/metrics/depth_metrics.hpp"

#include "tensor_checks.hpp"

namespace colon3r::metrics {

Result<DepthMetrics> ComputeDepthMetrics(const at::Tensor& pred_depth, const at::Tensor& gt_depth,
                                         const at::Tensor& gt_valid) {
  const std::string where = "ComputeDepthMetrics";
  RETURN_IF_ERROR(internal::CheckRank(where, pred_depth, "pred_depth", 3, "[S,H,W]"));
  RETURN_IF_ERROR(
      internal::CheckSizes(where, gt_depth, "gt_depth", pred_depth.sizes(), "like pred_depth"));
  ASSIGN_OR_RETURN(at::Tensor valid, internal::ValidMask(where, gt_valid, "gt_valid",
                                                         pred_depth.sizes(), "like pred_depth"));
  const at::Tensor pred = pred_depth.to(at::kCPU, at::kDouble);
  const at::Tensor gt = gt_depth.to(at::kCPU, at::kDouble);
  valid = valid & at::isfinite(gt) & (gt > 0);
  const int64_t n = valid.sum().item<int64_t>();
  if (n == 0) {
    return InvalidArgumentError(where +
                                ": no valid pixel in the window (gt_valid set and gt_depth "
                                "finite and > 0), shape " +
                                internal::ShapeOf(pred_depth));
  }
  const at::Tensor d = pred.masked_select(valid);
  const at::Tensor g = gt.masked_select(valid);
  DepthMetrics out;
  out.valid_pixels = n;
  out.abs_rel = ((d - g).abs() / g).mean().item<double>();
  // Restricting to finite d > 0 first keeps d*/d finite, so such pixels fail instead of
  // producing NaN comparisons.
  const at::Tensor usable = at::isfinite(d) & (d > 0);
  const at::Tensor ratio = at::maximum(d / g, g / d);
  const at::Tensor accurate = usable & (ratio < kDelta1Threshold);
  out.delta1 = static_cast<double>(accurate.sum().item<int64_t>()) / static_cast<double>(n);
  return out;
}

}  // namespace colon3r::metrics
