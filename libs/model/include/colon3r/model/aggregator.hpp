// VGGT's aggregator (VGGT.md §3): DINOv2-with-registers patch embedding, camera and register
// tokens, and `depth` pairs of frame / global attention blocks with QK-norm, LayerScale and 2D
// RoPE. State-dict prefix `aggregator.` (the Vggt module registers it under that name).
#pragma once

#include <ATen/ATen.h>
#include <torch/nn/module.h>

#include <memory>
#include <vector>

#include "colon3r/model/layers.hpp"
#include "colon3r/model/vggt_config.hpp"

namespace colon3r::model {

// DINOv2 ViT with registers as built by VGGT (§3.1): conv stem, cls + registers, absolute
// position embedding resized with antialiased bicubic (float32, by size, offset 0) unless the
// grid matches and H == W, LayerNorm eps 1e-6, LayerScale, plain GELU MLP, final norm.
// Children: patch_embed.proj, blocks.{i}, norm; parameters cls_token [1,1,C],
// pos_embed [1,1+g*g,C], register_tokens [1,R,C], mask_token [1,C] (unused at inference).
class DinoVisionTransformer : public torch::nn::Module, public Initializable {
 public:
  DinoVisionTransformer(const VggtConfig& config, const at::TensorOptions& options);
  // images [N,3,H,W] (ImageNet-normalised, H and W multiples of the patch size)
  // -> final-normed patch tokens [N,(H/p)(W/p),C] (cls and register outputs are dropped).
  at::Tensor Forward(const at::Tensor& images) const;
  // The position embedding [1,1+h*w,C] for an h x w patch grid of an H x W image, in `dtype`.
  at::Tensor InterpolatePosEncoding(int64_t h, int64_t w, int64_t height, int64_t width,
                                    at::ScalarType dtype) const;
  void ResetParameters(at::Generator& generator) override;
  const std::vector<std::shared_ptr<Block>>& blocks() const { return blocks_; }

 private:
  int64_t patch_size_;
  int64_t num_register_tokens_;
  std::shared_ptr<Conv2d> proj_;  // patch_embed.proj
  at::Tensor cls_token_;
  at::Tensor pos_embed_;
  at::Tensor register_tokens_;
  at::Tensor mask_token_;
  std::vector<std::shared_ptr<Block>> blocks_;
  std::shared_ptr<LayerNorm> norm_;
};

struct AggregatorOutput {
  // `depth` entries [B,S,P,2C] = concat(frame block i, global block i) on channels; entries not
  // requested by `keep_layers` are undefined tensors (saves memory).
  std::vector<at::Tensor> layers;
  int64_t patch_start_idx = 0;  // 1 + num_register_tokens: camera token, registers, patches
};

class Aggregator : public torch::nn::Module, public Initializable {
 public:
  Aggregator(const VggtConfig& config, const at::TensorOptions& options);
  // images [B,S,3,H,W] in [0,1] (RGB), dtype of the parameters; keep_layers: indices of the
  // aggregated list to return (empty = all). P = 1 + R + (H/p)(W/p) tokens per frame.
  // checkpoint: the frame and global blocks through CheckpointedForward (activation
  // checkpointing: less memory in training, one more forward of them in the backward).
  AggregatorOutput Forward(const at::Tensor& images, const std::vector<int64_t>& keep_layers = {},
                           bool checkpoint = false) const;
  void ResetParameters(at::Generator& generator) override;

  DinoVisionTransformer& patch_embed() const { return *patch_embed_; }
  const std::vector<std::shared_ptr<Block>>& frame_blocks() const { return frame_blocks_; }
  const std::vector<std::shared_ptr<Block>>& global_blocks() const { return global_blocks_; }

 private:
  VggtConfig config_;
  std::shared_ptr<DinoVisionTransformer> patch_embed_;
  at::Tensor camera_token_;    // [1,2,1,C]: entry 0 for frame 0, entry 1 for the others
  at::Tensor register_token_;  // [1,2,R,C]
  std::vector<std::shared_ptr<Block>> frame_blocks_;
  std::vector<std::shared_ptr<Block>> global_blocks_;
};

}  // namespace colon3r::model
