// VGGT weights in safetensors files with the official state-dict key names (VGGT.md §7):
// the HF `facebook/VGGT-1B` model.safetensors, the parity fixture, Colon3R's own checkpoints.
// Loading is strict by key name; `track_head.*` tensors (not ported) are kept aside unchanged
// and written back by SaveVggtWeights. Float32, bfloat16, float16 and float64 files are accepted
// and converted to the model's dtype.
#pragma once

#include <ATen/ATen.h>

#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "colon3r/core/safetensors.hpp"
#include "colon3r/core/status.hpp"
#include "colon3r/model/vggt.hpp"
#include "colon3r/model/vggt_config.hpp"

namespace colon3r::model {

// Prefix of the checkpoint tensors that are kept aside instead of loaded.
inline constexpr const char kTrackHeadPrefix[] = "track_head.";
// Metadata key of the config JSON (VggtConfig::ToJson()).
inline constexpr const char kConfigMetadataKey[] = "config";

// The (key, shape) list of the state dict of a model built from `config`, in module order,
// without the track head. Computed from modules built on the meta device (no memory).
std::vector<std::pair<std::string, std::vector<int64_t>>> VggtStateDictShapes(
    const VggtConfig& config);

// The config in `file`'s metadata. NotFound when the file has no "config" entry (the official
// checkpoint has none: it is Vggt1B()); InvalidArgument from VggtConfig::FromJson.
Result<VggtConfig> ReadVggtConfig(const SafetensorsFile& file);

// Checks that `file` holds exactly the state dict of `config` (plus optional track_head.*):
// - missing / unexpected keys: InvalidArgument listing the first 10 of each and both counts;
// - a tensor of another shape: InvalidArgument "tensor '<key>' has shape [..], the config
//   expects [..]";
// - a non-floating dtype: InvalidArgument naming the tensor.
Status ValidateConfigAgainstWeights(const VggtConfig& config, const SafetensorsFile& file);

// Loads `path` into `model` strictly (the checks of ValidateConfigAgainstWeights against the
// model's own parameters), converting to each parameter's dtype; the track_head.* tensors
// replace model.kept_tensors(). On a key, shape or dtype error the model is left unchanged.
// LoRA adapters (lora.hpp) are parameters like any other: a file with `*.lora_A` / `*.lora_B`
// keys loads only into a model with the same adapters (ApplyLora first), and a model with
// adapters only from a file that has them; otherwise InvalidArgument "LoRA adapters do not
// match" naming the keys on each side (first 10) and their counts.
Status LoadVggtWeights(const std::string& path, Vggt& model);

// Builds the model of the file's config (`config` when given; else the metadata config; else
// Vggt1B()), loads it and converts it to `dtype` (at::kFloat or at::kDouble).
Result<std::shared_ptr<Vggt>> LoadVggt(const std::string& path, at::ScalarType dtype = at::kFloat,
                                       const std::optional<VggtConfig>& config = std::nullopt);

// Writes the model's parameters under their official names (converted to `dtype` when given;
// LoRA adapters included as `<linear key>.lora_A/B`), the kept track-head tensors unchanged,
// and metadata {"config": config().ToJson()} plus `extra_metadata` (InvalidArgument when it
// contains "config"). Atomic (WriteSafetensorsFile).
Status SaveVggtWeights(const std::string& path, const Vggt& model,
                       std::optional<at::ScalarType> dtype = std::nullopt,
                       const std::map<std::string, std::string>& extra_metadata = {});

}  // namespace colon3r::model
