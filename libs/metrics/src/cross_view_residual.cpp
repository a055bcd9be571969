#include "colon3r/metrics/cross_view_residual.hpp"

#include "tensor_checks.hpp"

namespace colon3r::metrics {
namespace {

Status CheckWindow(const std::string& where, const at::Tensor& depth, const at::Tensor& extrinsics,
                   const at::Tensor& images) {
  RETURN_IF_ERROR(internal::CheckRank(where, depth, "depth", 3, "[S,H,W]"));
  const int64_t s = depth.size(0), h = depth.size(1), w = depth.size(2);
  if (s < 2) {
    return InvalidArgumentError(where + ": depth has shape " + internal::ShapeOf(depth) +
                                ", expected S >= 2 frames for cross-view pairs");
  }
  RETURN_IF_ERROR(
      internal::CheckSizes(where, extrinsics, "extrinsics", {s, 3, 4}, "([S,3,4], S from depth)"));
  if (images.defined()) {
    RETURN_IF_ERROR(internal::CheckSizes(where, images, "images", {s, 3, h, w},
                                         "([S,3,H,W], S,H,W from depth)"));
  }
  return OkStatus();
}

}  // namespace

Result<CrossViewResidual> ComputeCrossViewResidual(const at::Tensor& depth,
                                                   const at::Tensor& extrinsics,
                                                   const geometry::CameraModel& camera,
                                                   const at::Tensor& images,
                                                   const CrossViewResidualOptions& options) {
  const std::string where = "ComputeCrossViewResidual";
  RETURN_IF_ERROR(CheckWindow(where, depth, extrinsics, images));
  if (camera.width() != depth.size(2) || camera.height() != depth.size(1)) {
    return InvalidArgumentError(where + ": camera '" + camera.Name() + "' is " +
                                std::to_string(camera.width()) + "x" +
                                std::to_string(camera.height()) + " pixels, depth has shape " +
                                internal::ShapeOf(depth) + " (expected W x H to match)");
  }
  const at::Tensor d = depth.to(at::kCPU, at::kDouble);
  const at::Tensor e = extrinsics.to(at::kCPU, at::kDouble);
  const at::Tensor rgb = images.defined() ? images.to(at::kCPU, at::kDouble) : at::Tensor();
  auto transfer = geometry::TransferAllPairs(d, e, camera, options.border);
  if (!transfer.ok()) return transfer.status().WithContext(where);
  // D_j(u') for every pair: the target frame's own predicted depth at the transferred pixel.
  const at::Tensor sampled =
      geometry::SampleBilinear(d.index_select(0, transfer->pairs.dst), transfer->pixels);
  const at::Tensor m = geometry::CrossViewMask(*transfer, sampled, rgb, options.mask);
  CrossViewResidual out;
  out.pairs = transfer->pairs.src.size(0);
  out.pixels = m.sum().item<int64_t>();
  if (out.pixels == 0) {
    return InvalidArgumentError(where + ": no pixel of any of the " + std::to_string(out.pairs) +
                                " pairs passes the mask m (in view, positive finite depth, not "
                                "occluded, not specular), depth shape " +
                                internal::ShapeOf(depth));
  }
  // Eq. 6 with w = m: masked_select keeps only masked terms, so unspecified values elsewhere
  // (pixels of invalid transfers) never enter the mean.
  out.cv = (sampled - transfer->depth).abs().masked_select(m).mean().item<double>();
  return out;
}

Result<CrossViewResidual> ComputeCrossViewResidual(const at::Tensor& depth,
                                                   const at::Tensor& extrinsics,
                                                   const at::Tensor& intrinsics,
                                                   const at::Tensor& images,
                                                   const CrossViewResidualOptions& options) {
  const std::string where = "ComputeCrossViewResidual";
  RETURN_IF_ERROR(CheckWindow(where, depth, extrinsics, images));
  RETURN_IF_ERROR(internal::CheckSizes(where, intrinsics, "intrinsics", {depth.size(0), 3, 3},
                                       "([S,3,3], S from depth)"));
  auto camera = geometry::PinholeCameras::Create(intrinsics.to(at::kCPU, at::kDouble),
                                                 depth.size(2), depth.size(1));
  if (!camera.ok()) return camera.status().WithContext(where);
  return ComputeCrossViewResidual(depth, extrinsics, *camera, images, options);
}

}  // namespace colon3r::metrics
