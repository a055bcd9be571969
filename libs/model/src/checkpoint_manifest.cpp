#include "colon3r/model/checkpoint_manifest.hpp"

#include <google/protobuf/text_format.h>

#include <ctime>
#include <map>
#include <sstream>

#include "colon3r/core/config.hpp"
#include "colon3r/core/safetensors.hpp"
#include "colon3r/model/checkpoint.hpp"
#include "colon3r/tensor/torch_compat.hpp"

#ifndef COLON3R_VERSION_STRING
#define COLON3R_VERSION_STRING "unknown"
#endif

namespace colon3r::model {
namespace {

std::string NowUtc() {
  const std::time_t now = std::time(nullptr);
  std::tm utc{};
  gmtime_r(&now, &utc);
  char text[32];
  std::strftime(text, sizeof(text), "%Y-%m-%dT%H:%M:%SZ", &utc);
  return text;
}

std::string Describe(const LoraOptions& o) {
  std::ostringstream os;
  os << "{rank " << o.rank << ", alpha " << o.alpha << ", last_global_blocks "
     << o.last_global_blocks << "}";
  return os.str();
}

Result<CheckpointManifest> ManifestOf(const SafetensorsFile& file) {
  const auto it = file.metadata().find(kManifestMetadataKey);
  if (it == file.metadata().end()) {
    return NotFoundError(file.path() + ": no \"" + kManifestMetadataKey +
                         "\" in __metadata__ (plain VGGT weights: use LoadVggt)");
  }
  CheckpointManifest manifest;
  auto parsed = ParseTextProto(it->second, file.path() + " __metadata__ manifest", &manifest);
  if (!parsed.ok()) return parsed.status();
  return manifest;
}

// The manifest's config, checked against the file's "config" metadata when present.
Result<VggtConfig> ConfigOf(const SafetensorsFile& file, const CheckpointManifest& manifest) {
  if (!manifest.has_model_config_json()) {
    return DataLossError(file.path() + ": manifest has no model_config_json");
  }
  auto config = VggtConfig::FromJson(manifest.model_config_json());
  if (!config.ok()) return config.status().WithContext(file.path() + " manifest.model_config_json");
  auto from_metadata = ReadVggtConfig(file);
  if (from_metadata.ok() && *from_metadata != *config) {
    return DataLossError(file.path() + ": manifest.model_config_json " +
                         manifest.model_config_json() + " differs from __metadata__ config " +
                         from_metadata->ToJson());
  }
  return config;
}

}  // namespace

LoraOptions ToLoraOptions(const config::LoraConfig& lora) {
  LoraOptions options;
  options.rank = lora.rank();
  options.alpha = lora.alpha();
  options.last_global_blocks = lora.last_global_blocks();
  return options;
}

config::LoraConfig ToLoraConfig(const LoraOptions& options) {
  config::LoraConfig lora;
  lora.set_rank(options.rank);
  lora.set_alpha(options.alpha);
  lora.set_last_global_blocks(options.last_global_blocks);
  return lora;
}

Result<CheckpointManifest> CompleteManifest(const Vggt& model, CheckpointManifest manifest) {
  const std::string config_json = model.config().ToJson();
  if (manifest.has_model_config_json() && manifest.model_config_json() != config_json) {
    return InvalidArgumentError(
        "CheckpointManifest.model_config_json = " + manifest.model_config_json() +
        ": the model's config is " + config_json);
  }
  manifest.set_model_config_json(config_json);
  ASSIGN_OR_RETURN(std::optional<LoraOptions> lora, AppliedLora(model));
  if (manifest.has_lora()) {
    if (!lora.has_value()) {
      return InvalidArgumentError(
          "CheckpointManifest.lora = " + Describe(ToLoraOptions(manifest.lora())) +
          ": the model has no LoRA adapters");
    }
    if (ToLoraOptions(manifest.lora()) != *lora) {
      return InvalidArgumentError(
          "CheckpointManifest.lora = " + Describe(ToLoraOptions(manifest.lora())) +
          ": the model's adapters are " + Describe(*lora));
    }
  }
  if (lora.has_value()) {
    *manifest.mutable_lora() = ToLoraConfig(*lora);
  } else {
    manifest.clear_lora();
  }
  manifest.set_colon3r_version(COLON3R_VERSION_STRING);
  manifest.set_torch_version(TorchVersionString());
  if (manifest.created_utc().empty()) manifest.set_created_utc(NowUtc());
  return manifest;
}

Status SaveCheckpoint(const std::string& path, const Vggt& model,
                      const CheckpointManifest& manifest, std::optional<at::ScalarType> dtype) {
  ASSIGN_OR_RETURN(CheckpointManifest complete, CompleteManifest(model, manifest));
  std::string text;
  if (!google::protobuf::TextFormat::PrintToString(complete, &text)) {
    return InternalError(path + ": cannot print the checkpoint manifest");
  }
  return SaveVggtWeights(path, model, dtype, {{kManifestMetadataKey, text}});
}

Result<CheckpointManifest> ReadCheckpointManifest(const std::string& path) {
  ASSIGN_OR_RETURN(SafetensorsFile file, SafetensorsFile::Open(path));
  return ManifestOf(file);
}

Status LoadCheckpointInto(const std::string& path, Vggt& model, CheckpointManifest* manifest) {
  CheckpointManifest read;
  {
    ASSIGN_OR_RETURN(SafetensorsFile file, SafetensorsFile::Open(path));
    ASSIGN_OR_RETURN(read, ManifestOf(file));
    ASSIGN_OR_RETURN(VggtConfig config, ConfigOf(file, read));
    if (config != model.config()) {
      return InvalidArgumentError(path + ": checkpoint config " + config.ToJson() +
                                  " differs from the model's " + model.config().ToJson());
    }
    size_t file_lora_keys = 0;
    for (const std::string& name : file.names()) file_lora_keys += IsLoraKey(name) ? 1 : 0;
    if (read.has_lora() != (file_lora_keys > 0)) {
      return DataLossError(
          path + ": manifest " +
          (read.has_lora() ? "declares LoRA " + Describe(ToLoraOptions(read.lora()))
                           : std::string("declares no LoRA")) +
          " but the file has " + std::to_string(file_lora_keys) + " LoRA tensor(s)");
    }
    ASSIGN_OR_RETURN(std::optional<LoraOptions> lora, AppliedLora(model));
    // Rank and block mismatches also show as key / shape errors; alpha is only in the manifest.
    if (lora.has_value() && read.has_lora() && *lora != ToLoraOptions(read.lora())) {
      return InvalidArgumentError(path +
                                  ": manifest.lora = " + Describe(ToLoraOptions(read.lora())) +
                                  ", the model's adapters are " + Describe(*lora));
    }
  }
  RETURN_IF_ERROR(LoadVggtWeights(path, model));
  if (manifest != nullptr) *manifest = std::move(read);
  return OkStatus();
}

Result<Checkpoint> LoadCheckpoint(const std::string& path, at::ScalarType dtype) {
  if (dtype != at::kFloat && dtype != at::kDouble) {
    return InvalidArgumentError(
        std::string("LoadCheckpoint: dtype must be float32 or float64, got ") +
        c10::toString(dtype));
  }
  ASSIGN_OR_RETURN(CheckpointManifest manifest, ReadCheckpointManifest(path));
  VggtConfig config;
  {
    ASSIGN_OR_RETURN(SafetensorsFile file, SafetensorsFile::Open(path));
    ASSIGN_OR_RETURN(config, ConfigOf(file, manifest));
  }
  Checkpoint checkpoint;
  checkpoint.model = std::make_shared<Vggt>(config, at::TensorOptions().dtype(dtype));
  if (manifest.has_lora()) {
    // The seed is irrelevant: every adapter value is then loaded from the file.
    Status applied = ApplyLora(*checkpoint.model, ToLoraOptions(manifest.lora()), /*seed=*/0);
    if (!applied.ok()) return applied.WithContext(path + " manifest.lora");
  }
  RETURN_IF_ERROR(LoadCheckpointInto(path, *checkpoint.model, &checkpoint.manifest));
  return checkpoint;
}

}  // namespace colon3r::model
