#include "colon3r/geometry/cross_view.hpp"

#include <c10/core/GradMode.h>

#include <vector>

#include "colon3r/core/check.hpp"
#include "colon3r/geometry/depth.hpp"
#include "colon3r/geometry/se3.hpp"
#include "tensor_util.hpp"

namespace colon3r::geometry {

using internal::ShapeString;

PairIndex AllDirectedPairs(int64_t frames) {
  std::vector<int64_t> src, dst;
  for (int64_t i = 0; i < frames; ++i) {
    for (int64_t j = 0; j < frames; ++j) {
      if (i == j) continue;
      src.push_back(i);
      dst.push_back(j);
    }
  }
  const int64_t p = static_cast<int64_t>(src.size());
  PairIndex pairs;
  pairs.src = at::empty({p}, at::kLong);
  pairs.dst = at::empty({p}, at::kLong);
  for (int64_t k = 0; k < p; ++k) {
    pairs.src.data_ptr<int64_t>()[k] = src[static_cast<size_t>(k)];
    pairs.dst.data_ptr<int64_t>()[k] = dst[static_cast<size_t>(k)];
  }
  return pairs;
}

Result<CrossViewTransfer> TransferAllPairs(const at::Tensor& depth, const at::Tensor& extrinsics,
                                           const CameraModel& camera, double border) {
  if (!depth.defined() || depth.dim() != 3 || !depth.is_floating_point()) {
    return InvalidArgumentError("depth: expected a floating-point [S,H,W] tensor, got " +
                                ShapeString(depth));
  }
  const int64_t s = depth.size(0), h = depth.size(1), w = depth.size(2);
  if (h != camera.height() || w != camera.width()) {
    return InvalidArgumentError(
        "depth: expected [S,H,W] with H=" + std::to_string(camera.height()) +
        ", W=" + std::to_string(camera.width()) + " (the " + camera.Name() +
        " camera's image size), got " + ShapeString(depth));
  }
  if (!extrinsics.defined() || extrinsics.dim() != 3 || extrinsics.size(0) != s ||
      extrinsics.size(1) != 3 || extrinsics.size(2) != 4) {
    return InvalidArgumentError("extrinsics: expected [S,3,4] with S=" + std::to_string(s) +
                                ", got " + ShapeString(extrinsics));
  }
  if (const auto* pinhole = dynamic_cast<const PinholeCameras*>(&camera)) {
    const int64_t k = pinhole->intrinsics().size(0);
    if (k != s && k != 1) {
      return InvalidArgumentError("intrinsics: expected [S,3,3] with S=" + std::to_string(s) +
                                  ", got " + ShapeString(pinhole->intrinsics()));
    }
  }
  if (!(border >= 0)) {
    return InvalidArgumentError("border: expected >= 0, got " + std::to_string(border));
  }

  CrossViewTransfer out;
  PairIndex pairs = AllDirectedPairs(s);
  pairs.src = pairs.src.to(depth.device());
  pairs.dst = pairs.dst.to(depth.device());
  const int64_t p = pairs.src.size(0);

  const at::Tensor depth_ok = at::isfinite(depth) & (depth > 0);
  // Invalid depths are replaced before unprojection so no inf/NaN enters the graph.
  const at::Tensor depth_safe = at::where(depth_ok, depth, at::ones_like(depth));
  const at::Tensor points_i = DepthToCameraPoints(depth_safe, camera).reshape({s, h * w, 3});
  const at::Tensor poses = extrinsics.to(depth.options());
  const at::Tensor relative =
      RelativePose(poses.index_select(0, pairs.src), poses.index_select(0, pairs.dst));
  const at::Tensor points_j = TransformPoints(relative, points_i.index_select(0, pairs.src));
  const Projection projection = camera.Project(points_j, pairs.dst);  // Eq. 7

  out.pixels = projection.pixels.reshape({p, h, w, 2});
  out.depth = projection.depth.reshape({p, h, w});
  out.valid = (depth_ok.reshape({s, h * w}).index_select(0, pairs.src) & projection.valid &
               (projection.depth > 0) & InImage(projection.pixels, w, h, border))
                  .reshape({p, h, w});
  out.pairs = std::move(pairs);
  return out;
}

at::Tensor SampleBilinear(const at::Tensor& maps, const at::Tensor& pixels) {
  COLON3R_CHECK(maps.defined() && maps.dim() == 3 && maps.is_floating_point())
      << "maps: expected a floating-point [N,H,W] tensor, got " << ShapeString(maps);
  COLON3R_CHECK(pixels.defined() && pixels.dim() >= 2 && pixels.size(0) == maps.size(0) &&
                pixels.size(-1) == 2)
      << "pixels: expected [" << maps.size(0) << ",...,2], got " << ShapeString(pixels);
  const int64_t n = maps.size(0), h = maps.size(1), w = maps.size(2);
  COLON3R_CHECK(h >= 2 && w >= 2) << "maps: expected H, W >= 2, got " << ShapeString(maps);
  const auto out_shape = pixels.sizes().slice(0, pixels.dim() - 1);
  if (pixels.numel() == 0) return at::zeros(out_shape, maps.options());
  at::Tensor grid = pixels.to(maps.options()).reshape({n, 1, -1, 2});
  // Non-finite pixels are sent far outside, where zero padding applies.
  grid = at::where(at::isfinite(grid), grid, at::full_like(grid, -1e6));
  const at::Tensor gx = grid.select(-1, 0) * (2.0 / static_cast<double>(w - 1)) - 1.0;
  const at::Tensor gy = grid.select(-1, 1) * (2.0 / static_cast<double>(h - 1)) - 1.0;
  const at::Tensor sampled =
      at::grid_sampler_2d(maps.unsqueeze(1), at::stack({gx, gy}, -1), /*interpolation_mode=*/0,
                          /*padding_mode=*/0, /*align_corners=*/true);  // [N,1,1,M]
  return sampled.reshape(out_shape);
}

at::Tensor SpecularMask(const at::Tensor& images, double luminance, double saturation) {
  COLON3R_CHECK(images.defined() && images.dim() == 4 && images.size(1) == 3)
      << "images: expected [S,3,H,W], got " << ShapeString(images);
  c10::NoGradGuard no_grad;
  const at::Tensor y =
      0.299 * images.select(1, 0) + 0.587 * images.select(1, 1) + 0.114 * images.select(1, 2);
  const at::Tensor hi = std::get<0>(images.max(1));
  const at::Tensor lo = std::get<0>(images.min(1));
  const at::Tensor sat =
      at::where(hi > 0, (hi - lo) / at::where(hi > 0, hi, at::ones_like(hi)), at::zeros_like(hi));
  return (y > luminance) & (sat < saturation);
}

at::Tensor CrossViewMask(const CrossViewTransfer& transfer, const at::Tensor& sampled_target_depth,
                         const at::Tensor& images, const CrossViewMaskOptions& options) {
  COLON3R_CHECK(transfer.valid.defined() && transfer.valid.dim() == 3)
      << "transfer.valid: expected [P,H,W], got " << ShapeString(transfer.valid);
  COLON3R_CHECK(sampled_target_depth.defined() &&
                sampled_target_depth.sizes() == transfer.valid.sizes())
      << "sampled_target_depth: expected " << ShapeString(transfer.valid) << ", got "
      << ShapeString(sampled_target_depth);
  c10::NoGradGuard no_grad;
  const int64_t p = transfer.valid.size(0), h = transfer.valid.size(1), w = transfer.valid.size(2);
  const at::Tensor dj = sampled_target_depth.detach();
  const at::Tensor occluded = transfer.depth.detach() > options.occlusion_ratio * dj;
  at::Tensor mask = transfer.valid & at::isfinite(dj) & (dj > 0) & ~occluded;
  if (!images.defined()) return mask;

  COLON3R_CHECK(images.dim() == 4 && images.size(1) == 3 && images.size(2) == h &&
                images.size(3) == w)
      << "images: expected [S,3," << h << "," << w << "], got " << ShapeString(images);
  const at::Tensor specular =
      SpecularMask(images, options.specular_luminance, options.specular_saturation);
  const at::Tensor src = transfer.pairs.src.to(specular.device());
  const at::Tensor dst = transfer.pairs.dst.to(specular.device());
  const at::Tensor specular_i = specular.index_select(0, src);
  at::Tensor uv = transfer.pixels.detach().to(specular.device());
  uv = at::where(at::isfinite(uv), uv, at::zeros_like(uv)).round();
  const at::Tensor u = uv.select(-1, 0).clamp(0, static_cast<double>(w - 1)).to(at::kLong);
  const at::Tensor v = uv.select(-1, 1).clamp(0, static_cast<double>(h - 1)).to(at::kLong);
  const at::Tensor index = (v * w + u).reshape({p, h * w});
  const at::Tensor specular_j =
      specular.index_select(0, dst).reshape({p, h * w}).gather(1, index).reshape({p, h, w});
  return mask & ~specular_i.to(mask.device()) & ~specular_j.to(mask.device());
}

}  // namespace colon3r::geometry
