#include "colon3r/model/checkpoint.hpp"

#include <c10/core/GradMode.h>

#include <c10/util/Exception.h>

#include <algorithm>
#include <map>
#include <set>

#include "colon3r/model/lora.hpp"
#include "colon3r/tensor/tensor_io.hpp"

namespace colon3r::model {
namespace {

constexpr size_t kListedKeys = 10;

using ShapeMap = std::map<std::string, std::vector<int64_t>>;

bool IsKept(const std::string& key) { return key.rfind(kTrackHeadPrefix, 0) == 0; }

std::string ListKeys(const std::vector<std::string>& keys) {
  std::string out;
  for (size_t i = 0; i < keys.size() && i < kListedKeys; ++i) out += (i ? ", " : "") + keys[i];
  if (keys.size() > kListedKeys) out += ", ...";
  return out;
}

std::vector<std::string> LoraKeys(const std::vector<std::string>& keys) {
  std::vector<std::string> out;
  for (const std::string& key : keys) {
    if (IsLoraKey(key)) out.push_back(key);
  }
  return out;
}

ShapeMap ModelShapes(const torch::nn::Module& model) {
  ShapeMap shapes;
  for (const auto& item : model.named_parameters(/*recurse=*/true)) {
    shapes[item.key()] = item.value().sizes().vec();
  }
  return shapes;
}

// The strict key / shape / dtype comparison of `expected` with the tensors of `file`.
Status CheckAgainstFile(const ShapeMap& expected, const SafetensorsFile& file,
                        const std::string& expected_name) {
  std::vector<std::string> missing;
  std::vector<std::string> unexpected;
  for (const auto& [key, shape] : expected) {
    if (!file.Contains(key)) missing.push_back(key);
  }
  std::vector<std::string> names = file.names();
  std::sort(names.begin(), names.end());
  for (const std::string& name : names) {
    if (!expected.count(name) && !IsKept(name)) unexpected.push_back(name);
  }
  const std::vector<std::string> missing_lora = LoraKeys(missing);
  const std::vector<std::string> unexpected_lora = LoraKeys(unexpected);
  if (!missing_lora.empty() || !unexpected_lora.empty()) {
    return InvalidArgumentError(
        file.path() + ": LoRA adapters do not match " + expected_name + ": " +
        std::to_string(unexpected_lora.size()) + " LoRA key(s) only in the file [" +
        ListKeys(unexpected_lora) + "], " + std::to_string(missing_lora.size()) +
        " LoRA key(s) only in " + expected_name + " [" + ListKeys(missing_lora) +
        "] (apply the checkpoint's LoraOptions with ApplyLora before loading, or load it with "
        "LoadCheckpoint; " +
        std::to_string(missing.size()) + " missing and " + std::to_string(unexpected.size()) +
        " unexpected key(s) in all)");
  }
  if (!missing.empty() || !unexpected.empty()) {
    return InvalidArgumentError(file.path() + ": state dict does not match " + expected_name +
                                ": " + std::to_string(missing.size()) + " missing key(s) [" +
                                ListKeys(missing) + "], " + std::to_string(unexpected.size()) +
                                " unexpected key(s) [" + ListKeys(unexpected) + "]");
  }
  for (const auto& [key, shape] : expected) {
    ASSIGN_OR_RETURN(TensorView view, file.Get(key));
    if (view.info->shape != shape) {
      return InvalidArgumentError(file.path() + ": tensor '" + key + "' has shape " +
                                  ShapeString(view.info->shape) + ", " + expected_name +
                                  " expects " + ShapeString(shape));
    }
    if (!IsFloating(view.info->dtype)) {
      return InvalidArgumentError(file.path() + ": tensor '" + key + "' has dtype " +
                                  DTypeName(view.info->dtype) + ", expected F32, BF16, F16 or F64");
    }
  }
  return OkStatus();
}

}  // namespace

std::vector<std::pair<std::string, std::vector<int64_t>>> VggtStateDictShapes(
    const VggtConfig& config) {
  const Vggt meta(config, at::TensorOptions().device(at::kMeta).dtype(at::kFloat));
  std::vector<std::pair<std::string, std::vector<int64_t>>> out;
  for (const auto& item : meta.named_parameters(/*recurse=*/true)) {
    out.emplace_back(item.key(), item.value().sizes().vec());
  }
  return out;
}

Result<VggtConfig> ReadVggtConfig(const SafetensorsFile& file) {
  const auto it = file.metadata().find(kConfigMetadataKey);
  if (it == file.metadata().end()) {
    return NotFoundError(file.path() + ": no \"" + kConfigMetadataKey + "\" in __metadata__");
  }
  auto config = VggtConfig::FromJson(it->second);
  if (!config.ok()) return config.status().WithContext(file.path() + " __metadata__ config");
  return config;
}

Status ValidateConfigAgainstWeights(const VggtConfig& config, const SafetensorsFile& file) {
  RETURN_IF_ERROR(config.Validate());
  ShapeMap expected;
  for (auto& [key, shape] : VggtStateDictShapes(config)) expected[key] = shape;
  return CheckAgainstFile(expected, file, "the config");
}

Status LoadVggtWeights(const std::string& path, Vggt& model) {
  ASSIGN_OR_RETURN(SafetensorsFile file, SafetensorsFile::Open(path));
  RETURN_IF_ERROR(CheckAgainstFile(ModelShapes(model), file, "the model"));
  std::map<std::string, at::Tensor> kept;
  for (const std::string& name : file.names()) {
    if (IsKept(name)) {
      ASSIGN_OR_RETURN(kept[name], ReadTensor(file, name));
    }
  }
  // One tensor at a time, so that a 5 GB checkpoint is not held twice.
  for (const auto& item : model.named_parameters(/*recurse=*/true)) {
    ASSIGN_OR_RETURN(DType dtype, ToDType(item.value().scalar_type()));
    ASSIGN_OR_RETURN(at::Tensor value, ReadTensor(file, item.key(), dtype));
    try {
      c10::NoGradGuard no_grad;
      item.value().copy_(value);
    } catch (const c10::Error& e) {
      return InternalError(path + ": copying tensor '" + item.key() +
                           "' failed: " + e.what_without_backtrace());
    }
  }
  model.set_kept_tensors(std::move(kept));
  return OkStatus();
}

Result<std::shared_ptr<Vggt>> LoadVggt(const std::string& path, at::ScalarType dtype,
                                       const std::optional<VggtConfig>& config) {
  if (dtype != at::kFloat && dtype != at::kDouble) {
    return InvalidArgumentError(std::string("LoadVggt: dtype must be float32 or float64, got ") +
                                c10::toString(dtype));
  }
  VggtConfig resolved = VggtConfig::Vggt1B();
  if (config.has_value()) {
    resolved = *config;
  } else {
    ASSIGN_OR_RETURN(SafetensorsFile file, SafetensorsFile::Open(path));
    auto from_file = ReadVggtConfig(file);
    if (from_file.ok()) {
      resolved = *from_file;
    } else if (from_file.status().code() != StatusCode::kNotFound) {
      return from_file.status();
    }
  }
  RETURN_IF_ERROR(resolved.Validate());
  auto model = std::make_shared<Vggt>(resolved, at::TensorOptions().dtype(dtype));
  RETURN_IF_ERROR(LoadVggtWeights(path, *model));
  return model;
}

Status SaveVggtWeights(const std::string& path, const Vggt& model,
                       std::optional<at::ScalarType> dtype,
                       const std::map<std::string, std::string>& extra_metadata) {
  if (extra_metadata.count(kConfigMetadataKey)) {
    return InvalidArgumentError(std::string("SaveVggtWeights: extra_metadata must not contain \"") +
                                kConfigMetadataKey + "\" (written from the model's config)");
  }
  std::map<std::string, std::string> metadata = extra_metadata;
  metadata[kConfigMetadataKey] = model.config().ToJson();
  std::vector<std::pair<std::string, at::Tensor>> tensors;
  for (const auto& item : model.named_parameters(/*recurse=*/true)) {
    at::Tensor value = item.value().detach();
    if (dtype.has_value()) value = value.to(*dtype);
    tensors.emplace_back(item.key(), value);
  }
  for (const auto& [name, value] : model.kept_tensors()) tensors.emplace_back(name, value);
  return WriteSafetensorsFile(path, tensors, metadata);
}

}  // namespace colon3r::model
