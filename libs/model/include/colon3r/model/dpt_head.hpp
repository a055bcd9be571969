// VGGT's DPT heads for depth and world points (VGGT.md §5): four tapped aggregator layers,
// projections + UV positional embedding + resize, RefineNet fusion (bilinear, align_corners
// True; residual units whose skip adds the in-place-ReLU'd input), full-resolution output.
// State-dict prefixes `depth_head.` / `point_head.`.
#pragma once

#include <ATen/ATen.h>
#include <torch/nn/module.h>

#include <memory>
#include <utility>
#include <vector>

#include "colon3r/model/layers.hpp"
#include "colon3r/model/vggt_config.hpp"

namespace colon3r::model {

enum class DptActivation {
  kExp,     // depth = exp(x)                          (output_dim 2)
  kInvLog,  // points = sign(x) * expm1(|x|)          (output_dim 4)
};

struct DptOutput {
  at::Tensor values;      // [B,S,H,W,output_dim-1] (depth [..,1] or points [..,3])
  at::Tensor confidence;  // [B,S,H,W], 1 + exp(c) > 1
};

class FeatureFusionBlock;  // dpt_head.cpp

// Without autograd, the DPT heads can take their token maps into the convolutions as
// channels-last views ([N,C,h,w] with NHWC memory, which the tokens already have: no transpose
// copy), so that cuDNN runs its NHWC tensor-core kernels and every later convolution, resize and
// sum stays channels-last. The same values as the contiguous layout up to the convolution
// algorithms' summation order (tested on the CPU and the GPU). Off by default until its gain is
// measured (PERF.md); on with COLON3R_CHANNELS_LAST_HEADS=on (or 1); process-wide, for the A/B
// and the tests.
void SetChannelsLastHeads(bool enabled);
bool ChannelsLastHeadsEnabled();

// Without autograd and autocast on CUDA, the heads' bilinear resizes (the fusion blocks' 2x
// upsamples, the final resize to the image size) of channels-last maps run as the project's
// vectorised NHWC kernel (src/upsample_nhwc.cu: 16 bytes of channels per thread) instead of
// LibTorch's, which ran at ~1/10 of HBM speed in the 8-frame VGGT-1B profile (9.7 ms in 10 calls);
// LibTorch's formula, so the same values up to the float rounding of its order (GPU test
// CudaUpsample.NhwcKernelEqualsLibTorch). Other layouts, dtypes or channel counts take LibTorch's
// kernel. On by default since measured (-6.6 ms of 119.1 at 8 frames, -25.9 of 813.4 at 32, on an
// H100); off with COLON3R_FAST_UPSAMPLE=off (or 0); process-wide.
void SetFastUpsample(bool enabled);
bool FastUpsampleEnabled();

// The heads' resize: at::upsample_bilinear2d (align_corners true), or the kernel above where it
// applies. [N,C,h,w] -> [N,C,height,width], in x's memory format.
at::Tensor ResizeBilinear(const at::Tensor& x, int64_t height, int64_t width);

// Without autograd and autocast on CUDA, the element-wise tail of the heads' convolutions (the
// bias, the UV positional embedding, a ReLU, a residual) on channels-last maps runs as one
// project kernel (src/nhwc_epilogue.cu: 16 bytes of channels per thread) instead of LibTorch's
// broadcast bias add (~0.7 TB/s on a channels-last output: 7.1 ms in 69 calls of the 8-frame
// VGGT-1B profile) and the separate adds and ReLUs. The terms are summed in float32 and rounded
// once (GPU test CudaEpilogue.*). Other layouts, dtypes or channel counts take the operators. On
// by default since measured (-3.9 ms of 111.7 at 8 frames, -7.6 of 774.9 at 32, on an H100); off
// with COLON3R_FUSED_HEAD_EPILOGUE=off (or 0); process-wide.
void SetFusedHeadEpilogue(bool enabled);
bool FusedHeadEpilogueEnabled();

// The terms after a convolution (ConvolutionEpilogue): each optional.
struct ConvEpilogue {
  // > 0: the UV positional embedding of an image of this size (§5, _apply_pos_embed: float64
  // tables cast to float32, times 0.1), made for the map's own channels, size and dtype (under
  // autocast the convolution's output dtype).
  int64_t uv_width = 0, uv_height = 0;
  at::Tensor skip;    // [N,C,h,w]: added
  bool relu = false;  // ReLU last

  static ConvEpilogue Uv(int64_t width, int64_t height) {
    ConvEpilogue e;
    e.uv_width = width;
    e.uv_height = height;
    return e;
  }
  static ConvEpilogue Skip(at::Tensor skip) {
    ConvEpilogue e;
    e.skip = std::move(skip);
    return e;
  }
  static ConvEpilogue Relu() {
    ConvEpilogue e;
    e.relu = true;
    return e;
  }
};

// act(x + bias + uv + skip) for x [N,C,h,w] (bias [C] or undefined): the kernel above where it
// applies (x then is overwritten and returned), else the operators in that order.
at::Tensor ConvolutionEpilogue(at::Tensor x, const at::Tensor& bias, const ConvEpilogue& epilogue);

class DptHead : public torch::nn::Module {
 public:
  static constexpr int64_t kFramesChunkSize = 8;  // frames per pass (no numeric effect)

  DptHead(const VggtConfig& config, int64_t output_dim, DptActivation activation,
          const at::TensorOptions& options);
  // layers: the aggregated list (entries config.dpt_layers must be defined, [B,S,P,2C]);
  // height, width: the input image size (pixels); patch_start_idx: first patch token.
  DptOutput Forward(const std::vector<at::Tensor>& layers, int64_t height, int64_t width,
                    int64_t patch_start_idx) const;

 private:
  DptOutput ForwardFrames(const std::vector<at::Tensor>& layers, int64_t height, int64_t width,
                          int64_t patch_start_idx, int64_t begin, int64_t end) const;

  int64_t patch_size_;
  int64_t output_dim_;
  DptActivation activation_;
  std::vector<int64_t> layer_indices_;
  std::shared_ptr<LayerNorm> norm_;
  std::vector<std::shared_ptr<Conv2d>> projects_;
  std::shared_ptr<ConvTranspose2d> resize0_;  // x4
  std::shared_ptr<ConvTranspose2d> resize1_;  // x2
  std::shared_ptr<Conv2d> resize3_;           // /2 (index 2 is the identity)
  std::vector<std::shared_ptr<Conv2d>> layer_rn_;
  std::vector<std::shared_ptr<FeatureFusionBlock>> refinenets_;  // refinenet1..4
  std::shared_ptr<Conv2d> output_conv1_;
  std::shared_ptr<Conv2d> output_conv2_0_;
  std::shared_ptr<Conv2d> output_conv2_2_;
};


}  // namespace colon3r::model
