#include "colon3r/metrics/pose_metrics.hpp"

#include <cmath>

#include "tensor_checks.hpp"

namespace colon3r::metrics {
namespace {

constexpr double kPi = 3.14159265358979323846;

Status CheckExtrinsics(const std::string& where, const at::Tensor& t, const std::string& name) {
  RETURN_IF_ERROR(internal::CheckRank(where, t, name, 3, "[S,3,4] or [S,4,4]"));
  if (!((t.size(1) == 3 || t.size(1) == 4) && t.size(2) == 4)) {
    return InvalidArgumentError(where + ": " + name + " has shape " + internal::ShapeOf(t) +
                                ", expected [S,3,4] or [S,4,4]");
  }
  return OkStatus();
}

// [S,3,4] or [S,4,4] -> [S,4,4] float64 with bottom row [0,0,0,1].
Result<at::Tensor> Homogeneous(const std::string& where, const at::Tensor& t,
                               const std::string& name) {
  at::Tensor x = t.to(at::kCPU, at::kDouble);
  at::Tensor bottom = at::zeros({x.size(0), 1, 4}, x.options());
  bottom.select(2, 3).fill_(1.0);
  if (x.size(1) == 4) {
    const double deviation = (x.narrow(1, 3, 1) - bottom).abs().max().item<double>();
    if (!(deviation <= 1e-6)) {
      return InvalidArgumentError(where + ": " + name +
                                  " is [S,4,4] but a bottom row is not [0,0,0,1] (deviation " +
                                  std::to_string(deviation) + ")");
    }
    return x;
  }
  return at::cat({x, bottom}, 1);
}

}  // namespace

Result<PoseMetrics> ComputeRelativePoseError(const at::Tensor& pred_extrinsics,
                                             const at::Tensor& gt_extrinsics) {
  const std::string where = "ComputeRelativePoseError";
  RETURN_IF_ERROR(CheckExtrinsics(where, pred_extrinsics, "pred_extrinsics"));
  RETURN_IF_ERROR(internal::CheckSizes(where, gt_extrinsics, "gt_extrinsics",
                                       pred_extrinsics.sizes(), "like pred_extrinsics"));
  const int64_t frames = pred_extrinsics.size(0);
  if (frames < 2) {
    return InvalidArgumentError(where + ": pred_extrinsics has shape " +
                                internal::ShapeOf(pred_extrinsics) +
                                ", expected S >= 2 frames for consecutive pairs");
  }
  ASSIGN_OR_RETURN(const at::Tensor pred, Homogeneous(where, pred_extrinsics, "pred_extrinsics"));
  ASSIGN_OR_RETURN(const at::Tensor gt, Homogeneous(where, gt_extrinsics, "gt_extrinsics"));
  const int64_t pairs = frames - 1;
  // X_rel = X_{i+1} X_i^{-1} for world-to-camera poses: the motion from camera i to camera i+1.
  const at::Tensor pred_rel =
      at::matmul(pred.narrow(0, 1, pairs), at::linalg_inv(pred.narrow(0, 0, pairs)));
  const at::Tensor gt_rel =
      at::matmul(gt.narrow(0, 1, pairs), at::linalg_inv(gt.narrow(0, 0, pairs)));
  const at::Tensor r_pred = pred_rel.narrow(1, 0, 3).narrow(2, 0, 3);
  const at::Tensor r_gt = gt_rel.narrow(1, 0, 3).narrow(2, 0, 3);
  const at::Tensor t_pred = pred_rel.narrow(1, 0, 3).select(2, 3);
  const at::Tensor t_gt = gt_rel.narrow(1, 0, 3).select(2, 3);

  const at::Tensor error_rotation = at::matmul(r_gt.transpose(1, 2), r_pred);
  const at::Tensor trace = error_rotation.diagonal(0, 1, 2).sum(-1);
  const at::Tensor angle_deg = at::acos(at::clamp((trace - 1.0) / 2.0, -1.0, 1.0)) * (180.0 / kPi);
  const at::Tensor translation = (t_pred - t_gt).pow(2).sum(-1).sqrt();

  PoseMetrics out;
  out.pairs = pairs;
  out.rpe_rot_deg = angle_deg.mean().item<double>();
  out.rpe_trans = translation.mean().item<double>();
  return out;
}

}  // namespace colon3r::metrics
