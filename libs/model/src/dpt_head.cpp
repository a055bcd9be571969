#include "colon3r/model/dpt_head.hpp"

#include <c10/core/GradMode.h>

#include <algorithm>
#include <cmath>
#include <optional>
#include <string>

#include "colon3r/core/check.hpp"
#include "colon3r/core/switches.hpp"
#include "colon3r/tensor/torch_compat.hpp"

#ifdef COLON3R_WITH_CUDA
#include "cuda_element_type.hpp"
#include "nhwc_epilogue.hpp"
#include "upsample_nhwc.hpp"
#endif

namespace colon3r::model {
namespace {

// On by default since measured (PERF.md, 2026-12-25, second session, H100, bf16-heads + graph):
// 8 frames 119.1 -> 112.5 ms, 32 frames 813.4 -> 787.5 ms, 1 frame even; its GPU test passed.
ProcessSwitch g_fast_upsample{"COLON3R_FAST_UPSAMPLE", /*unset=*/true};
// On by default since measured (PERF.md, 2026-12-25, second session, call 3, H100, bf16-heads +
// graph): 8 frames 111.7 -> 107.8 ms, 32 frames 774.9 -> 767.3 ms, 1 frame even; errors unchanged.
ProcessSwitch g_fused_head_epilogue{"COLON3R_FUSED_HEAD_EPILOGUE", /*unset=*/true};

// Whether the epilogue kernel may take a map like x: the switch on, CUDA, no autograd or autocast
// (the layout, dtype and sizes are EpilogueNhwc's to check).
bool EpilogueMayApply(const at::Tensor& x) {
  return g_fused_head_epilogue.Enabled() && x.is_cuda() && !at::GradMode::is_enabled() &&
         !AutocastActive(at::kCUDA);
}

#ifdef COLON3R_WITH_CUDA
// The NHWC kernel's resize of x, or an undefined tensor where it does not apply.
at::Tensor ResizeNhwc(const at::Tensor& x, int64_t height, int64_t width) {
  const std::optional<cuda::ElementType> type = cuda::ElementTypeOf(x.scalar_type());
  if (!g_fast_upsample.Enabled() || !type.has_value() || !x.is_cuda() || x.dim() != 4 ||
      at::GradMode::is_enabled() || AutocastActive(at::kCUDA) ||
      !x.is_contiguous(at::MemoryFormat::ChannelsLast)) {
    return {};
  }
  at::Tensor out = at::empty({x.size(0), x.size(1), height, width},
                             x.options().memory_format(at::MemoryFormat::ChannelsLast));
  cuda::BilinearNhwcArgs args;
  args.type = *type;
  args.input = x.data_ptr();
  args.output = out.data_ptr();
  args.batch = x.size(0);
  args.channels = x.size(1);
  args.in_h = x.size(2);
  args.in_w = x.size(3);
  args.out_h = height;
  args.out_w = width;
  args.align_corners = true;
  int code = 0;
  if (!cuda::LaunchBilinearNhwc(args, CurrentCudaStream(), &code)) return {};
  COLON3R_CHECK(code == 0) << "NHWC bilinear resize launch: " << cuda::CudaErrorName(code);
  return out;
}

// A term the epilogue kernel can read: x's dtype and device, contiguous in `format`, `sizes`.
bool KernelTerm(const at::Tensor& t, const at::Tensor& x, at::IntArrayRef sizes,
                at::MemoryFormat format) {
  return t.scalar_type() == x.scalar_type() && t.device() == x.device() && t.sizes() == sizes &&
         t.is_contiguous(format);
}

// x = act(x + bias + position + skip) in place by the NHWC kernel (position [h,w,C]); false (x
// untouched) where it does not apply.
bool EpilogueNhwc(const at::Tensor& x, const at::Tensor& bias, const at::Tensor& position,
                  const at::Tensor& skip, bool relu) {
  const std::optional<cuda::ElementType> type = cuda::ElementTypeOf(x.scalar_type());
  if (!EpilogueMayApply(x) || !type.has_value() || x.dim() != 4 ||
      !x.is_contiguous(at::MemoryFormat::ChannelsLast) ||
      (bias.defined() && !KernelTerm(bias, x, {x.size(1)}, at::MemoryFormat::Contiguous)) ||
      (position.defined() && !KernelTerm(position, x, {x.size(2), x.size(3), x.size(1)},
                                         at::MemoryFormat::Contiguous)) ||
      (skip.defined() && !KernelTerm(skip, x, x.sizes(), at::MemoryFormat::ChannelsLast))) {
    return false;
  }
  cuda::NhwcEpilogueArgs args;
  args.type = *type;
  args.input = x.data_ptr();
  args.output = x.data_ptr();
  args.bias = bias.defined() ? bias.data_ptr() : nullptr;
  args.position = position.defined() ? position.data_ptr() : nullptr;
  args.skip = skip.defined() ? skip.data_ptr() : nullptr;
  args.image_pixels = x.size(2) * x.size(3);
  args.pixels = x.size(0) * args.image_pixels;
  args.channels = x.size(1);
  args.relu = relu;
  int code = 0;
  if (!cuda::LaunchNhwcEpilogue(args, CurrentCudaStream(), &code)) return false;
  COLON3R_CHECK(code == 0) << "NHWC convolution epilogue launch: " << cuda::CudaErrorName(code);
  return true;
}
#endif

// vggt/heads/utils.py make_sincos_pos_embed: [M] positions -> [M, dim] float32
// ([sin | cos], dim/2 frequencies 100^(-k/(dim/2)) in float64).
at::Tensor SinCosEmbedding(int64_t dim, const at::Tensor& pos) {
  const auto f64 = at::TensorOptions().dtype(at::kDouble).device(pos.device());
  at::Tensor omega = at::arange(dim / 2, f64);
  omega = omega / (static_cast<double>(dim) / 2.0);
  omega = at::reciprocal(at::pow(100.0, omega));
  const at::Tensor out = at::mul(pos.reshape({-1}).unsqueeze(1), omega.unsqueeze(0));
  return at::cat({at::sin(out), at::cos(out)}, 1).to(at::kFloat);
}

ProcessSwitch g_channels_last_heads{"COLON3R_CHANNELS_LAST_HEADS", /*unset=*/false};

}  // namespace

void SetChannelsLastHeads(bool enabled) { g_channels_last_heads.Set(enabled); }

void SetFastUpsample(bool enabled) { g_fast_upsample.Set(enabled); }

bool FastUpsampleEnabled() { return g_fast_upsample.Enabled(); }

void SetFusedHeadEpilogue(bool enabled) { g_fused_head_epilogue.Set(enabled); }

bool FusedHeadEpilogueEnabled() { return g_fused_head_epilogue.Enabled(); }

at::Tensor ResizeBilinear(const at::Tensor& x, int64_t height, int64_t width) {
#ifdef COLON3R_WITH_CUDA
  if (at::Tensor fast = ResizeNhwc(x, height, width); fast.defined()) return fast;
#endif
  return at::upsample_bilinear2d(x, {height, width}, /*align_corners=*/true);
}

bool ChannelsLastHeadsEnabled() { return g_channels_last_heads.Enabled(); }

namespace {

// The UV positional embedding of a [N,C,h,w] map for an image of aspect width / height, 0.1 * emb
// as [h,w,C] (contiguous) in `options`' dtype and device.
at::Tensor UvPositionalEmbedding(int64_t channels, int64_t h, int64_t w, int64_t width,
                                 int64_t height, const at::TensorOptions& options) {
  // create_uv_grid, in Python's double arithmetic and operation order.
  const double aspect = static_cast<double>(width) / static_cast<double>(height);
  const double diag = std::pow(std::pow(aspect, 2.0) + 1.0, 0.5);
  const double span_x = aspect / diag;
  const double span_y = 1.0 / diag;
  const double left_x = -span_x * static_cast<double>(w - 1) / static_cast<double>(w);
  const double right_x = span_x * static_cast<double>(w - 1) / static_cast<double>(w);
  const double top_y = -span_y * static_cast<double>(h - 1) / static_cast<double>(h);
  const double bottom_y = span_y * static_cast<double>(h - 1) / static_cast<double>(h);
  const at::Tensor xs = at::linspace(left_x, right_x, w, options);
  const at::Tensor ys = at::linspace(top_y, bottom_y, h, options);
  const at::Tensor uu = xs.unsqueeze(0).expand({h, w}).reshape({-1});  // meshgrid "xy"
  const at::Tensor vv = ys.unsqueeze(1).expand({h, w}).reshape({-1});
  at::Tensor emb =
      at::cat({SinCosEmbedding(channels / 2, uu), SinCosEmbedding(channels / 2, vv)}, -1)
          .view({h, w, channels});
  emb = emb * 0.1;  // float32, as in the reference; in x's dtype when the head runs in bf16
  const at::ScalarType dtype = c10::typeMetaToScalarType(options.dtype());
  if (emb.scalar_type() != dtype) emb = emb.to(dtype);
  return emb;
}

// x + position ([h,w,C]) broadcast over x's images ([N,C,h,w]).
at::Tensor AddPosition(const at::Tensor& x, const at::Tensor& position) {
  return x + position.permute({2, 0, 1}).unsqueeze(0).expand({x.size(0), -1, -1, -1});
}

}  // namespace

at::Tensor ConvolutionEpilogue(at::Tensor x, const at::Tensor& bias,
                               const ConvEpilogue& epilogue) {
  const at::Tensor position =
      epilogue.uv_width > 0 ? UvPositionalEmbedding(x.size(1), x.size(2), x.size(3),
                                                    epilogue.uv_width, epilogue.uv_height,
                                                    x.options())
                            : at::Tensor();
#ifdef COLON3R_WITH_CUDA
  if (EpilogueNhwc(x, bias, position, epilogue.skip, epilogue.relu)) return x;
#endif
  if (bias.defined()) x = x + bias.view({1, -1, 1, 1});
  if (position.defined()) x = AddPosition(x, position);
  if (epilogue.skip.defined()) x = x + epilogue.skip;
  if (epilogue.relu) x = at::relu(x);
  return x;
}

namespace {

// The convolution without its bias where the epilogue kernel may take it, then the epilogue
// (bias included); otherwise the module's forward, then the epilogue's operators.
at::Tensor ConvThen(const Conv2d& conv, const at::Tensor& x, const ConvEpilogue& epilogue = {}) {
  if (!EpilogueMayApply(x)) return ConvolutionEpilogue(conv.Forward(x), {}, epilogue);
  return ConvolutionEpilogue(at::conv2d(x, conv.weight(), {}, {conv.stride(), conv.stride()},
                                        {conv.padding(), conv.padding()}),
                             conv.bias(), epilogue);
}

at::Tensor ConvThen(const ConvTranspose2d& conv, const at::Tensor& x) {
  if (!EpilogueMayApply(x)) return conv.Forward(x);
  return ConvolutionEpilogue(
      at::conv_transpose2d(x, conv.weight(), {}, {conv.stride(), conv.stride()}, {0, 0}),
      conv.bias(), {});
}

}  // namespace

// DPT ResidualConvUnit with VGGT's in-place ReLU: the skip adds ReLU(x), not x.
class ResidualConvUnit : public torch::nn::Module {
 public:
  ResidualConvUnit(int64_t features, const at::TensorOptions& options)
      : torch::nn::Module("ResidualConvUnit") {
    conv1_ = register_module("conv1",
                             std::make_shared<Conv2d>(features, features, 3, 1, 1, true, options));
    conv2_ = register_module("conv2",
                             std::make_shared<Conv2d>(features, features, 3, 1, 1, true, options));
  }
  at::Tensor Forward(const at::Tensor& x) const {
    const at::Tensor rectified = at::relu(x);
    return ConvThen(*conv2_, ConvThen(*conv1_, rectified, ConvEpilogue::Relu()),
                    ConvEpilogue::Skip(rectified));
  }

