// The host side of the one-pass pair pixel terms (pair_pixels.hpp): the buffers, the switch, the
// CPU loop and the CUDA launch.
#include "pair_pixels.hpp"

#include <ATen/Parallel.h>
#include <c10/core/DeviceGuard.h>

#include <string>

#include "colon3r/core/switches.hpp"
#include "colon3r/geometry/cross_view.hpp"
#include "colon3r/geometry/se3.hpp"
#include "colon3r/reliability/reliability.hpp"
#include "colon3r/tensor/torch_compat.hpp"
#include "pixel_terms.hpp"

namespace colon3r::reliability {
namespace {

ProcessSwitch g_fused_pair_pixels{"COLON3R_FUSED_RELIABILITY", /*unset=*/true};

}  // namespace

void SetFusedPairPixels(bool enabled) { g_fused_pair_pixels.Set(enabled); }

bool FusedPairPixelsEnabled() { return g_fused_pair_pixels.Enabled(); }

namespace internal {
namespace {

// What the kernel reads besides the window's own maps: contiguous, in the working dtype and
// device.
struct KernelInputs {
  at::Tensor depth, conf, conf_median, grey, specular, normals;
  at::Tensor intrinsics;             // [S,4] (fx, fy, cx, cy)
  at::Tensor src, dst;               // [P]
  at::Tensor forward, back, centre;  // [P,3,4] T_j T_i^-1, [P,3,4] T_i T_j^-1, [P,3]
};

KernelInputs PrepareInputs(const PairPixelInputs& in, const geometry::PinholeCameras& camera,
                           const ReliabilityOptions& options) {
  KernelInputs k;
  const at::Tensor kk = camera.intrinsics().to(in.depth.options());
  k.intrinsics = at::stack({kk.select(1, 0).select(1, 0), kk.select(1, 1).select(1, 1),
                            kk.select(1, 0).select(1, 2), kk.select(1, 1).select(1, 2)},
                           -1)
                     .contiguous();
  k.back = geometry::RelativePose(in.extrinsics.index_select(0, in.pairs.dst),
                                  in.extrinsics.index_select(0, in.pairs.src))
               .contiguous();
  k.forward = in.relative.contiguous();
  // Camera j's centre in camera i's frame: -R^T t of T_j T_i^-1 (as VisibilityCosine).
  k.centre = (-at::matmul(k.forward.narrow(-1, 0, 3).transpose(-1, -2),
                          k.forward.narrow(-1, 3, 1)))
                 .squeeze(-1)
                 .contiguous();
  k.depth = in.depth.contiguous();
  if (in.conf.defined()) {
    k.conf = in.conf.contiguous();
    k.conf_median = in.conf_median.contiguous();
  }
  k.grey = in.grey.contiguous();
  k.normals = in.normals.contiguous();
  k.specular =
      geometry::SpecularMask(in.rgb, options.specular_luminance, options.specular_saturation)
          .contiguous();
  k.src = in.pairs.src.contiguous();
  k.dst = in.pairs.dst.contiguous();
  return k;
}

// Uninitialised outputs: the kernel writes every element.
PairPixelTerms AllocateTerms(int64_t p, int64_t h, int64_t w, const at::TensorOptions& opts) {
  const auto map = [&](at::ScalarType type) { return at::empty({p, h, w}, opts.dtype(type)); };
  const at::ScalarType real = opts.dtype().toScalarType();
  PairPixelTerms out;
  out.pixels = at::empty({p, h, w, 2}, opts);
  for (at::Tensor* t : {&out.transferred_depth, &out.target_depth, &out.eta_conf, &out.eta_dep,
                        &out.eta_cyc, &out.eta_vis, &out.eta_app, &out.w_pix, &out.cycle_error}) {
    *t = map(real);
  }
  out.mask = map(at::kBool);
  out.consistent = map(at::kBool);
  return out;
}

template <typename T>
PairPixelArgs<T> ArgsOf(const KernelInputs& k, const PairPixelTerms& out,
                        const ReliabilityOptions& options) {
  PairPixelArgs<T> a;
  a.frames = k.depth.size(0);
  a.height = k.depth.size(1);
  a.width = k.depth.size(2);
  a.pairs = k.src.size(0);
  a.depth = k.depth.data_ptr<T>();
  a.conf = k.conf.defined() ? k.conf.data_ptr<T>() : nullptr;
  a.conf_median = k.conf.defined() ? k.conf_median.data_ptr<T>() : nullptr;
  a.grey = k.grey.data_ptr<T>();
  a.specular = k.specular.data_ptr<bool>();
  a.normals = k.normals.data_ptr<T>();
  a.intrinsics = k.intrinsics.data_ptr<T>();
  a.src = k.src.data_ptr<int64_t>();
  a.dst = k.dst.data_ptr<int64_t>();
  a.forward = k.forward.data_ptr<T>();
  a.back = k.back.data_ptr<T>();
  a.centre = k.centre.data_ptr<T>();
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
  return a;
}

// The kernel on the device's current stream, or the CPU loop over at::parallel_for's threads.
template <typename T>
Status Execute(const PairPixelArgs<T>& a, const at::Device& device) {
  if (device.is_cuda()) {
#ifdef COLON3R_WITH_CUDA
    const c10::DeviceGuard guard(device);
    const int code = LaunchPairPixels(a, CurrentCudaStream());
    if (code != 0) {
      return InternalError(std::string("fused reliability kernel launch on ") + device.str() +
                           ": " + PairPixelsErrorName(code));
    }
    return OkStatus();
#else
    return InternalError("fused reliability: CUDA tensors in a build without CUDA");
#endif
  }
  // Grains of a few image rows: ~1 us of work per pixel.
  at::parallel_for(0, a.pairs * a.height * a.width, 4096, [&a](int64_t begin, int64_t end) {
    for (int64_t index = begin; index < end; ++index) PairPixel(a, index);
  });
  return OkStatus();
}

template <typename T>
Result<PairPixelTerms> Run(const PairPixelInputs& in, const geometry::PinholeCameras& camera,
                           const ReliabilityOptions& options) {
  const int64_t s = in.depth.size(0);
  if (camera.intrinsics().size(0) != s) {
    return InvalidArgumentError("intrinsics: expected [S,3,3] with S=" + std::to_string(s) +
                                ", got " + std::to_string(camera.intrinsics().size(0)) +
                                " frames");
  }
  const KernelInputs k = PrepareInputs(in, camera, options);
  PairPixelTerms out =
      AllocateTerms(k.src.size(0), in.depth.size(1), in.depth.size(2), in.depth.options());
  RETURN_IF_ERROR(Execute(ArgsOf<T>(k, out, options), in.depth.device()));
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
