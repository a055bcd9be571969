#pragma once

// The element type of the model's CUDA kernels for a LibTorch dtype (host side: layers.cpp,
// dpt_head.cpp): float32, float16 or bfloat16; nullopt for any other, which they do not take.

#include <c10/core/ScalarType.h>

#include <optional>

#include "qk_norm_rope.hpp"  // ElementType

namespace colon3r::model::cuda {

inline std::optional<ElementType> ElementTypeOf(c10::ScalarType type) {
  switch (type) {
    case c10::ScalarType::Float: return ElementType::kFloat32;
    case c10::ScalarType::Half: return ElementType::kFloat16;
    case c10::ScalarType::BFloat16: return ElementType::kBfloat16;
    default: return std::nullopt;
  }
}

}  // namespace colon3r::model::cuda
