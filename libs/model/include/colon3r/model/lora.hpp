// Low-rank adaptation (LoRA, Hu et al. 2021; PEFT's `LoraLayer`) of VGGT's global attention:
// the trainable parameter set `phi` of METHOD.md §2 (rank 16 on attn.qkv and attn.proj of the
// final 12 global blocks by default, configs/ `lora { ... }`).
//
// Each adapted Linear computes
//     y = W x + b + (alpha / r) * B (A x)
// with A [r,in] and B [out,r] in the dtype and device of W. A fresh adapter has
// A ~ kaiming_uniform(a = sqrt(5)) = U(-1/sqrt(in), +1/sqrt(in)) (PEFT's default init) and
// B = 0, so it leaves every output bit-identical until B is trained. No dropout.
//
// State-dict names. The adapter tensors are parameters of the Linear they adapt:
//     <linear key>.lora_A   [r,in]      e.g. aggregator.global_blocks.23.attn.qkv.lora_A  [16,1024]
//     <linear key>.lora_B   [out,r]     e.g. aggregator.global_blocks.23.attn.qkv.lora_B  [3072,16]
// for <linear key> = aggregator.global_blocks.{i}.attn.{qkv,proj}, i in [depth - N, depth).
// They appear in Vggt::named_parameters(), are saved by SaveVggtWeights / SaveCheckpoint and
// loaded strictly (checkpoint.hpp): a file with lora_* keys does not load into a model without
// the same adapters, nor the reverse. (PEFT names them `...qkv.lora_A.default.weight`; Colon3R
// checkpoints drop the adapter name and `.weight`.)
//
// Not thread-safe against concurrent Forward(): apply / merge before running the model.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "colon3r/core/status.hpp"
#include "colon3r/model/vggt.hpp"

namespace colon3r::model {

// Suffixes of the adapter parameters under the adapted Linear's key.
inline constexpr const char kLoraASuffix[] = ".lora_A";
inline constexpr const char kLoraBSuffix[] = ".lora_B";

struct LoraOptions {
  // r: rank of the update B A. >= 1.
  int rank = 16;
  // Scale numerator: the update is multiplied by alpha / rank. > 0 and finite.
  double alpha = 16;
  // N: adapt the last N global blocks (qkv and proj of each). In [0, VggtConfig.depth]; 0 adds
  // nothing (ApplyLora is then a no-op).
  int last_global_blocks = 12;

  // InvalidArgument naming the field ("LoraOptions.rank = 0: must be >= 1").
  Status Validate() const;
  bool operator==(const LoraOptions& other) const {
    return rank == other.rank && alpha == other.alpha &&
           last_global_blocks == other.last_global_blocks;
  }
  bool operator!=(const LoraOptions& other) const { return !(*this == other); }
};

// Adds fresh adapters (A seeded by `seed` through a CPU generator, deterministic across
// devices; B = 0) to attn.qkv and attn.proj of global blocks depth-N .. depth-1, in block order,
// qkv before proj. New parameters have requires_grad = true.
// Errors: InvalidArgument from Validate(), or when last_global_blocks > model.config().depth
// ("LoraOptions.last_global_blocks = 12: must be <= VggtConfig.depth = 4");
// FailedPrecondition when the model already has adapters. On error the model is unchanged.
Status ApplyLora(Vggt& model, const LoraOptions& options, uint64_t seed);

// The options of the adapters the model carries (rank, alpha, number of adapted trailing global
// blocks), or nullopt without adapters. Internal error when the adapters are not the layout
// ApplyLora makes (ranks / alphas differ, gaps, adapters outside global-block attention).
Result<std::optional<LoraOptions>> AppliedLora(const Vggt& model);

// True when any Linear of the model has an adapter.
bool HasLora(const Vggt& model);

// Folds every adapter into its weight, W += (alpha / r) B A (computed in the weight's dtype,
// without autograd), and removes lora_A / lora_B from the model, which then has exactly the
// plain VGGT state dict. Outputs are unchanged up to rounding (1e-12 relative in float64).
// No-op without adapters.
void MergeLora(Vggt& model);

// The state-dict keys of the adapter tensors of `model` (lora_A and lora_B), in module order.
std::vector<std::string> LoraParameterNames(const Vggt& model);

// True for a state-dict key of an adapter tensor (ends with .lora_A or .lora_B).
bool IsLoraKey(const std::string& key);

}  // namespace colon3r::model
