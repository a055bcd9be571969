// The fused q/k LayerNorm + 2-D RoPE of VGGT's attention (qk_norm_rope.hpp): one warp per head
// vector, its values kept in shared memory as float32 between the statistics, the affine
// LayerNorm and the rotation.
#include "qk_norm_rope.hpp"

#include <cuda_bf16.h>
#include <cuda_fp16.h>
#include <cuda_runtime.h>

namespace colon3r::model::cuda {
namespace {

constexpr int kWarpsPerBlock = 8;

__device__ __forceinline__ float Load(const float* p, int64_t i) { return p[i]; }
__device__ __forceinline__ float Load(const __half* p, int64_t i) { return __half2float(p[i]); }
__device__ __forceinline__ float Load(const __nv_bfloat16* p, int64_t i) {
  return __bfloat162float(p[i]);
}
__device__ __forceinline__ void Store(float* p, int64_t i, float v) { p[i] = v; }
__device__ __forceinline__ void Store(__half* p, int64_t i, float v) { p[i] = __float2half_rn(v); }
__device__ __forceinline__ void Store(__nv_bfloat16* p, int64_t i, float v) {
  p[i] = __float2bfloat16_rn(v);
}

__device__ __forceinline__ float WarpSum(float v) {
  for (int offset = 16; offset > 0; offset >>= 1) v += __shfl_xor_sync(0xffffffffU, v, offset);
  return v;
}

template <typename T>
__global__ void QkNormRopeKernel(QkNormRopeArgs a) {
  extern __shared__ float rows[];
  const int warp = static_cast<int>(threadIdx.x) / 32;
  const int lane = static_cast<int>(threadIdx.x) % 32;
  const int64_t d = a.head_dim;
  // Rows are (slot, batch, token, head) with the head fastest: neighbouring warps read
  // neighbouring head vectors of one token.
  int64_t row = static_cast<int64_t>(blockIdx.x) * kWarpsPerBlock + warp;
  const int64_t total = 2 * a.batch * a.tokens * a.heads;
  if (row >= total) return;
  const int64_t h = row % a.heads;
  row /= a.heads;
  const int64_t n = row % a.tokens;
  row /= a.tokens;
  const int64_t b = row % a.batch;
  const int slot = static_cast<int>(row / a.batch);

  const T* src = static_cast<const T*>(a.qkv) + b * a.stride_batch + n * a.stride_token +
                 slot * a.stride_slot + h * a.stride_head;
  float* x = rows + static_cast<int64_t>(warp) * d;
  float sum = 0.0F;
  for (int64_t i = lane; i < d; i += 32) {
    const float v = Load(src, i);
    x[i] = v;
    sum += v;
  }
  const float mean = WarpSum(sum) / static_cast<float>(d);
  float squares = 0.0F;
  for (int64_t i = lane; i < d; i += 32) {
    const float c = x[i] - mean;
    squares += c * c;
  }
  const float rstd = rsqrtf(WarpSum(squares) / static_cast<float>(d) + a.eps);  // biased variance
  const T* weight = static_cast<const T*>(slot == 0 ? a.q_weight : a.k_weight);
  const T* bias = static_cast<const T*>(slot == 0 ? a.q_bias : a.k_bias);
  for (int64_t i = lane; i < d; i += 32) {
    float v = (x[i] - mean) * rstd;
    if (weight != nullptr) v *= Load(weight, i);
    if (bias != nullptr) v += Load(bias, i);
    x[i] = v;
  }
  __syncwarp();

  // RoPE: the first half of the head turns with y, the second with x; within a half of length
  // `half`, channel j pairs with j + half/2 (rotate-half: [-x2, x1]).
  const int64_t half = d / 2;
  const int64_t quarter = d / 4;
  const int64_t* pos = a.positions + b * a.positions_batch_stride + n * 2;
  const int64_t coordinate[2] = {pos[0], pos[1]};
  const T* cos = static_cast<const T*>(a.cos);
  const T* sin = static_cast<const T*>(a.sin);
  T* dst = static_cast<T*>(slot == 0 ? a.q_out : a.k_out) + ((b * a.heads + h) * a.tokens + n) * d;
  for (int64_t i = lane; i < d; i += 32) {
    const int axis = i < half ? 0 : 1;
    const int64_t j = i - axis * half;
    const int64_t t = coordinate[axis] * half + j;
    const float partner = j < quarter ? -x[i + quarter] : x[i - quarter];
    Store(dst, i, x[i] * Load(cos, t) + partner * Load(sin, t));
  }
}

template <typename T>
int Launch(const QkNormRopeArgs& a, cudaStream_t stream) {
  const int64_t rows = 2 * a.batch * a.tokens * a.heads;
  const int64_t blocks = (rows + kWarpsPerBlock - 1) / kWarpsPerBlock;
  const size_t shared = sizeof(float) * kWarpsPerBlock * static_cast<size_t>(a.head_dim);
  QkNormRopeKernel<T><<<static_cast<unsigned>(blocks), kWarpsPerBlock * 32, shared, stream>>>(a);
  return static_cast<int>(cudaGetLastError());
}

}  // namespace

int LaunchQkNormRope(const QkNormRopeArgs& args, void* stream) {
  if (args.head_dim % 4 != 0 || args.head_dim > kQkNormRopeMaxHeadDim || args.head_dim <= 0) {
    return static_cast<int>(cudaErrorInvalidValue);
  }
  if (args.batch * args.tokens * args.heads == 0) return 0;
  const auto s = static_cast<cudaStream_t>(stream);
  switch (args.type) {
    case ElementType::kFloat32: return Launch<float>(args, s);
    case ElementType::kFloat16: return Launch<__half>(args, s);
    case ElementType::kBfloat16: return Launch<__nv_bfloat16>(args, s);
  }
  return static_cast<int>(cudaErrorInvalidValue);
}

const char* CudaErrorName(int code) { return cudaGetErrorString(static_cast<cudaError_t>(code)); }

}  // namespace colon3r::model::cuda
