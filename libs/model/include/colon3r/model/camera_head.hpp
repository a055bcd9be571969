// VGGT's camera head (VGGT.md §4): adaLN-modulated trunk over the S camera tokens with
// iterative refinement of the 9-D pose encoding absT_quaR_FoV. State-dict prefix `camera_head.`.
#pragma once

#include <ATen/ATen.h>
#include <torch/nn/module.h>

#include <memory>
#include <vector>

#include "colon3r/model/layers.hpp"
#include "colon3r/model/vggt_config.hpp"

namespace colon3r::model {

class CameraHead : public torch::nn::Module, public Initializable {
 public:
  static constexpr int64_t kTargetDim = 9;
  static constexpr int64_t kDefaultIterations = 4;

  CameraHead(const VggtConfig& config, const at::TensorOptions& options);
  // last_tokens: the last aggregated layer [B,S,P,2C] (token 0 of each frame is its camera
  // token) -> `iterations` activated encodings [B,S,9]: T (linear) | quat xyzw (linear) |
  // FoV h,w (ReLU, radians). Iteration k feeds the detached pre-activation sum of steps < k.
  std::vector<at::Tensor> Forward(const at::Tensor& last_tokens,
                                  int64_t iterations = kDefaultIterations) const;
  void ResetParameters(at::Generator& generator) override;
  // From-scratch initialisation only: zeroes the field-of-view rows (7, 8) of the pose branch's
  // output layer and sets their bias so that the default refinement starts at `radians` (each of the
  // kDefaultIterations deltas adds radians / kDefaultIterations). The FoV is activated by a ReLU;
  // with a random bias it starts at 0 for about half the seeds (dead ReLU: infinite focal length,
  // no gradient). The pretrained checkpoint is never touched by this.
  void SetInitialFieldOfView(double radians);
  const std::vector<std::shared_ptr<Block>>& trunk() const { return trunk_; }

 private:
  int64_t dim_;
  std::vector<std::shared_ptr<Block>> trunk_;
  std::shared_ptr<LayerNorm> token_norm_;
  std::shared_ptr<LayerNorm> trunk_norm_;
  at::Tensor empty_pose_tokens_;  // [1,1,9]
  std::shared_ptr<Linear> embed_pose_;
  std::shared_ptr<Linear> pose_ln_modulation_;  // poseLN_modulation.1 (after a SiLU)
  std::shared_ptr<LayerNorm> adaln_norm_;       // eps 1e-6, no affine
  std::shared_ptr<Mlp> pose_branch_;
};

}  // namespace colon3r::model
