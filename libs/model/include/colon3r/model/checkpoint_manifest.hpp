// Colon3R checkpoints: one safetensors file holding the model's parameters (official VGGT key
// names plus the LoRA adapters, lora.hpp) and, in its header `__metadata__`,
//   "config"    VggtConfig::ToJson() (as SaveVggtWeights writes; LoadVggt reads it), and
//   "manifest"  a colon3r.checkpoint.CheckpointManifest (idl/checkpoint_manifest.proto) in
//               protobuf text format: config, LoRA options, step, stage, data provenance,
//               creation time, Colon3R and LibTorch versions.
// Files are written atomically (temporary file + rename), so a reader never sees half a file.
//
//   CheckpointManifest manifest;
//   manifest.set_step(4000);
//   manifest.set_stage(checkpoint::STAGE_SOURCE);
//   RETURN_IF_ERROR(SaveCheckpoint(path, *model, manifest));
//   ASSIGN_OR_RETURN(Checkpoint loaded, LoadCheckpoint(path, at::kDouble));
#pragma once

#include <ATen/ATen.h>

#include <memory>
#include <optional>
#include <string>

#include "colon3r/core/status.hpp"
#include "colon3r/idl/checkpoint_manifest.pb.h"
#include "colon3r/model/lora.hpp"
#include "colon3r/model/vggt.hpp"

namespace colon3r::model {

using checkpoint::CheckpointManifest;

// Metadata key of the manifest text.
inline constexpr const char kManifestMetadataKey[] = "manifest";

struct Checkpoint {
  std::shared_ptr<Vggt> model;
  CheckpointManifest manifest;
};

// LoraOptions <-> the proto message (colon3r.config.LoraConfig, also the configs/ schema).
LoraOptions ToLoraOptions(const config::LoraConfig& lora);
config::LoraConfig ToLoraConfig(const LoraOptions& options);

// `manifest` with the fields that describe the file filled in from `model` and this build:
// model_config_json (model.config().ToJson()), lora (AppliedLora(model); cleared without
// adapters), colon3r_version, torch_version, and created_utc (now, UTC) when empty.
// InvalidArgument naming the field when the caller set model_config_json or lora to values
// that contradict the model.
Result<CheckpointManifest> CompleteManifest(const Vggt& model, CheckpointManifest manifest);

// Writes the model's parameters (LoRA adapters included; converted to `dtype` when given) and
// the CompleteManifest()ed manifest to `path`, atomically. Errors of CompleteManifest, or of
// the write (IoError naming the path).
Status SaveCheckpoint(const std::string& path, const Vggt& model,
                      const CheckpointManifest& manifest,
                      std::optional<at::ScalarType> dtype = std::nullopt);

// The manifest of the checkpoint at `path`. NotFound when the file has no "manifest" metadata
// (plain VGGT weights: use LoadVggt); InvalidArgument "<path> __metadata__ manifest:<line>:<col>:
// ..." when it does not parse (unknown fields are refused).
Result<CheckpointManifest> ReadCheckpointManifest(const std::string& path);

// Loads the checkpoint at `path` into an existing `model` strictly: the manifest's config must
// equal model.config(), its LoRA options the model's adapters (rank, alpha, blocks), and the
// tensors the model's parameters key by key (checkpoint.hpp; a LoRA key on one side only is an
// InvalidArgument naming the keys). The file's manifest is stored in `*manifest` when given.
// DataLoss when the manifest contradicts the file's own tensors or config metadata. On error
// the model is left unchanged.
Status LoadCheckpointInto(const std::string& path, Vggt& model,
                          CheckpointManifest* manifest = nullptr);

// Builds the model of the manifest's config in `dtype` (at::kFloat or at::kDouble), adds the
// manifest's LoRA adapters, and loads the checkpoint into it (LoadCheckpointInto).
Result<Checkpoint> LoadCheckpoint(const std::string& path, at::ScalarType dtype = at::kFloat);

}  // namespace colon3r::model
