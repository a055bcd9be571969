#include "colon3r/model/parameter_groups.hpp"

#include <c10/core/GradMode.h>
#include <c10/util/Exception.h>
#include <torch/csrc/autograd/autograd.h>

#include <algorithm>
#include <utility>
#include <vector>

#include "colon3r/core/check.hpp"
#include "colon3r/model/lora.hpp"
#include "colon3r/tensor/layout.hpp"
#include "colon3r/tensor/torch_compat.hpp"

namespace colon3r::model {
namespace {

bool StartsWith(const std::string& s, const char* prefix) { return s.rfind(prefix, 0) == 0; }

bool Contains(const std::vector<ParameterGroup>& groups, ParameterGroup group) {
  return std::find(groups.begin(), groups.end(), group) != groups.end();
}

std::vector<ParameterGroup> WithAggregator(std::vector<ParameterGroup> groups,
                                           const FreezeOptions& options) {
  if (options.train_aggregator) {
    groups.push_back(ParameterGroup::kPatchEmbed);
    groups.push_back(ParameterGroup::kAggregatorBase);
  }
  return groups;
}

std::vector<at::Tensor> Values(const NamedTensors& named) {
  std::vector<at::Tensor> out;
  out.reserve(named.size());
  for (const auto& item : named) out.push_back(item.second);
  return out;
}

}  // namespace

std::string_view ParameterGroupName(ParameterGroup group) {
  switch (group) {
    case ParameterGroup::kLora:
      return "lora";
    case ParameterGroup::kCameraHead:
      return "camera_head";
    case ParameterGroup::kDepthHead:
      return "depth_head";
    case ParameterGroup::kPointHead:
      return "point_head";
    case ParameterGroup::kPatchEmbed:
      return "patch_embed";
    case ParameterGroup::kAggregatorBase:
      return "aggregator_base";
  }
  return "unknown";
}

ParameterGroup ParameterGroupOf(const std::string& key) {
  // LoRA first: adapters live under aggregator.global_blocks.* keys.
  if (IsLoraKey(key)) return ParameterGroup::kLora;
  if (StartsWith(key, "camera_head.")) return ParameterGroup::kCameraHead;
  if (StartsWith(key, "depth_head.")) return ParameterGroup::kDepthHead;
  if (StartsWith(key, "point_head.")) return ParameterGroup::kPointHead;
  if (StartsWith(key, "aggregator.patch_embed.")) return ParameterGroup::kPatchEmbed;
  COLON3R_CHECK(StartsWith(key, "aggregator.")) << "'" << key << "' is not a VGGT parameter key";
  return ParameterGroup::kAggregatorBase;
}

NamedTensors NamedParametersIn(const Vggt& model, const std::vector<ParameterGroup>& groups) {
  NamedTensors out;
  for (const auto& item : model.named_parameters(/*recurse=*/true)) {
    if (Contains(groups, ParameterGroupOf(item.key()))) out.emplace_back(item.key(), item.value());
  }
  return out;
}

std::vector<at::Tensor> ParametersIn(const Vggt& model, const std::vector<ParameterGroup>& groups) {
  return Values(NamedParametersIn(model, groups));
}

std::vector<ParameterGroup> TrainableGroups(const FreezeOptions& options) {
  return WithAggregator({ParameterGroup::kLora, ParameterGroup::kCameraHead,
                         ParameterGroup::kDepthHead, ParameterGroup::kPointHead},
                        options);
}

std::vector<ParameterGroup> TargetBranchGroups(const FreezeOptions& options) {
  return WithAggregator({ParameterGroup::kLora, ParameterGroup::kDepthHead}, options);
}

std::vector<at::Tensor> TrainableParameters(const Vggt& model, const FreezeOptions& options) {
  return ParametersIn(model, TrainableGroups(options));
}

NamedTensors NamedTrainableParameters(const Vggt& model, const FreezeOptions& options) {
  return NamedParametersIn(model, TrainableGroups(options));
}

std::vector<at::Tensor> TargetBranchParameters(const Vggt& model, const FreezeOptions& options) {
  return ParametersIn(model, TargetBranchGroups(options));
}

Status FreezeForAdaptation(Vggt& model, const FreezeOptions& options) {
  if (options.train_aggregator && HasLora(model)) {
    return InvalidArgumentError(
        "FreezeOptions.train_aggregator = true: must be false on a model with LoRA adapters "
        "(the adapters are the aggregator's trainable part; METHOD.md §2)");
  }
  const std::vector<ParameterGroup> trainable = TrainableGroups(options);
  for (auto& item : model.named_parameters(/*recurse=*/true)) {
    at::Tensor& p = item.value();
    const bool train = Contains(trainable, ParameterGroupOf(item.key()));
    p.set_requires_grad(train);
    if (!train && p.grad().defined()) p.mutable_grad() = at::Tensor();
  }
  return OkStatus();
}

Status AccumulateGradients(const at::Tensor& loss, const std::vector<at::Tensor>& parameters,
                           bool retain_graph) {
  if (!loss.defined() || loss.numel() != 1 || !loss.requires_grad()) {
    return InvalidArgumentError(
        "AccumulateGradients: loss must be a defined one-element tensor that requires grad");
  }
  for (size_t i = 0; i < parameters.size(); ++i) {
    if (!parameters[i].defined() || !parameters[i].requires_grad()) {
      return InvalidArgumentError("AccumulateGradients: parameter " + std::to_string(i) +
                                  " does not require grad (frozen by FreezeForAdaptation?)");
    }
  }
  if (parameters.empty()) return OkStatus();
  try {
    const std::vector<at::Tensor> grads =
        Gradients({loss.reshape({})}, parameters, /*grad_outputs=*/{}, retain_graph);
    return AddToGradients(grads, parameters);
  } catch (const c10::Error& e) {
    return InternalError(std::string("AccumulateGradients: ") + e.what_without_backtrace());
  }
}

std::vector<at::Tensor> Gradients(const std::vector<at::Tensor>& outputs,
                                  const std::vector<at::Tensor>& inputs,
                                  const std::vector<at::Tensor>& grad_outputs,
                                  bool retain_graph) {
  std::vector<at::Tensor> grads =
      torch::autograd::grad(outputs, inputs, grad_outputs, retain_graph,
                            /*create_graph=*/false, /*allow_unused=*/true);
  if (!inputs.empty()) JoinConcurrentBranches(inputs.front().device(), grads);
  return grads;
}

Status AddToGradients(const std::vector<at::Tensor>& grads,
                      const std::vector<at::Tensor>& parameters, double scale) {
  if (grads.size() != parameters.size()) {
    return InvalidArgumentError("AddToGradients: " + std::to_string(grads.size()) +
                                " gradients for " + std::to_string(parameters.size()) +
                                " parameters");
  }
  try {
    c10::NoGradGuard no_grad;
    // Two multi-tensor operators for the whole set (the added gradients, the fresh copies)
    // instead of one per parameter: ~360 fewer host dispatches per update of the `small` preset.
    // Each gradient in its parameter's layout (a channels-last convolution weight's gradient
    // may come back contiguous): multi-tensor operators take their fast path (a few kernels for
    // the whole list) only when every pair of tensors has the same strides; one mismatched pair
    // sends the whole list, here and in the optimizer, through one kernel per tensor.
    std::vector<at::Tensor> existing, added, fresh;
    std::vector<size_t> fresh_index;
    for (size_t i = 0; i < parameters.size(); ++i) {
      if (!grads[i].defined()) continue;
      const at::Tensor& grad = parameters[i].grad();
      const at::Tensor g = InLayoutOf(grads[i], parameters[i]);
      if (grad.defined()) {
        existing.push_back(grad);
        added.push_back(InLayoutOf(g, grad));
      } else {
        fresh.push_back(g);
        fresh_index.push_back(i);
      }
    }
    if (!existing.empty()) at::_foreach_add_(existing, added, scale);
    if (!fresh.empty()) {
      std::vector<at::Tensor> copies = at::_foreach_mul(fresh, scale);  // copies (x 1: exact)
      for (size_t j = 0; j < fresh_index.size(); ++j) {
        parameters[fresh_index[j]].mutable_grad() = std::move(copies[j]);
      }
    }
  } catch (const c10::Error& e) {
    return InternalError(std::string("AddToGradients: ") + e.what_without_backtrace());
  }
  return OkStatus();
}

}  // namespace colon3r::model
