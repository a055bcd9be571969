#include "colon3r/training/vggt_normalization.hpp"

#include <cstdint>
#include <vector>

#include "tensor_shape.hpp"

namespace colon3r::training {
namespace {

using internal::CheckFloating;
using internal::CheckShape;

// NaN/Inf -> 0 (upstream check_and_fix_inf_nan with hard_max=None).
at::Tensor ZeroNonFinite(const at::Tensor& x) {
  return at::where(at::isfinite(x), x, at::zeros_like(x));
}

}  // namespace

Result<VggtNormalizedBatch> NormalizeVggtBatch(const VggtBatch& batch) {
  RETURN_IF_ERROR(CheckShape(batch.extrinsics, "batch.extrinsics", "[B,S,3,4]", {-1, -1, 3, 4}));
  RETURN_IF_ERROR(CheckFloating(batch.extrinsics, "batch.extrinsics"));
  const int64_t b = batch.extrinsics.size(0), s = batch.extrinsics.size(1);
  RETURN_IF_ERROR(CheckShape(batch.point_masks, "batch.point_masks", "[B,S,H,W]", {b, s, -1, -1}));
  const int64_t h = batch.point_masks.size(2), w = batch.point_masks.size(3);
  RETURN_IF_ERROR(
      CheckShape(batch.world_points, "batch.world_points", "[B,S,H,W,3]", {b, s, h, w, 3}));
  RETURN_IF_ERROR(CheckFloating(batch.world_points, "batch.world_points"));
  RETURN_IF_ERROR(CheckShape(batch.depths, "batch.depths", "[B,S,H,W]", {b, s, h, w}));
  RETURN_IF_ERROR(CheckFloating(batch.depths, "batch.depths"));
  if (batch.cam_points.defined()) {
    RETURN_IF_ERROR(
        CheckShape(batch.cam_points, "batch.cam_points", "[B,S,H,W,3]", {b, s, h, w, 3}));
    RETURN_IF_ERROR(CheckFloating(batch.cam_points, "batch.cam_points"));
  }

  const at::Tensor& extrinsics = batch.extrinsics;
  const at::Tensor mask = batch.point_masks.to(extrinsics.device()) != 0;
  at::Tensor bottom = at::zeros({b, s, 1, 4}, extrinsics.options());
  bottom.select(-1, 3).fill_(1.0);
  const at::Tensor homogeneous = at::cat({extrinsics, bottom}, -2);  // [B,S,4,4]

  // Closed-form SE(3) inverse of camera 0 (upstream closed_form_inverse_se3).
  const at::Tensor r0 = homogeneous.select(1, 0).narrow(-2, 0, 3).narrow(-1, 0, 3);  // [B,3,3]
  const at::Tensor t0 = homogeneous.select(1, 0).narrow(-2, 0, 3).narrow(-1, 3, 1);  // [B,3,1]
  const at::Tensor r0_t = r0.transpose(-1, -2);
  at::Tensor first_inverse = at::eye(4, extrinsics.options()).repeat({b, 1, 1});
  first_inverse.narrow(-2, 0, 3).narrow(-1, 0, 3).copy_(r0_t);
  first_inverse.narrow(-2, 0, 3).narrow(-1, 3, 1).copy_(-at::bmm(r0_t, t0));
  at::Tensor new_extrinsics = at::matmul(homogeneous, first_inverse.unsqueeze(1));

  // X' = X R0^T + t0, per batch item.
  const at::Tensor world = batch.world_points.to(extrinsics.options());
  at::Tensor new_world = at::matmul(world, r0_t.unsqueeze(1).unsqueeze(2)) +
                         t0.squeeze(-1).unsqueeze(1).unsqueeze(2).unsqueeze(3);

  const std::vector<int64_t> last_dim{-1};
  const at::Tensor dist = at::linalg_vector_norm(new_world, 2, at::IntArrayRef(last_dim));
  const at::Tensor dist_sum = (dist * mask).sum({1, 2, 3});
  // int64 + 1e-3 gives the default dtype float32, in ATen as in upstream's PyTorch: the divisor
  // carries float32 rounding even for float64 inputs (kept for parity).
  const at::Tensor valid_count = mask.sum({1, 2, 3});
  const at::Tensor scale = (dist_sum / (valid_count + 1e-3)).clamp(1e-6, 1e6);  // [B]

  new_world = new_world / scale.view({-1, 1, 1, 1, 1});
  new_extrinsics.narrow(-2, 0, 3).select(-1, 3).div_(scale.view({-1, 1, 1}));
  const at::Tensor new_depths = batch.depths.to(extrinsics.options()) / scale.view({-1, 1, 1, 1});

  VggtNormalizedBatch out;
  out.batch = batch;
  out.batch.extrinsics = ZeroNonFinite(new_extrinsics.narrow(-2, 0, 3));
  out.batch.world_points = ZeroNonFinite(new_world);
  out.batch.depths = ZeroNonFinite(new_depths);
  if (batch.cam_points.defined()) {
    out.batch.cam_points =
        ZeroNonFinite(batch.cam_points.to(extrinsics.options()) / scale.view({-1, 1, 1, 1, 1}));
  }
  out.scale = scale;
  return out;
}

}  // namespace colon3r::training
