#include "colon3r/model/lora.hpp"

#include <ATen/CPUGeneratorImpl.h>
#include <c10/core/GradMode.h>

#include <cmath>
#include <map>
#include <memory>
#include <sstream>
#include <utility>

#include "colon3r/model/layers.hpp"

namespace colon3r::model {
namespace {

constexpr const char kGlobalBlocksPrefix[] = "aggregator.global_blocks.";

bool EndsWith(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() &&
         s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

// Every Linear of the model with an adapter, by module key, in module order.
std::vector<std::pair<std::string, Linear*>> AdaptedLinears(const Vggt& model) {
  std::vector<std::pair<std::string, Linear*>> out;
  for (const auto& item : model.named_modules(/*name_prefix=*/"", /*include_self=*/false)) {
    if (auto* linear = dynamic_cast<Linear*>(item.value().get())) {
      if (linear->has_low_rank_adapter()) out.emplace_back(item.key(), linear);
    }
  }
  return out;
}

// A fresh adapter for `linear`: A = U(+-1/sqrt(in)) (kaiming_uniform with a = sqrt(5), as PEFT),
// drawn on the CPU so that the values do not depend on the device; B = 0.
std::pair<at::Tensor, at::Tensor> FreshAdapter(const Linear& linear, int64_t rank,
                                               at::Generator& generator) {
  const at::TensorOptions options = linear.weight().options();
  const double bound = 1.0 / std::sqrt(static_cast<double>(linear.in_features()));
  at::Tensor a = at::empty({rank, linear.in_features()}, options.device(at::kCPU));
  a.uniform_(-bound, bound, generator);
  a = a.to(options.device());
  at::Tensor b = at::zeros({linear.out_features(), rank}, options);
  return {a, b};
}

// Parses "aggregator.global_blocks.<i>.attn.<name>" into (i, name); false otherwise.
bool ParseGlobalAttentionKey(const std::string& key, int64_t* block, std::string* name) {
  if (key.rfind(kGlobalBlocksPrefix, 0) != 0) return false;
  const std::string rest = key.substr(sizeof(kGlobalBlocksPrefix) - 1);
  const size_t dot = rest.find('.');
  if (dot == std::string::npos || dot == 0) return false;
  const std::string index = rest.substr(0, dot);
  for (char c : index) {
    if (c < '0' || c > '9') return false;
  }
  const std::string tail = rest.substr(dot);
  if (tail != ".attn.qkv" && tail != ".attn.proj") return false;
  *block = std::stoll(index);
  *name = tail.substr(6);
  return true;
}

}  // namespace

Status LoraOptions::Validate() const {
  if (rank < 1) {
    return InvalidArgumentError("LoraOptions.rank = " + std::to_string(rank) + ": must be >= 1");
  }
  if (!(alpha > 0) || !std::isfinite(alpha)) {
    std::ostringstream os;
    os << "LoraOptions.alpha = " << alpha << ": must be finite and > 0";
    return InvalidArgumentError(os.str());
  }
  if (last_global_blocks < 0) {
    return InvalidArgumentError("LoraOptions.last_global_blocks = " +
                                std::to_string(last_global_blocks) + ": must be >= 0");
  }
  return OkStatus();
}

Status ApplyLora(Vggt& model, const LoraOptions& options, uint64_t seed) {
  RETURN_IF_ERROR(options.Validate());
  const int64_t depth = model.config().depth;
  if (options.last_global_blocks > depth) {
    return InvalidArgumentError(
        "LoraOptions.last_global_blocks = " + std::to_string(options.last_global_blocks) +
        ": must be <= VggtConfig.depth = " + std::to_string(depth) +
        " (the number of global blocks)");
  }
  if (HasLora(model)) {
    return FailedPreconditionError(
        "ApplyLora: the model already has LoRA adapters (" +
        std::to_string(LoraParameterNames(model).size()) +
        " tensors); merge them (MergeLora) or build a fresh model first");
  }
  const auto& blocks = model.aggregator().global_blocks();
  at::Generator generator = at::make_generator<at::CPUGeneratorImpl>(seed);
  c10::NoGradGuard no_grad;
  // Draw every adapter before attaching any, so that nothing is attached if a draw throws.
  std::vector<std::pair<Linear*, std::pair<at::Tensor, at::Tensor>>> adapters;
  try {
    for (int64_t i = depth - options.last_global_blocks; i < depth; ++i) {
      for (Linear* linear : {&blocks[i]->attn().qkv(), &blocks[i]->attn().proj()}) {
        adapters.emplace_back(linear, FreshAdapter(*linear, options.rank, generator));
      }
    }
  } catch (const c10::Error& e) {
    return InternalError(std::string("ApplyLora: allocating adapters failed: ") +
                         e.what_without_backtrace());
  }
  for (auto& [linear, ab] : adapters)
    linear->AttachLowRankAdapter(ab.first, ab.second, options.alpha);
  return OkStatus();
}

Result<std::optional<LoraOptions>> AppliedLora(const Vggt& model) {
  const auto adapted = AdaptedLinears(model);
  if (adapted.empty()) return std::optional<LoraOptions>();
  const int64_t depth = model.config().depth;
  LoraOptions options;
  options.rank = static_cast<int>(adapted.front().second->lora_rank());
  options.alpha = adapted.front().second->lora_alpha();
  std::map<int64_t, int> layers_per_block;
  for (const auto& [key, linear] : adapted) {
    int64_t block = 0;
    std::string name;
    if (!ParseGlobalAttentionKey(key, &block, &name)) {
      return InternalError("LoRA adapter on '" + key +
                           "': only aggregator.global_blocks.{i}.attn.{qkv,proj} are adapted");
    }
    if (linear->lora_rank() != options.rank || linear->lora_alpha() != options.alpha) {
      std::ostringstream os;
      os << "LoRA adapter on '" << key << "' has rank " << linear->lora_rank() << " alpha "
         << linear->lora_alpha() << ", the first one rank " << options.rank << " alpha "
         << options.alpha;
      return InternalError(os.str());
    }
    ++layers_per_block[block];
  }
  options.last_global_blocks = static_cast<int>(layers_per_block.size());
  for (int64_t i = depth - options.last_global_blocks; i < depth; ++i) {
    const auto it = layers_per_block.find(i);
    if (it == layers_per_block.end() || it->second != 2) {
      return InternalError("LoRA adapters do not cover qkv and proj of the last " +
                           std::to_string(options.last_global_blocks) + " global blocks (block " +
                           std::to_string(i) + ")");
    }
  }
  return std::optional<LoraOptions>(options);
}

bool HasLora(const Vggt& model) { return !AdaptedLinears(model).empty(); }

void MergeLora(Vggt& model) {
  c10::NoGradGuard no_grad;
  for (const auto& [key, linear] : AdaptedLinears(model)) {
    const double scale = linear->lora_alpha() / static_cast<double>(linear->lora_rank());
    at::Tensor weight = linear->weight();
    weight.add_(at::matmul(linear->lora_b(), linear->lora_a()), scale);
    linear->DetachLowRankAdapter();
  }
}

std::vector<std::string> LoraParameterNames(const Vggt& model) {
  std::vector<std::string> names;
  for (const auto& [key, linear] : AdaptedLinears(model)) {
    names.push_back(key + kLoraASuffix);
    names.push_back(key + kLoraBSuffix);
  }
  return names;
}

bool IsLoraKey(const std::string& key) {
  return EndsWith(key, kLoraASuffix) || EndsWith(key, kLoraBSuffix);
}

}  // namespace colon3r::model
