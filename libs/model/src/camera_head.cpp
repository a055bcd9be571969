#include "colon3r/model/camera_head.hpp"

#include <c10/core/GradMode.h>

namespace colon3r::model {

CameraHead::CameraHead(const VggtConfig& config, const at::TensorOptions& options)
    : torch::nn::Module("CameraHead"), dim_(2 * config.embed_dim) {
  BlockOptions block;
  block.dim = dim_;
  block.num_heads = config.camera_heads;
  block.norm_eps = 1e-5;
  block.qk_norm = false;
  block.layer_scale = 0.01;
  trunk_ = RegisterBlocks(*this, "trunk", config.camera_trunk_depth, block, options);
  token_norm_ =
      register_module("token_norm", std::make_shared<LayerNorm>(dim_, 1e-5, true, options));
  trunk_norm_ =
      register_module("trunk_norm", std::make_shared<LayerNorm>(dim_, 1e-5, true, options));
  empty_pose_tokens_ =
      register_parameter("empty_pose_tokens", at::empty({1, 1, kTargetDim}, options));
  embed_pose_ =
      register_module("embed_pose", std::make_shared<Linear>(kTargetDim, dim_, true, options));
  auto modulation = RegisterContainer(*this, "poseLN_modulation");  // [0] SiLU, [1] Linear
  pose_ln_modulation_ =
      modulation->register_module("1", std::make_shared<Linear>(dim_, 3 * dim_, true, options));
  adaln_norm_ =
      register_module("adaln_norm", std::make_shared<LayerNorm>(dim_, 1e-6, false, options));
  pose_branch_ =
      register_module("pose_branch", std::make_shared<Mlp>(dim_, dim_ / 2, kTargetDim, options));
}

void CameraHead::ResetParameters(at::Generator& /*generator*/) { empty_pose_tokens_.zero_(); }

void CameraHead::SetInitialFieldOfView(double radians) {
  c10::NoGradGuard no_grad;
  pose_branch_->fc2().weight().slice(0, 7, 9).zero_();
  pose_branch_->fc2().bias().slice(0, 7, 9).fill_(radians / kDefaultIterations);
}

std::vector<at::Tensor> CameraHead::Forward(const at::Tensor& last_tokens,
                                            int64_t iterations) const {
  const at::Tensor pose_tokens = token_norm_->Forward(last_tokens.select(2, 0));  // [B,S,2C]
  const int64_t batch = pose_tokens.size(0);
  const int64_t frames = pose_tokens.size(1);
  const at::Tensor normed = adaln_norm_->Forward(pose_tokens);
  at::Tensor pred;  // pre-activation accumulated encoding
  std::vector<at::Tensor> out;
  for (int64_t k = 0; k < iterations; ++k) {
    at::Tensor module_input;
    if (!pred.defined()) {
      module_input = embed_pose_->Forward(empty_pose_tokens_.expand({batch, frames, -1}));
    } else {
      pred = pred.detach();
      module_input = embed_pose_->Forward(pred);
    }
    const auto chunks = pose_ln_modulation_->Forward(at::silu(module_input)).chunk(3, -1);
    const at::Tensor& shift = chunks[0];
    const at::Tensor& scale = chunks[1];
    const at::Tensor& gate = chunks[2];
    at::Tensor z = gate * (normed * (1 + scale) + shift) + pose_tokens;
    for (const auto& block : trunk_) z = block->Forward(z);
    const at::Tensor delta = pose_branch_->Forward(trunk_norm_->Forward(z));
    pred = pred.defined() ? pred + delta : delta;
    out.push_back(at::cat({pred.slice(-1, 0, 7), at::relu(pred.slice(-1, 7, 9))}, -1));
  }
  return out;
}

}  // namespace colon3r::model
