// What Colon3R trains and what the two gradient branches may update (METHOD.md §2, §3 Eq. 4).
//
// Every parameter of a Vggt belongs to exactly one ParameterGroup, by state-dict key:
//   kLora            *.lora_A, *.lora_B (lora.hpp)                              phi
//   kCameraHead      camera_head.*                                            cam
//   kDepthHead       depth_head.*                                             depth
//   kPointHead       point_head.*                                             point
//   kPatchEmbed      aggregator.patch_embed.* (DINOv2)                        frozen
//   kAggregatorBase  the rest of aggregator.*: camera_token, register_token,  frozen
//                    frame_blocks.*, global_blocks.* base weights
// (the track head is not ported; its tensors are not parameters).
//
// Stage 1 and the source terms of stage 2 update the trainable set {phi, cam, depth, point};
// the target terms (L_cv, L_anc) update only the target branch {phi, depth} (Eq. 4). A trainer
// enforces the routing by differentiating each loss only with respect to its branch:
//
//   RETURN_IF_ERROR(FreezeForAdaptation(model));                    // requires_grad
//   RETURN_IF_ERROR(AccumulateGradients(l_src, TrainableParameters(model)));
//   RETURN_IF_ERROR(AccumulateGradients(lambda_t * l_tgt, TargetBranchParameters(model)));
//
// Training a tiny model from scratch (no pretrained aggregator, no LoRA): FreezeOptions
// {.train_aggregator = true} adds the whole aggregator (patch embedding, tokens, frame and
// global blocks) to both sets; the aggregator then plays the role of phi. It is refused when
// the model carries LoRA adapters (the adapters are then the aggregator's trainable part).
//
// The returned tensors are the model's own parameters (shared storage, not copies).
#pragma once

#include <ATen/ATen.h>

#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "colon3r/core/status.hpp"
#include "colon3r/model/vggt.hpp"

namespace colon3r::model {

enum class ParameterGroup {
  kLora,
  kCameraHead,
  kDepthHead,
  kPointHead,
  kPatchEmbed,
  kAggregatorBase,
};

// "lora", "camera_head", "depth_head", "point_head", "patch_embed", "aggregator_base".
std::string_view ParameterGroupName(ParameterGroup group);

// The group of a Vggt state-dict key (COLON3R_CHECK on a key outside the model's prefixes).
ParameterGroup ParameterGroupOf(const std::string& key);

struct FreezeOptions {
  // Also train the aggregator (all of aggregator.*: patch embedding, tokens, frame and global
  // blocks). For from-scratch training of small models without LoRA; must be false on a model
  // with LoRA adapters.
  bool train_aggregator = false;
};

using NamedTensors = std::vector<std::pair<std::string, at::Tensor>>;

// The parameters of `model` in any of `groups`, by state-dict key, in module order.
NamedTensors NamedParametersIn(const Vggt& model, const std::vector<ParameterGroup>& groups);
std::vector<at::Tensor> ParametersIn(const Vggt& model, const std::vector<ParameterGroup>& groups);

// {kLora, kCameraHead, kDepthHead, kPointHead}, plus kPatchEmbed and kAggregatorBase when
// options.train_aggregator (METHOD.md §2: the trainable set; the source terms' branch).
std::vector<ParameterGroup> TrainableGroups(const FreezeOptions& options = {});
// {kLora, kDepthHead}, plus kPatchEmbed and kAggregatorBase when options.train_aggregator
// (Eq. 4: what the target terms may update).
std::vector<ParameterGroup> TargetBranchGroups(const FreezeOptions& options = {});

std::vector<at::Tensor> TrainableParameters(const Vggt& model, const FreezeOptions& options = {});
NamedTensors NamedTrainableParameters(const Vggt& model, const FreezeOptions& options = {});
std::vector<at::Tensor> TargetBranchParameters(const Vggt& model,
                                               const FreezeOptions& options = {});

// Sets requires_grad = true on the trainable set and false on every other parameter (patch
// embedding, aggregator base weights incl. frame blocks and tokens, unless
// options.train_aggregator), and drops the gradients of the frozen ones.
// InvalidArgument "FreezeOptions.train_aggregator: ..." when train_aggregator is set on a model
// with LoRA adapters (the model is then unchanged).
Status FreezeForAdaptation(Vggt& model, const FreezeOptions& options = {});

// Eq. 4 routing: d loss / d p for p in `parameters` only, added to each p.grad() (created when
// undefined); gradients of other tensors are neither computed nor touched, even when they
// require grad. Parameters the loss does not depend on keep their grad as it was. The graph is
// freed unless retain_graph. InvalidArgument when `loss` is not a scalar that requires grad or a
// parameter does not require grad; c10::Error becomes Internal.
Status AccumulateGradients(const at::Tensor& loss, const std::vector<at::Tensor>& parameters,
                           bool retain_graph = false);
// torch::autograd::grad (allow_unused, no create_graph) whose gradients are safe to read on the
// current stream also when the forward ran the heads on side streams (Vggt::Forward with
// COLON3R_CONCURRENT_TRAINING_HEADS): the side streams' backward work joined into the current
// stream (JoinConcurrentBranches), also inside a graph capture. Every backward of a Vggt forward
// goes through it. c10::Error propagates (callers turn it into their Status).
std::vector<at::Tensor> Gradients(const std::vector<at::Tensor>& outputs,
                                  const std::vector<at::Tensor>& inputs,
                                  const std::vector<at::Tensor>& grad_outputs = {},
                                  bool retain_graph = false);
// AccumulateGradients' second half: scale * grads[i] added to parameters[i].grad() (created, a
// copy, when undefined; grads[i] undefined: left as it was), each in its parameter's layout, in
// two multi-tensor operators. The gradients may be memory that is overwritten later (a CUDA
// graph's outputs): nothing keeps a reference to them. InvalidArgument when the counts differ.
Status AddToGradients(const std::vector<at::Tensor>& grads,
                      const std::vector<at::Tensor>& parameters, double scale = 1.0);

}  // namespace colon3r::model
