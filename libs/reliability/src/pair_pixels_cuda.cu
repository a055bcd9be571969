// The per-pair pixel terms of pair_pixels.hpp as one CUDA kernel: a grid-stride loop of one
// thread per (pair, pixel), the body shared with the CPU loop.
#include <cuda_runtime.h>

#include "pair_pixels.hpp"

namespace colon3r::reliability::internal {
namespace {

constexpr int kThreadsPerBlock = 256;

template <typename T>
__global__ void __launch_bounds__(kThreadsPerBlock) PairPixelsKernel(PairPixelArgs<T> a, int64_t n) {
  const int64_t stride = static_cast<int64_t>(gridDim.x) * blockDim.x;
  for (int64_t index = static_cast<int64_t>(blockIdx.x) * blockDim.x + threadIdx.x; index < n;
       index += stride) {
    PairPixel(a, index);
  }
}

template <typename T>
int Launch(const PairPixelArgs<T>& a, void* stream) {
  const int64_t n = a.pairs * a.height * a.width;
  if (n == 0) return 0;
  // Enough blocks to fill the GPU many times over; the loop covers the rest.
  const int64_t wanted = (n + kThreadsPerBlock - 1) / kThreadsPerBlock;
  const unsigned blocks = static_cast<unsigned>(wanted < (int64_t{1} << 20) ? wanted : (int64_t{1} << 20));
  PairPixelsKernel<T><<<blocks, kThreadsPerBlock, 0, static_cast<cudaStream_t>(stream)>>>(a, n);
  return static_cast<int>(cudaGetLastError());
}

}  // namespace

int LaunchPairPixels(const PairPixelArgs<float>& a, void* stream) { return Launch(a, stream); }
int LaunchPairPixels(const PairPixelArgs<double>& a, void* stream) { return Launch(a, stream); }

const char* PairPixelsErrorName(int code) {
  return cudaGetErrorString(static_cast<cudaError_t>(code));
}

}  // namespace colon3r::reliability::internal