 private:
  std::shared_ptr<Conv2d> conv1_;
  std::shared_ptr<Conv2d> conv2_;
};

class FeatureFusionBlock : public torch::nn::Module {
 public:
  FeatureFusionBlock(int64_t features, bool has_residual, const at::TensorOptions& options)
      : torch::nn::Module("FeatureFusionBlock") {
    out_conv_ = register_module(
        "out_conv", std::make_shared<Conv2d>(features, features, 1, 1, 0, true, options));
    if (has_residual) {
      res_conf_unit1_ =
          register_module("resConfUnit1", std::make_shared<ResidualConvUnit>(features, options));
    }
    res_conf_unit2_ =
        register_module("resConfUnit2", std::make_shared<ResidualConvUnit>(features, options));
  }
  // y = x (+ RCU1(skip)); y = RCU2(y); resize to (height, width); out_conv.
  at::Tensor Forward(const at::Tensor& x, const at::Tensor& skip, int64_t height,
                     int64_t width) const {
    at::Tensor y = x;
    if (res_conf_unit1_) y = y + res_conf_unit1_->Forward(skip);
    y = res_conf_unit2_->Forward(y);
    return ConvThen(*out_conv_, ResizeBilinear(y, height, width));
  }

 private:
  std::shared_ptr<Conv2d> out_conv_;
  std::shared_ptr<ResidualConvUnit> res_conf_unit1_;  // null in refinenet4
  std::shared_ptr<ResidualConvUnit> res_conf_unit2_;
};

DptHead::DptHead(const VggtConfig& config, int64_t output_dim, DptActivation activation,
                 const at::TensorOptions& options)
    : torch::nn::Module("DPTHead"),
      patch_size_(config.patch_size),
      output_dim_(output_dim),
      activation_(activation),
      layer_indices_(config.dpt_layers) {
  const int64_t dim_in = 2 * config.embed_dim;
  const std::vector<int64_t>& oc = config.dpt_out_channels;
  const int64_t features = config.dpt_features;
  norm_ = register_module("norm", std::make_shared<LayerNorm>(dim_in, 1e-5, true, options));
  auto projects = RegisterContainer(*this, "projects");
  for (size_t i = 0; i < 4; ++i) {
    projects_.push_back(projects->register_module(
        std::to_string(i), std::make_shared<Conv2d>(dim_in, oc[i], 1, 1, 0, true, options)));
  }
  auto resize = RegisterContainer(*this, "resize_layers");
  resize0_ =
      resize->register_module("0", std::make_shared<ConvTranspose2d>(oc[0], oc[0], 4, 4, options));
  resize1_ =
      resize->register_module("1", std::make_shared<ConvTranspose2d>(oc[1], oc[1], 2, 2, options));
  resize3_ =
      resize->register_module("3", std::make_shared<Conv2d>(oc[3], oc[3], 3, 2, 1, true, options));
  auto scratch = RegisterContainer(*this, "scratch");
  for (size_t i = 0; i < 4; ++i) {
    layer_rn_.push_back(scratch->register_module(
        "layer" + std::to_string(i + 1) + "_rn",
        std::make_shared<Conv2d>(oc[i], features, 3, 1, 1, /*bias=*/false, options)));
  }
  for (int i = 1; i <= 4; ++i) {
    refinenets_.push_back(scratch->register_module(
        "refinenet" + std::to_string(i),
        std::make_shared<FeatureFusionBlock>(features, /*has_residual=*/i != 4, options)));
  }
  output_conv1_ = scratch->register_module(
      "output_conv1", std::make_shared<Conv2d>(features, features / 2, 3, 1, 1, true, options));
  auto output_conv2 = RegisterContainer(*scratch, "output_conv2");  // [0] conv [1] ReLU [2] conv
  constexpr int64_t kHeadFeatures2 = 32;
  output_conv2_0_ = output_conv2->register_module(
      "0", std::make_shared<Conv2d>(features / 2, kHeadFeatures2, 3, 1, 1, true, options));
  output_conv2_2_ = output_conv2->register_module(
      "2", std::make_shared<Conv2d>(kHeadFeatures2, output_dim, 1, 1, 0, true, options));
}

DptOutput DptHead::Forward(const std::vector<at::Tensor>& layers, int64_t height, int64_t width,
                           int64_t patch_start_idx) const {
  for (int64_t index : layer_indices_) {
    COLON3R_CHECK(index >= 0 && index < static_cast<int64_t>(layers.size()) &&
                  layers[index].defined())
        << "DPT head needs aggregated layer " << index;
  }
  const int64_t frames = layers[layer_indices_[0]].size(1);
  if (frames <= kFramesChunkSize) {
    return ForwardFrames(layers, height, width, patch_start_idx, 0, frames);
  }
  std::vector<at::Tensor> values;
  std::vector<at::Tensor> confidence;
  for (int64_t begin = 0; begin < frames; begin += kFramesChunkSize) {
    DptOutput chunk = ForwardFrames(layers, height, width, patch_start_idx, begin,
                                    std::min(begin + kFramesChunkSize, frames));
    values.push_back(std::move(chunk.values));
    confidence.push_back(std::move(chunk.confidence));
  }
  return {at::cat(values, 1), at::cat(confidence, 1)};
}

DptOutput DptHead::ForwardFrames(const std::vector<at::Tensor>& layers, int64_t height,
                                 int64_t width, int64_t patch_start_idx, int64_t begin,
                                 int64_t end) const {
  const int64_t batch = layers[layer_indices_[0]].size(0);
  const int64_t frames = end - begin;
  const int64_t patch_h = height / patch_size_;
  const int64_t patch_w = width / patch_size_;

  const bool channels_last = !at::GradMode::is_enabled() && ChannelsLastHeadsEnabled();
  std::vector<at::Tensor> taps;
  for (size_t n = 0; n < 4; ++n) {
    at::Tensor x = layers[layer_indices_[n]].slice(2, patch_start_idx).slice(1, begin, end);
    x = norm_->Forward(x.reshape({batch * frames, -1, x.size(-1)}));
    // [N, h*w, C] tokens -> [N, C, h, w]: a channels-last view, or a contiguous copy.
    x = channels_last ? x.view({x.size(0), patch_h, patch_w, x.size(-1)}).permute({0, 3, 1, 2})
                      : x.permute({0, 2, 1}).reshape({x.size(0), x.size(-1), patch_h, patch_w});
    x = ConvThen(*projects_[n], x, ConvEpilogue::Uv(width, height));
    if (n == 0) x = ConvThen(*resize0_, x);
    if (n == 1) x = ConvThen(*resize1_, x);
    if (n == 3) x = ConvThen(*resize3_, x);
    taps.push_back(layer_rn_[n]->Forward(x));
  }
  // refinenet4(l4) -> size of l3, refinenet3(., l3) -> l2, refinenet2(., l2) -> l1,
  // refinenet1(., l1) -> 2x l1.
  at::Tensor out = refinenets_[3]->Forward(taps[3], at::Tensor(), taps[2].size(2), taps[2].size(3));
  out = refinenets_[2]->Forward(out, taps[2], taps[1].size(2), taps[1].size(3));
  out = refinenets_[1]->Forward(out, taps[1], taps[0].size(2), taps[0].size(3));
  out = refinenets_[0]->Forward(out, taps[0], 2 * taps[0].size(2), 2 * taps[0].size(3));
  out = ConvThen(*output_conv1_, out);
  out = ResizeBilinear(out, patch_h * patch_size_, patch_w * patch_size_);
  out = ConvolutionEpilogue(out, {}, ConvEpilogue::Uv(width, height));
  out = ConvThen(*output_conv2_2_, ConvThen(*output_conv2_0_, out, ConvEpilogue::Relu()));
  // A bf16 / fp16 head: the activations (exp, expm1) and the outputs in float32.
  if (out.scalar_type() == at::kBFloat16 || out.scalar_type() == at::kHalf) out = out.to(at::kFloat);

  const at::Tensor fmap = out.permute({0, 2, 3, 1});  // [N,H,W,C]
  const at::Tensor raw = fmap.slice(-1, 0, output_dim_ - 1);
  const at::Tensor conf = fmap.select(-1, output_dim_ - 1);
  at::Tensor values =
      activation_ == DptActivation::kExp ? at::exp(raw) : at::sign(raw) * at::expm1(at::abs(raw));
  const at::Tensor confidence = 1 + at::exp(conf);
  values = values.reshape({batch, frames, values.size(1), values.size(2), values.size(3)});
  return {values, confidence.reshape({batch, frames, confidence.size(1), confidence.size(2)})};
}

}  // namespace colon3r::model
