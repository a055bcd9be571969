// The NHWC convolution epilogue (nhwc_epilogue.hpp): one thread per 16 bytes of a pixel's
// channels.
#include "nhwc_epilogue.hpp"

#include <cstdint>

#include "cuda_vector.cuh"

namespace colon3r::model::cuda {
namespace {

template <typename T>
__device__ __forceinline__ void AddVector(const void* base, int64_t offset, float* acc) {
  float term[kLanes<T>];
  LoadVector(static_cast<const T*>(base) + offset, term);
#pragma unroll
  for (int k = 0; k < kLanes<T>; ++k) acc[k] += term[k];
}

template <typename T>
__global__ void NhwcEpilogueKernel(NhwcEpilogueArgs a, unsigned total, unsigned groups,
                                   unsigned image_pixels) {
  constexpr int V = kLanes<T>;
  const unsigned i = blockIdx.x * blockDim.x + threadIdx.x;
  if (i >= total) return;
  const unsigned g = i % groups;
  const unsigned pixel = i / groups;
  const int64_t at = static_cast<int64_t>(i) * V;  // == pixel * channels + g * V
  float acc[V];
  LoadVector(static_cast<const T*>(a.input) + at, acc);
  if (a.bias != nullptr) AddVector<T>(a.bias, static_cast<int64_t>(g) * V, acc);
  if (a.position != nullptr) {
    AddVector<T>(a.position, static_cast<int64_t>(pixel % image_pixels) * groups * V + g * V, acc);
  }
  if (a.skip != nullptr) AddVector<T>(a.skip, at, acc);
  if (a.relu) {
#pragma unroll
    for (int k = 0; k < V; ++k) acc[k] = fmaxf(acc[k], 0.0F);
  }
  StoreVector(static_cast<T*>(a.output) + at, acc);
}

template <typename T>
bool Launch(const NhwcEpilogueArgs& a, cudaStream_t stream, int* code) {
  constexpr int V = kLanes<T>;
  if (a.channels % V != 0) return false;
  const int64_t groups = a.channels / V;
  const int64_t total = a.pixels * groups;
  if (total > 0xffffffffLL) return false;
  constexpr int kThreads = 256;
  const int64_t blocks = (total + kThreads - 1) / kThreads;
  NhwcEpilogueKernel<T><<<static_cast<unsigned>(blocks), kThreads, 0, stream>>>(
      a, static_cast<unsigned>(total), static_cast<unsigned>(groups),
      static_cast<unsigned>(a.image_pixels));
  *code = static_cast<int>(cudaGetLastError());
  return true;
}

}  // namespace

bool LaunchNhwcEpilogue(const NhwcEpilogueArgs& args, void* stream, int* code) {
  if (args.pixels <= 0 || args.channels <= 0 || args.image_pixels <= 0 ||
      args.pixels % args.image_pixels != 0 || args.input == nullptr || args.output == nullptr) {
    return false;
  }
  for (const void* p : {args.input, static_cast<const void*>(args.output), args.bias,
                        args.position, args.skip}) {
    if (p != nullptr && !Aligned16(p)) return false;
  }
  const auto s = static_cast<cudaStream_t>(stream);
  return WithElementType(args.type, false, [&](auto tag) {
    return Launch<typename decltype(tag)::type>(args, s, code);
  });
}

}  // namespace colon3r::model::cuda
