#pragma once

// Bilinear resizing of a channels-last (NHWC) image batch as one CUDA kernel, for the DPT heads'
// fusion upsamples and final resize at inference: each thread writes 16 bytes of channels (8
// bf16 / half, 4 float32) of one output pixel from four 16-byte loads. LibTorch's NHWC kernel
// computes one channel per thread with 2-byte loads and ran at ~1/10 of HBM speed in the 8-frame
// VGGT-1B profile (969 us per call, PERF.md 2026-12-25).
//
// Numerics: LibTorch's formula (area_pixel_compute_scale / _source_index, h0 * (w0 * a + w1 * b)
// + h1 * (w0 * c + w1 * d) in float32, one rounding at the store).
//
// No torch header: the caller (dpt_head.cpp) checks the tensor and passes raw pointers.

#include <cstdint>

#include "qk_norm_rope.hpp"  // ElementType

namespace colon3r::model::cuda {

struct BilinearNhwcArgs {
  ElementType type = ElementType::kFloat32;
  const void* input = nullptr;  // [batch, in_h, in_w, channels] contiguous
  void* output = nullptr;       // [batch, out_h, out_w, channels] contiguous
  int64_t batch = 0, channels = 0, in_h = 0, in_w = 0, out_h = 0, out_w = 0;
  bool align_corners = true;
};

// Launches on `stream` (a cudaStream_t) and returns true with *code the launch's cudaError_t
// (0 = success) when the kernel takes the arguments: channels a multiple of 16 bytes' worth,
// 16-byte aligned pointers, every size positive and the output's vectors under 2^32. false
// (nothing launched): the caller resizes another way.
bool LaunchBilinearNhwc(const BilinearNhwcArgs& args, void* stream, int* code);

}  // namespace colon3r::model::cuda
