#pragma once

// Device helpers shared by the model's CUDA kernels (qk_norm_rope.cu, upsample_nhwc.cu): an
// element of float32 / half / bf16 to float32 and back (round to nearest), and 16-byte vectors of
// them (kLanes<T> elements) loaded into and stored from float32 registers. Pointers given to the
// vector forms must be 16-byte aligned.

#include <cuda_bf16.h>
#include <cuda_fp16.h>
#include <cuda_runtime.h>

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

}  // namespace colon3r::model::cuda
