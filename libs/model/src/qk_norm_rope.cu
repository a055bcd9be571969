// The fused q/k LayerNorm + 2-D RoPE of VGGT's attention (qk_norm_rope.hpp): one warp per head
// vector, its values kept in shared memory as float32 between the statistics, the affine
// LayerNorm and the rotation.
#include "qk_norm_rope.hpp"

#include <cstdint>

#include "cuda_vector.cuh"

namespace colon3r::model::cuda {
namespace {

constexpr int kWarpsPerBlock = 8;

template <typename T>
__device__ __forceinline__ float Load(const T* p, int64_t i) {
  return ToFloat(p[i]);
}
template <typename T>
__device__ __forceinline__ void Store(T* p, int64_t i, float v) {
  FromFloat(v, &p[i]);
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

// The vectorised kernel: each thread holds V consecutive elements of a head vector (16 bytes: 4
// float32 or 8 half / bf16) in registers, the G = head_dim / V threads of a row form one segment
// of a warp (G a power of two <= 32): the statistics are segment reductions by shuffles, the
// rotate-half partner of an element is the same register of the lane quarter / V away, and q, k,
// the affine terms and the angle tables move as 16-byte loads and stores. Index math in 32 bits.
// The old kernel above (one warp per row, one element per lane and step, its row in shared
// memory) stays for the head dims and alignments this one does not take.
__device__ __forceinline__ float SegmentSum(float v, unsigned mask, int width) {
  for (int offset = width / 2; offset > 0; offset >>= 1) {
    v += __shfl_xor_sync(mask, v, offset, width);
  }
  return v;
}

// Which head vector a flat row index names: slot (0 q, 1 k), batch, token, head.
struct RowCoordinates {
  unsigned slot, b, n, h;
};
__device__ __forceinline__ RowCoordinates RowOf(unsigned row, const QkNormRopeArgs& a) {
  RowCoordinates r{};
  r.h = row % static_cast<unsigned>(a.heads);
  row /= static_cast<unsigned>(a.heads);
  r.n = row % static_cast<unsigned>(a.tokens);
  row /= static_cast<unsigned>(a.tokens);
  r.b = row % static_cast<unsigned>(a.batch);
  r.slot = row / static_cast<unsigned>(a.batch);
  return r;
}

// The affine LayerNorm of a head vector held V elements per lane over a segment of `width`
// lanes, in place; weight / bias may be null.
template <typename T, int V>
__device__ __forceinline__ void NormaliseSegment(float (&x)[V], unsigned mask, int width, int d,
                                                 float eps, const T* weight, const T* bias) {
  float sum = 0.0F;
#pragma unroll
  for (int i = 0; i < V; ++i) sum += x[i];
  const float mean = SegmentSum(sum, mask, width) / static_cast<float>(d);
  float squares = 0.0F;
#pragma unroll
  for (int i = 0; i < V; ++i) {
    const float centred = x[i] - mean;
    squares += centred * centred;
  }
  const float rstd = rsqrtf(SegmentSum(squares, mask, width) / static_cast<float>(d) + eps);
  float w[V], bi[V];
  if (weight != nullptr) LoadVector(weight, w);
  if (bias != nullptr) LoadVector(bias, bi);
#pragma unroll
  for (int i = 0; i < V; ++i) {
    float v = (x[i] - mean) * rstd;
    if (weight != nullptr) v *= w[i];
    if (bias != nullptr) v += bi[i];
    x[i] = v;
  }
}

template <typename T>
__global__ void QkNormRopeVectorKernel(QkNormRopeArgs a, unsigned total_rows, int width,
                                       int log2_width) {
  constexpr int V = kLanes<T>;
  const unsigned thread = blockIdx.x * blockDim.x + threadIdx.x;
  const unsigned row = thread >> log2_width;
  if (row >= total_rows) return;  // whole segments leave together (width divides 32)
  const int lane = static_cast<int>(thread & static_cast<unsigned>(width - 1));
  const int warp_lane = static_cast<int>(threadIdx.x & 31U);
  const unsigned mask = width == 32 ? 0xffffffffU
                                    : ((1U << width) - 1U) << (warp_lane & ~(width - 1));
  const RowCoordinates r = RowOf(row, a);
  const int d = static_cast<int>(a.head_dim);
  const int first = lane * V;  // this thread's first element of the head vector

  const T* src = static_cast<const T*>(a.qkv) + static_cast<int64_t>(r.b) * a.stride_batch +
                 static_cast<int64_t>(r.n) * a.stride_token + r.slot * a.stride_slot +
                 r.h * a.stride_head + first;
  float x[V];
  LoadVector(src, x);
  const int half = d / 2;
  const int quarter = d / 4;
  const int axis = first < half ? 0 : 1;  // half % V == 0: one axis per thread
  const int j = first - axis * half;
  const int64_t* pos = a.positions + static_cast<int64_t>(r.b) * a.positions_batch_stride + r.n * 2;
  const int64_t t = pos[axis] * half + j;
  float c[V], s[V];
  LoadVector(static_cast<const T*>(a.cos) + t, c);
  LoadVector(static_cast<const T*>(a.sin) + t, s);
  const T* weight = static_cast<const T*>(r.slot == 0 ? a.q_weight : a.k_weight);
  const T* bias = static_cast<const T*>(r.slot == 0 ? a.q_bias : a.k_bias);
  NormaliseSegment<T, V>(x, mask, width, d, a.eps, weight == nullptr ? nullptr : weight + first,
                         bias == nullptr ? nullptr : bias + first);
  // Rotate-half within each half: element j pairs with j + quarter (negated) or j - quarter.
  const bool low = j < quarter;
  const int partner_lane = lane + (low ? 1 : -1) * (quarter / V);
  float out[V];
#pragma unroll
  for (int i = 0; i < V; ++i) {
    const float p = __shfl_sync(mask, x[i], partner_lane, width);
    out[i] = x[i] * c[i] + (low ? -p : p) * s[i];
  }
  T* dst = static_cast<T*>(r.slot == 0 ? a.q_out : a.k_out) +
           (static_cast<int64_t>(r.b * static_cast<unsigned>(a.heads) + r.h) * a.tokens + r.n) *
               d +
           first;
  StoreVector(dst, out);
}

// Launches the vectorised kernel when it takes these arguments (see above); false otherwise.
template <typename T>
bool LaunchVector(const QkNormRopeArgs& a, cudaStream_t stream, int* code) {
  constexpr int V = kLanes<T>;
  const int64_t d = a.head_dim;
  const int64_t width = d / V;
  const int64_t rows = 2 * a.batch * a.tokens * a.heads;
  if (!a.vectorised || d % (4 * V) != 0 || width > 32 || (width & (width - 1)) != 0 ||
      rows * width > 0xffffffffLL || a.batch * a.heads > 0xffffffffLL) {
    return false;
  }
  for (const int64_t stride : {a.stride_batch, a.stride_token, a.stride_slot, a.stride_head}) {
    if (stride % V != 0) return false;
  }
  for (const void* p : {a.qkv, a.q_weight, a.q_bias, a.k_weight, a.k_bias, a.cos, a.sin,
                        static_cast<const void*>(a.q_out), static_cast<const void*>(a.k_out)}) {
    if (p != nullptr && !Aligned16(p)) return false;
  }
  int log2_width = 0;
  while ((1 << log2_width) < width) ++log2_width;
  constexpr int kThreads = 256;
  const int64_t blocks = (rows * width + kThreads - 1) / kThreads;
  QkNormRopeVectorKernel<T><<<static_cast<unsigned>(blocks), kThreads, 0, stream>>>(
      a, static_cast<unsigned>(rows), static_cast<int>(width), log2_width);
  *code = static_cast<int>(cudaGetLastError());
  return true;
}

template <typename T>
int Launch(const QkNormRopeArgs& a, cudaStream_t stream) {
  int code = 0;
  if (LaunchVector<T>(a, stream, &code)) return code;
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
  return WithElementType(args.type, static_cast<int>(cudaErrorInvalidValue), [&](auto tag) {
    return Launch<typename decltype(tag)::type>(args, s);
  });
}

const char* CudaErrorName(int code) { return cudaGetErrorString(static_cast<cudaError_t>(code)); }

}  // namespace colon3r::model::cuda
