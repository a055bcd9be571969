// The host side of the one-pass pair pixel terms (pair_pixels.hpp): the buffers, the switch, the
// CPU loop and the CUDA launch.
#include "pair_pixels.hpp"

#include <ATen/Parallel.h>
#include <c10/core/DeviceGuard.h>

#include <atomic>
#include <string>

#include "colon3r/core/switches.hpp"
#include "colon3r/geometry/cross_view.hpp"
#include "colon3r/geometry/se3.hpp"
#include "colon3r/reliability/reliability.hpp"
#include "colon3r/tensor/torch_compat.hpp"
#include "pixel_terms.hpp"

namespace colon3r::reliability {
namespace {

// Read on first use (not at static initialisation, where a refusal could not be reported).
std::atomic<bool>& FusedPairPixelsSwitch() {
  static std::atomic<bool> enabled{OnOffFromEnvironment("COLON3R_FUSED_RELIABILITY", true)};
  return enabled;
}

}  // namespace

void SetFusedPairPixels(bool enabled) {
  FusedPairPixelsSwitch().store(enabled, std::memory_order_relaxed);
}

bool FusedPairPixelsEnabled() { return FusedPairPixelsSwitch().load(std::memory_order_relaxed); }

namespace internal {
namespace {

template <typename T>
Result<PairPixelTerms> Run(const PairPixelInputs& in, const geometry::PinholeCameras& camera,
                           const ReliabilityOptions& options) {
  const at::Tensor& depth = in.depth;
  const at::TensorOptions opts = depth.options();
  const int64_t s = depth.size(0), h = depth.size(1), w = depth.size(2);
  const int64_t p = in.pairs.src.size(0);
  if (camera.intrinsics().size(0) != s) {
    return InvalidArgumentError("intrinsics: expected [S,3,3] with S=" + std::to_string(s) +
                                ", got " + std::to_string(camera.intrinsics().size(0)) +
                                " frames");
  }
  // Inputs, contiguous in the working dtype and device.
  const at::Tensor kk = camera.intrinsics().to(opts);
  const at::Tensor intrinsics =
      at::stack({kk.select(1, 0).select(1, 0), kk.select(1, 1).select(1, 1),
                 kk.select(1, 0).select(1, 2), kk.select(1, 1).select(1, 2)},
                -1)
          .contiguous();
  const at::Tensor back =
      geometry::RelativePose(in.extrinsics.index_select(0, in.pairs.dst),
                             in.extrinsics.index_select(0, in.pairs.src))
          .contiguous();
  const at::Tensor forward = in.relative.contiguous();
  // Camera j's centre in camera i's frame: -R^T t of T_j T_i^-1 (as VisibilityCosine).
  const at::Tensor centre = (-at::matmul(forward.narrow(-1, 0, 3).transpose(-1, -2),
                                         forward.narrow(-1, 3, 1)))
                                .squeeze(-1)
                                .contiguous();
  const at::Tensor depth_c = depth.contiguous();
  const at::Tensor conf = in.conf.defined() ? in.conf.contiguous() : at::Tensor();
  const at::Tensor conf_median = in.conf.defined() ? in.conf_median.contiguous() : at::Tensor();
  const at::Tensor grey = in.grey.contiguous();
  const at::Tensor normals = in.normals.contiguous();
  const at::Tensor specular =
      geometry::SpecularMask(in.rgb, options.specular_luminance, options.specular_saturation)
          .contiguous();
  const at::Tensor src = in.pairs.src.contiguous();
  const at::Tensor dst = in.pairs.dst.contiguous();

  PairPixelTerms out;
  const at::TensorOptions flags = opts.dtype(at::kBool);
  out.pixels = at::empty({p, h, w, 2}, opts);
  out.transferred_depth = at::empty({p, h, w}, opts);
  out.target_depth = at::empty({p, h, w}, opts);
  out.mask = at::empty({p, h, w}, flags);
  out.eta_conf = at::empty({p, h, w}, opts);
  out.eta_dep = at::empty({p, h, w}, opts);
  out.eta_cyc = at::empty({p, h, w}, opts);
  out.eta_vis = at::empty({p, h, w}, opts);
  out.eta_app = at::empty({p, h, w}, opts);
  out.w_pix = at::empty({p, h, w}, opts);
  out.cycle_error = at::empty({p, h, w}, opts);
  out.consistent = at::empty({p, h, w}, flags);

  PairPixelArgs<T> a;
  a.frames = s;
  a.height = h;
  a.width = w;
  a.pairs = p;
  a.depth = depth_c.data_ptr<T>();
  a.conf = conf.defined() ? conf.data_ptr<T>() : nullptr;
  a.conf_median = conf.defined() ? conf_median.data_ptr<T>() : nullptr;
  a.grey = grey.data_ptr<T>();
  a.specular = specular.data_ptr<bool>();
  a.normals = normals.data_ptr<T>();
  a.intrinsics = intrinsics.data_ptr<T>();
  a.src = src.data_ptr<int64_t>();
  a.dst = dst.data_ptr<int64_t>();
  a.forward = forward.data_ptr<T>();
  a.back = back.data_ptr<T>();
  a.centre = centre.data_ptr<T>();
  a.border = static_cast<T>(options.border_px);
  a.occlusion_ratio = static_cast<T>(options.occlusion_ratio);
  a.eta_dep_rel = static_cast<T>(options.eta_dep_rel);
  a.eta_cyc_sigma = static_cast<T>(options.eta_cyc_sigma_px);
  a.eta_app_scale = static_cast<T>(options.eta_app_scale);
  a.geo_depth_rel = static_cast<T>(options.geo_depth_rel);
  a.geo_fb_px = static_cast<T>(options.geo_fb_px);
  a.pixels = out.pixels.data_ptr<T>();
  a.transferred_depth = out.transferred_depth.data_ptr<T>();
  a.target_depth = out.target_depth.data_ptr<T>();
  a.mask = out.mask.data_ptr<bool>();
  a.eta_conf = out.eta_conf.data_ptr<T>();
  a.eta_dep = out.eta_dep.data_ptr<T>();
  a.eta_cyc = out.eta_cyc.data_ptr<T>();
  a.eta_vis = out.eta_vis.data_ptr<T>();
  a.eta_app = out.eta_app.data_ptr<T>();
  a.w_pix = out.w_pix.data_ptr<T>();
  a.cycle_error = out.cycle_error.data_ptr<T>();
  a.consistent = out.consistent.data_ptr<bool>();

  const int64_t n = p * h * w;
  if (depth.is_cuda()) {
#ifdef COLON3R_WITH_CUDA
    const c10::DeviceGuard guard(depth.device());
    const int code = LaunchPairPixels(a, CurrentCudaStream());
    if (code != 0) {
      return InternalError(std::string("fused reliability kernel launch on ") +
                           depth.device().str() + ": " + PairPixelsErrorName(code));
    }
#else
    return InternalError("fused reliability: CUDA tensors in a build without CUDA");
#endif
  } else {
    // Grains of a few image rows: ~1 us of work per pixel.
    at::parallel_for(0, n, 4096, [&a](int64_t begin, int64_t end) {
      for (int64_t index = begin; index < end; ++index) PairPixel(a, index);
    });
  }
  return out;
}

}  // namespace

bool FusedPairPixelsApply(const PairPixelInputs& in) {
  if (!FusedPairPixelsEnabled() ||
      dynamic_cast<const geometry::PinholeCameras*>(in.camera) == nullptr) {
    return false;
  }
  const at::ScalarType type = in.depth.scalar_type();
  if (type != at::kFloat && type != at::kDouble) return false;
#ifdef COLON3R_WITH_CUDA
  return in.depth.is_cuda() || in.depth.is_cpu();
#else
  return in.depth.is_cpu();
#endif
}

Result<PairPixelTerms> FusedPairPixels(const PairPixelInputs& in,
                                       const ReliabilityOptions& options) {
  const auto* pinhole = dynamic_cast<const geometry::PinholeCameras*>(in.camera);
  if (pinhole == nullptr) {
    return InvalidArgumentError("fused reliability: expected a pinhole camera, got '" +
                                in.camera->Name() + "'");
  }
  if (in.depth.scalar_type() == at::kDouble) return Run<double>(in, *pinhole, options);
  return Run<float>(in, *pinhole, options);
}

}  // namespace internal
}  // namespace colon3r::reliability
