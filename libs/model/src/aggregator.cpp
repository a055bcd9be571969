#include "colon3r/model/aggregator.hpp"

#include <algorithm>

#include "colon3r/core/check.hpp"

namespace colon3r::model {
namespace {

// ImageNet statistics, float32 as in the reference (buffers built with torch.FloatTensor and
// cast with the model: in float64 the float32-rounded values are used).
constexpr float kResnetMean[3] = {0.485f, 0.456f, 0.406f};
constexpr float kResnetStd[3] = {0.229f, 0.224f, 0.225f};

// [1,2,n,C] -> [B*S,n,C]: entry 0 for frame 0 of every sequence, entry 1 for frames 1..S-1.
at::Tensor SliceExpandAndFlatten(const at::Tensor& token, int64_t batch, int64_t frames) {
  const int64_t n = token.size(2);
  const int64_t c = token.size(3);
  const at::Tensor first = token.slice(1, 0, 1).expand({batch, 1, n, c});
  const at::Tensor others = token.slice(1, 1, 2).expand({batch, frames - 1, n, c});
  return at::cat({first, others}, 1).reshape({batch * frames, n, c});
}

}  // namespace

DinoVisionTransformer::DinoVisionTransformer(const VggtConfig& config,
                                             const at::TensorOptions& options)
    : torch::nn::Module("DinoVisionTransformer"),
      patch_size_(config.patch_size),
      num_register_tokens_(config.num_register_tokens) {
  const int64_t dim = config.dino_embed_dim;
  const int64_t grid = config.pos_embed_grid();
  auto patch_embed = RegisterContainer(*this, "patch_embed");
  proj_ = patch_embed->register_module(
      "proj", std::make_shared<Conv2d>(3, dim, patch_size_, patch_size_, 0, true, options));
  cls_token_ = register_parameter("cls_token", at::empty({1, 1, dim}, options));
  pos_embed_ = register_parameter("pos_embed", at::empty({1, 1 + grid * grid, dim}, options));
  register_tokens_ =
      register_parameter("register_tokens", at::empty({1, num_register_tokens_, dim}, options));
  mask_token_ = register_parameter("mask_token", at::empty({1, dim}, options));
  BlockOptions block;
  block.dim = dim;
  block.num_heads = config.dino_heads;
  block.norm_eps = 1e-6;
  block.qk_norm = false;
  block.layer_scale = 1.0;
  block.linear_init = LinearInit::kTruncNormal;
  blocks_ = RegisterBlocks(*this, "blocks", config.dino_depth, block, options);
  norm_ = register_module("norm", std::make_shared<LayerNorm>(dim, 1e-6, true, options));
}

void DinoVisionTransformer::ResetParameters(at::Generator& generator) {
  pos_embed_.normal_(0.0, 0.02, generator).clamp_(-2.0, 2.0);
  cls_token_.normal_(0.0, 1e-6, generator);
  register_tokens_.normal_(0.0, 1e-6, generator);
  mask_token_.zero_();
}

at::Tensor DinoVisionTransformer::InterpolatePosEncoding(int64_t h, int64_t w, int64_t height,
                                                         int64_t width,
                                                         at::ScalarType dtype) const {
  const int64_t n = pos_embed_.size(1) - 1;
  if (h * w == n && height == width) return pos_embed_.to(dtype);
  // vggt/layers/vision_transformer.py interpolate_pos_encoding: float32, bicubic, antialias,
  // align_corners False, by size; the cls entry also goes through float32.
  const at::Tensor pos_embed = pos_embed_.to(at::kFloat);
  const int64_t dim = pos_embed.size(2);
  int64_t m = 0;
  while ((m + 1) * (m + 1) <= n) ++m;
  COLON3R_CHECK(m * m == n) << "pos_embed has " << n << " patch entries, not a square grid";
  const at::Tensor cls = pos_embed.select(1, 0);
  // Same (channels-last) strides as the reference's reshape + permute.
  const at::Tensor grid =
      pos_embed.slice(1, 1, 1 + n).reshape({1, m, m, dim}).permute({0, 3, 1, 2});
  const at::Tensor resized = at::_upsample_bicubic2d_aa(grid, {h, w}, /*align_corners=*/false);
  const at::Tensor patches = resized.permute({0, 2, 3, 1}).reshape({1, h * w, dim});
  return at::cat({cls.unsqueeze(0), patches}, 1).to(dtype);
}

at::Tensor DinoVisionTransformer::Forward(const at::Tensor& images) const {
  const int64_t n = images.size(0);
  const int64_t height = images.size(2);
  const int64_t width = images.size(3);
  const int64_t h = height / patch_size_;
  const int64_t w = width / patch_size_;
  at::Tensor x = proj_->Forward(images).flatten(2).transpose(1, 2);  // [N,h*w,C]
  x = at::cat({cls_token_.expand({n, -1, -1}), x}, 1);
  x = x + InterpolatePosEncoding(h, w, height, width, x.scalar_type());
  x = at::cat({x.slice(1, 0, 1), register_tokens_.expand({n, -1, -1}), x.slice(1, 1)}, 1);
  for (const auto& block : blocks_) x = block->Forward(x);
  return norm_->Forward(x).slice(1, 1 + num_register_tokens_);
}

Aggregator::Aggregator(const VggtConfig& config, const at::TensorOptions& options)
    : torch::nn::Module("Aggregator"), config_(config) {
  patch_embed_ =
      register_module("patch_embed", std::make_shared<DinoVisionTransformer>(config, options));
  BlockOptions block;
  block.dim = config.embed_dim;
  block.num_heads = config.num_heads;
  block.norm_eps = 1e-5;
  block.qk_norm = true;
  block.layer_scale = 0.01;
  frame_blocks_ = RegisterBlocks(*this, "frame_blocks", config.depth, block, options);
  global_blocks_ = RegisterBlocks(*this, "global_blocks", config.depth, block, options);
  camera_token_ =
      register_parameter("camera_token", at::empty({1, 2, 1, config.embed_dim}, options));
  register_token_ = register_parameter(
      "register_token", at::empty({1, 2, config.num_register_tokens, config.embed_dim}, options));
}

void Aggregator::ResetParameters(at::Generator& generator) {
  camera_token_.normal_(0.0, 1e-6, generator);
  register_token_.normal_(0.0, 1e-6, generator);
}

AggregatorOutput Aggregator::Forward(const at::Tensor& images,
                                     const std::vector<int64_t>& keep_layers,
                                     bool checkpoint) const {
  const int64_t batch = images.size(0);
  const int64_t frames = images.size(1);
  const int64_t height = images.size(3);
  const int64_t width = images.size(4);
  const int64_t h = height / config_.patch_size;
  const int64_t w = width / config_.patch_size;
  const auto dtype = images.scalar_type();
  // The ImageNet statistics as float32 values cast to the images' dtype, filled on the device
  // (no host -> device copy: the forward stays CUDA-graph capturable).
  const auto f32 = at::TensorOptions().dtype(at::kFloat).device(images.device());
  at::Tensor mean = at::empty({3}, f32);
  at::Tensor stdev = at::empty({3}, f32);
  for (int64_t i = 0; i < 3; ++i) {
    mean[i].fill_(kResnetMean[i]);
    stdev[i].fill_(kResnetStd[i]);
  }
  mean = mean.to(dtype).view({1, 1, 3, 1, 1});
  stdev = stdev.to(dtype).view({1, 1, 3, 1, 1});
  const at::Tensor normalized = (images - mean) / stdev;

  const at::Tensor patch_tokens =
      patch_embed_->Forward(normalized.reshape({batch * frames, 3, height, width}));
  at::Tensor tokens = at::cat({SliceExpandAndFlatten(camera_token_, batch, frames),
                               SliceExpandAndFlatten(register_token_, batch, frames), patch_tokens},
                              1);
  const int64_t p = tokens.size(1);
  const int64_t c = tokens.size(2);
  const int64_t special = config_.patch_start_idx();

  // (y+1, x+1) per patch in row-major order, (0,0) for the special tokens.
  const auto i64 = at::TensorOptions().dtype(at::kLong).device(images.device());
  const at::Tensor grid = at::cartesian_prod({at::arange(h, i64), at::arange(w, i64)}) + 1;
  const at::Tensor frame_pos = at::cat({at::zeros({special, 2}, i64), grid}, 0);  // [P,2]
  // Every frame (and every batch element) shares one position table: batch 1, broadcast.
  const int64_t table_length = std::max(h, w) + 1;
  const Rope2D frame_rope(frame_pos.unsqueeze(0), config_.head_dim(), dtype, 100.0, table_length);
  const Rope2D global_rope(frame_pos.repeat({frames, 1}).unsqueeze(0), config_.head_dim(), dtype,
                           100.0, table_length);

  std::vector<bool> keep(config_.depth, keep_layers.empty());
  for (int64_t layer : keep_layers) {
    COLON3R_CHECK(layer >= 0 && layer < config_.depth) << "aggregated layer " << layer;
    keep[layer] = true;
  }
  AggregatorOutput out;
  out.patch_start_idx = special;
  out.layers.resize(config_.depth);
  auto run = [checkpoint](const Block& block, const at::Tensor& x, const Rope2D& rope) {
    return checkpoint ? CheckpointedForward(block, x, &rope) : block.Forward(x, &rope);
  };
  for (int64_t i = 0; i < config_.depth; ++i) {
    tokens = run(*frame_blocks_[i], tokens.reshape({batch * frames, p, c}), frame_rope);
    const at::Tensor frame_out = tokens.reshape({batch, frames, p, c});
    tokens = run(*global_blocks_[i], tokens.reshape({batch, frames * p, c}), global_rope);
    if (keep[i]) out.layers[i] = at::cat({frame_out, tokens.reshape({batch, frames, p, c})}, -1);
  }
  return out;
}

}  // namespace colon3r::model
