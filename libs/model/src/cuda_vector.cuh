#pragma once

// Helpers shared by the model's CUDA kernels (qk_norm_rope.cu, upsample_nhwc.cu,
// nhwc_epilogue.cu): on the device, an element of float32 / half / bf16 to float32 and back (round
// to nearest), and 16-byte vectors of them (kLanes<T> elements) loaded into and stored from
// float32 registers (pointers 16-byte aligned); on the host, the alignment check and the launch
// for an ElementType.

#include <cuda_bf16.h>
#include <cuda_fp16.h>
#include <cuda_runtime.h>

#include <cstdint>

#include "qk_norm_rope.hpp"  // ElementType

namespace colon3r::model::cuda {

__device__ __forceinline__ float ToFloat(float v) { return v; }
__device__ __forceinline__ float ToFloat(__half v) { return __half2float(v); }
__device__ __forceinline__ float ToFloat(__nv_bfloat16 v) { return __bfloat162float(v); }
__device__ __forceinline__ void FromFloat(float v, float* out) { *out = v; }
__device__ __forceinline__ void FromFloat(float v, __half* out) { *out = __float2half_rn(v); }
__device__ __forceinline__ void FromFloat(float v, __nv_bfloat16* out) {
  *out = __float2bfloat16_rn(v);
}

template <typename T>
constexpr int kLanes = 16 / static_cast<int>(sizeof(T));

template <typename T>
__device__ __forceinline__ void LoadVector(const T* p, float* out) {
  const uint4 raw = *reinterpret_cast<const uint4*>(p);
  const T* e = reinterpret_cast<const T*>(&raw);
#pragma unroll
  for (int i = 0; i < kLanes<T>; ++i) out[i] = ToFloat(e[i]);
}

template <typename T>
__device__ __forceinline__ void StoreVector(T* p, const float* in) {
  uint4 raw;
  T* e = reinterpret_cast<T*>(&raw);
#pragma unroll
  for (int i = 0; i < kLanes<T>; ++i) FromFloat(in[i], &e[i]);
  *reinterpret_cast<uint4*>(p) = raw;
}

// True when p is 16-byte aligned, as the vector loads and stores need.
inline bool Aligned16(const void* p) { return reinterpret_cast<uintptr_t>(p) % 16 == 0; }

template <typename T>
struct ElementTag {
  using type = T;
};

// launch(ElementTag<T>{}) with T the C++ element type of `type` (float, __half, __nv_bfloat16);
// `otherwise` for a value outside ElementType.
template <typename R, typename F>
R WithElementType(ElementType type, R otherwise, F&& launch) {
  switch (type) {
    case ElementType::kFloat32: return launch(ElementTag<float>{});
    case ElementType::kFloat16: return launch(ElementTag<__half>{});
    case ElementType::kBfloat16: return launch(ElementTag<__nv_bfloat16>{});
  }
  return otherwise;
}

}  // namespace colon3r::model::cuda
