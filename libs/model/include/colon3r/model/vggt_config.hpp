// Dimensions of a VGGT network (VGGT.md §1-§5). The official VGGT-1B checkpoint uses
// Vggt1B(); the parity fixture and Colon3R checkpoints carry their dimensions as JSON in the
// safetensors header (`__metadata__["config"]`, keys as in ToJson()). No LibTorch here.
//
// Fixed by the architecture and not configurable: MLP ratio 4, RoPE base 100, 4 camera-head
// refinement iterations, LayerScale init 1.0 (DINO) / 0.01 (aggregator, camera trunk), DPT
// head_features_2 = 32, depth head output_dim 2 (exp + expp1), point head 4 (inv_log + expp1).
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "colon3r/core/status.hpp"

namespace colon3r::model {

struct VggtConfig {
  // Training / checkpoint image size (pixels); sets the DINO position-embedding grid
  // (img_size / patch_size)^2. Inputs of any multiple of patch_size are accepted (§3.1).
  int64_t img_size = 518;
  int64_t patch_size = 14;
  // Aggregator token width C; the heads read 2C (frame | global concatenation).
  int64_t embed_dim = 1024;
  // Number of frame blocks (= number of global blocks = length of the aggregated list).
  int64_t depth = 24;
  int64_t num_heads = 16;
  // DINOv2 patch embedding; its width must equal embed_dim (its tokens are used directly).
  int64_t dino_embed_dim = 1024;
  int64_t dino_depth = 24;
  int64_t dino_heads = 16;
  // Register tokens, both of DINO ([1,R,C]) and of the aggregator ([1,2,R,C]).
  int64_t num_register_tokens = 4;
  int64_t camera_trunk_depth = 4;
  int64_t camera_heads = 16;
  // DPT heads (depth and points): fusion width, the 4 tap widths and the 4 tapped layers
  // (indices into the aggregated list, in [0, depth)).
  int64_t dpt_features = 256;
  std::vector<int64_t> dpt_out_channels = {256, 512, 1024, 1024};
  std::vector<int64_t> dpt_layers = {4, 11, 17, 23};

  // The official VGGT-1B (facebook/VGGT-1B) dimensions: the defaults above.
  static VggtConfig Vggt1B();
  // A model small enough to train from scratch on 2 CPU cores (embed 96, 4+4 blocks, DINO
  // 3 blocks, 3.5 M parameters), e.g. on the simulator at 126x126 or 168x224.
  static VggtConfig Small();
  // The main job's model: trains from scratch in minutes on 2 CPU cores at 112x84 (embed 64,
  // 4+4 blocks, DINO 2 blocks, img_size 112, ~1 M parameters).
  static VggtConfig Tiny();
  // "vggt_1b", "small" or "tiny"; InvalidArgument listing the names otherwise.
  static Result<VggtConfig> FromPreset(std::string_view name);
  // Parses the JSON object of a weights file's `__metadata__["config"]`. Every key of ToJson()
  // must be present with an integer (or integer-array) value; unknown keys are refused.
  // Errors (InvalidArgument) name the key. The result is Validate()d.
  static Result<VggtConfig> FromJson(std::string_view text);
  // Compact JSON with exactly the keys FromJson() reads.
  std::string ToJson() const;

  // Checks every constraint of the architecture; the message names the field, its value and
  // the violated constraint, e.g. "VggtConfig.num_heads: embed_dim 64 is not divisible by 3".
  Status Validate() const;

  // Derived sizes.
  int64_t head_dim() const { return embed_dim / num_heads; }
  int64_t patch_start_idx() const { return 1 + num_register_tokens; }  // camera + registers
  int64_t pos_embed_grid() const { return img_size / patch_size; }

  bool operator==(const VggtConfig& other) const;
  bool operator!=(const VggtConfig& other) const { return !(*this == other); }
};

}  // namespace colon3r::model
