// Bilinear NHWC resizing (upsample_nhwc.hpp): one thread per 16 bytes of an output pixel's
// channels.
#include "upsample_nhwc.hpp"

#include <cstdint>

#include "cuda_vector.cuh"

namespace colon3r::model::cuda {
namespace {

// LibTorch's area_pixel_compute_source_index for linear modes.
__device__ __forceinline__ float SourceIndex(float scale, int dst, bool align_corners) {
  if (align_corners) return scale * static_cast<float>(dst);
  return fmaxf(scale * (static_cast<float>(dst) + 0.5F) - 0.5F, 0.0F);
}

template <typename T>
__global__ void BilinearNhwcKernel(BilinearNhwcArgs a, float scale_h, float scale_w,
                                   unsigned total, unsigned groups) {
  constexpr int V = kLanes<T>;
  const unsigned i = blockIdx.x * blockDim.x + threadIdx.x;
  if (i >= total) return;
  const unsigned g = i % groups;
  unsigned p = i / groups;
  const int x = static_cast<int>(p % static_cast<unsigned>(a.out_w));
  p /= static_cast<unsigned>(a.out_w);
  const int y = static_cast<int>(p % static_cast<unsigned>(a.out_h));
  const unsigned n = p / static_cast<unsigned>(a.out_h);
  const int in_h = static_cast<int>(a.in_h);
  const int in_w = static_cast<int>(a.in_w);

  const float h1r = SourceIndex(scale_h, y, a.align_corners);
  const int h1 = static_cast<int>(h1r);
  const int h1p = h1 < in_h - 1 ? 1 : 0;
  const float h1lambda = h1r - static_cast<float>(h1);
  const float h0lambda = 1.0F - h1lambda;
  const float w1r = SourceIndex(scale_w, x, a.align_corners);
  const int w1 = static_cast<int>(w1r);
  const int w1p = w1 < in_w - 1 ? 1 : 0;
  const float w1lambda = w1r - static_cast<float>(w1);
  const float w0lambda = 1.0F - w1lambda;

  const int64_t c = a.channels;
  const T* in = static_cast<const T*>(a.input) +
                ((static_cast<int64_t>(n) * in_h + h1) * in_w + w1) * c + g * V;
  float v00[V], v01[V], v10[V], v11[V];
  LoadVector(in, v00);
  LoadVector(in + w1p * c, v01);
  LoadVector(in + static_cast<int64_t>(h1p) * in_w * c, v10);
  LoadVector(in + (static_cast<int64_t>(h1p) * in_w + w1p) * c, v11);
  float out[V];
#pragma unroll
  for (int k = 0; k < V; ++k) {
    out[k] = h0lambda * (w0lambda * v00[k] + w1lambda * v01[k]) +
             h1lambda * (w0lambda * v10[k] + w1lambda * v11[k]);
  }
  StoreVector(static_cast<T*>(a.output) +
                  ((static_cast<int64_t>(n) * a.out_h + y) * a.out_w + x) * c + g * V,
              out);
}

// LibTorch's area_pixel_compute_scale (no explicit scale factor).
float Scale(int64_t in, int64_t out, bool align_corners) {
  if (align_corners) {
    return out > 1 ? (static_cast<float>(in) - 1.0F) / (static_cast<float>(out) - 1.0F) : 0.0F;
  }
  return static_cast<float>(in) / static_cast<float>(out);
}

template <typename T>
bool Launch(const BilinearNhwcArgs& a, cudaStream_t stream, int* code) {
  constexpr int V = kLanes<T>;
  if (a.channels % V != 0) return false;
  const int64_t groups = a.channels / V;
  const int64_t total = a.batch * a.out_h * a.out_w * groups;
  if (total > 0xffffffffLL || a.in_h > 0x7fffffffLL || a.in_w > 0x7fffffffLL) return false;
  constexpr int kThreads = 256;
  const int64_t blocks = (total + kThreads - 1) / kThreads;
  BilinearNhwcKernel<T><<<static_cast<unsigned>(blocks), kThreads, 0, stream>>>(
      a, Scale(a.in_h, a.out_h, a.align_corners), Scale(a.in_w, a.out_w, a.align_corners),
      static_cast<unsigned>(total), static_cast<unsigned>(groups));
  *code = static_cast<int>(cudaGetLastError());
  return true;
}

}  // namespace

bool LaunchBilinearNhwc(const BilinearNhwcArgs& args, void* stream, int* code) {
  if (args.batch <= 0 || args.channels <= 0 || args.in_h <= 0 || args.in_w <= 0 ||
      args.out_h <= 0 || args.out_w <= 0) {
    return false;
  }
  if (!Aligned16(args.input) || !Aligned16(args.output)) return false;
  const auto s = static_cast<cudaStream_t>(stream);
  return WithElementType(args.type, false, [&](auto tag) {
    return Launch<typename decltype(tag)::type>(args, s, code);
  });
}

}  // namespace colon3r::model::cuda
