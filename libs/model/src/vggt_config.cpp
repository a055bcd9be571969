#include "colon3r/model/vggt_config.hpp"

#include <nlohmann/json.hpp>

#include <set>
#include <sstream>

namespace colon3r::model {
namespace {

constexpr const char* kScalarKeys[] = {"img_size",
                                       "patch_size",
                                       "embed_dim",
                                       "depth",
                                       "num_heads",
                                       "dino_embed_dim",
                                       "dino_depth",
                                       "dino_heads",
                                       "num_register_tokens",
                                       "camera_trunk_depth",
                                       "camera_heads",
                                       "dpt_features"};
constexpr const char* kListKeys[] = {"dpt_out_channels", "dpt_layers"};

// Config is VggtConfig or const VggtConfig.
template <typename Config>
auto ScalarField(Config& c, std::string_view key) -> decltype(&c.img_size) {
  if (key == "img_size") return &c.img_size;
  if (key == "patch_size") return &c.patch_size;
  if (key == "embed_dim") return &c.embed_dim;
  if (key == "depth") return &c.depth;
  if (key == "num_heads") return &c.num_heads;
  if (key == "dino_embed_dim") return &c.dino_embed_dim;
  if (key == "dino_depth") return &c.dino_depth;
  if (key == "dino_heads") return &c.dino_heads;
  if (key == "num_register_tokens") return &c.num_register_tokens;
  if (key == "camera_trunk_depth") return &c.camera_trunk_depth;
  if (key == "camera_heads") return &c.camera_heads;
  if (key == "dpt_features") return &c.dpt_features;
  return nullptr;
}

template <typename Config>
auto ListField(Config& c, std::string_view key) -> decltype(&c.dpt_layers) {
  if (key == "dpt_out_channels") return &c.dpt_out_channels;
  if (key == "dpt_layers") return &c.dpt_layers;
  return nullptr;
}

std::string ListString(const std::vector<int64_t>& v) {
  std::ostringstream os;
  os << "[";
  for (size_t i = 0; i < v.size(); ++i) os << (i ? "," : "") << v[i];
  os << "]";
  return os.str();
}

Status FieldError(const std::string& field, const std::string& what) {
  return InvalidArgumentError("VggtConfig." + field + ": " + what);
}

Status Positive(const char* field, int64_t value) {
  if (value > 0) return OkStatus();
  return FieldError(field, "must be positive, got " + std::to_string(value));
}

}  // namespace

VggtConfig VggtConfig::Vggt1B() { return VggtConfig(); }

VggtConfig VggtConfig::Small() {
  VggtConfig c;
  c.img_size = 224;
  c.patch_size = 14;
  c.embed_dim = 96;
  c.depth = 4;
  c.num_heads = 4;
  c.dino_embed_dim = 96;
  c.dino_depth = 3;
  c.dino_heads = 4;
  c.num_register_tokens = 4;
  c.camera_trunk_depth = 2;
  c.camera_heads = 4;
  c.dpt_features = 48;
  c.dpt_out_channels = {24, 48, 96, 96};
  c.dpt_layers = {0, 1, 2, 3};
  return c;
}

VggtConfig VggtConfig::Tiny() {
  VggtConfig c = Small();
  c.img_size = 112;
  c.embed_dim = 64;
  c.dino_embed_dim = 64;
  c.dino_depth = 2;
  c.camera_trunk_depth = 1;
  c.dpt_features = 32;
  c.dpt_out_channels = {16, 32, 64, 64};
  return c;
}

Result<VggtConfig> VggtConfig::FromPreset(std::string_view name) {
  if (name == "vggt_1b") return Vggt1B();
  if (name == "small") return Small();
  if (name == "tiny") return Tiny();
  return InvalidArgumentError("model preset '" + std::string(name) +
                              "': expected vggt_1b, small or tiny");
}

Result<VggtConfig> VggtConfig::FromJson(std::string_view text) {
  nlohmann::json json;
  try {
    json = nlohmann::json::parse(text.begin(), text.end());
  } catch (const nlohmann::json::exception& e) {
    return InvalidArgumentError(std::string("VGGT config JSON does not parse: ") + e.what());
  }
  if (!json.is_object()) {
    return InvalidArgumentError("VGGT config JSON: expected an object, got " +
                                std::string(json.type_name()));
  }
  VggtConfig c;
  std::set<std::string> seen;
  for (const auto& [key, value] : json.items()) {
    if (int64_t* field = ScalarField(c, key)) {
      if (!value.is_number_integer()) {
        return InvalidArgumentError("VGGT config JSON key '" + key +
                                    "': expected an integer, got " + value.dump());
      }
      *field = value.get<int64_t>();
    } else if (std::vector<int64_t>* list = ListField(c, key)) {
      if (!value.is_array()) {
        return InvalidArgumentError("VGGT config JSON key '" + key +
                                    "': expected an array of integers, got " + value.dump());
      }
      list->clear();
      for (const auto& element : value) {
        if (!element.is_number_integer()) {
          return InvalidArgumentError("VGGT config JSON key '" + key +
                                      "': expected an array of integers, got " + value.dump());
        }
        list->push_back(element.get<int64_t>());
      }
    } else {
      return InvalidArgumentError("VGGT config JSON: unknown key '" + key + "'");
    }
    seen.insert(key);
  }
  for (const char* key : kScalarKeys) {
    if (!seen.count(key))
      return InvalidArgumentError(std::string("VGGT config JSON: missing key '") + key + "'");
  }
  for (const char* key : kListKeys) {
    if (!seen.count(key))
      return InvalidArgumentError(std::string("VGGT config JSON: missing key '") + key + "'");
  }
  RETURN_IF_ERROR(c.Validate());
  return c;
}

std::string VggtConfig::ToJson() const {
  nlohmann::ordered_json json;
  for (const char* key : kScalarKeys) json[key] = *ScalarField(*this, key);
  for (const char* key : kListKeys) json[key] = *ListField(*this, key);
  return json.dump();
}

Status VggtConfig::Validate() const {
  for (const char* key : kScalarKeys) {
    if (std::string_view(key) == "num_register_tokens") continue;
    RETURN_IF_ERROR(Positive(key, *ScalarField(*this, key)));
  }
  if (num_register_tokens < 1) {
    return FieldError("num_register_tokens", "must be at least 1 (DINOv2-with-registers), got " +
                                                 std::to_string(num_register_tokens));
  }
  if (img_size % patch_size != 0) {
    return FieldError("img_size", std::to_string(img_size) + " is not a multiple of patch_size " +
                                      std::to_string(patch_size));
  }
  if (embed_dim % num_heads != 0) {
    return FieldError("num_heads", "embed_dim " + std::to_string(embed_dim) +
                                       " is not divisible by " + std::to_string(num_heads));
  }
  if (head_dim() % 4 != 0) {
    return FieldError("num_heads", "head dim embed_dim/num_heads = " + std::to_string(head_dim()) +
                                       " must be a multiple of 4 (2D RoPE rotates two halves)");
  }
  if (dino_embed_dim != embed_dim) {
    return FieldError("dino_embed_dim", std::to_string(dino_embed_dim) + " must equal embed_dim " +
                                            std::to_string(embed_dim) +
                                            " (DINO patch tokens enter the aggregator directly)");
  }
  if (dino_embed_dim % dino_heads != 0) {
    return FieldError("dino_heads", "dino_embed_dim " + std::to_string(dino_embed_dim) +
                                        " is not divisible by " + std::to_string(dino_heads));
  }
  if ((2 * embed_dim) % camera_heads != 0) {
    return FieldError("camera_heads",
                      "camera-head width 2*embed_dim = " + std::to_string(2 * embed_dim) +
                          " is not divisible by " + std::to_string(camera_heads));
  }
  if (dpt_features % 8 != 0) {
    return FieldError("dpt_features",
                      std::to_string(dpt_features) +
                          " must be a multiple of 8 (the UV embedding of the dpt_features/2 "
                          "output channels needs a multiple of 4)");
  }
  if (dpt_out_channels.size() != 4) {
    return FieldError("dpt_out_channels",
                      "expected 4 entries, got " + ListString(dpt_out_channels));
  }
  for (size_t i = 0; i < dpt_out_channels.size(); ++i) {
    if (dpt_out_channels[i] <= 0 || dpt_out_channels[i] % 4 != 0) {
      return FieldError("dpt_out_channels[" + std::to_string(i) + "]",
                        std::to_string(dpt_out_channels[i]) +
                            " must be a positive multiple of 4 (UV positional embedding)");
    }
  }
  if (dpt_layers.size() != 4) {
    return FieldError("dpt_layers", "expected 4 entries, got " + ListString(dpt_layers));
  }
  for (size_t i = 0; i < dpt_layers.size(); ++i) {
    if (dpt_layers[i] < 0 || dpt_layers[i] >= depth) {
      return FieldError(
          "dpt_layers[" + std::to_string(i) + "]",
          std::to_string(dpt_layers[i]) + " is outside [0, depth = " + std::to_string(depth) + ")");
    }
  }
  return OkStatus();
}

bool VggtConfig::operator==(const VggtConfig& o) const {
  return img_size == o.img_size && patch_size == o.patch_size && embed_dim == o.embed_dim &&
         depth == o.depth && num_heads == o.num_heads && dino_embed_dim == o.dino_embed_dim &&
         dino_depth == o.dino_depth && dino_heads == o.dino_heads &&
         num_register_tokens == o.num_register_tokens &&
         camera_trunk_depth == o.camera_trunk_depth && camera_heads == o.camera_heads &&
         dpt_features == o.dpt_features && dpt_out_channels == o.dpt_out_channels &&
         dpt_layers == o.dpt_layers;
}

}  // namespace colon3r::model
