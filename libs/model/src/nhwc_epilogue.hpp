#pragma once

// The element-wise tail of a DPT head convolution on a channels-last (NHWC) map as one CUDA
// kernel, at inference: out = act(conv + bias[c] + position[y, x, c] + skip), each term optional,
// act ReLU or none; each thread moves 16 bytes of one pixel's channels. It replaces LibTorch's
// separate bias add (a broadcast over a channels-last output: its strided kernel ran at ~0.7 TB/s,
// 7.1 ms in 69 calls of the 8-frame VGGT-1B forward, PERF.md 2026-12-25) and the add of the
// UV positional embedding, the ReLU or the residual that follow it.
//
// Numerics: the terms summed in float32 in that order and rounded once at the store (the
// operator path rounds after each term).
//
// No torch header: the caller (dpt_head.cpp) checks the tensors and passes raw pointers.

#include <cstdint>

#include "qk_norm_rope.hpp"  // ElementType

namespace colon3r::model::cuda {

struct NhwcEpilogueArgs {
  ElementType type = ElementType::kFloat32;
  const void* input = nullptr;     // [pixels, channels] contiguous (pixels = images * image_pixels)
  void* output = nullptr;          // the same shape; may be `input` (in place)
  const void* bias = nullptr;      // [channels] or null
  const void* position = nullptr;  // [image_pixels, channels], added to every image; or null
  const void* skip = nullptr;      // [pixels, channels] or null
  int64_t pixels = 0, image_pixels = 0, channels = 0;
  bool relu = false;
};

// Launches on `stream` (a cudaStream_t) and returns true with *code the launch's cudaError_t
// (0 = success) when the kernel takes the arguments: channels a multiple of 16 bytes' worth,
// 16-byte aligned pointers, positive sizes with pixels a multiple of image_pixels, and fewer
// than 2^32 vectors. false (nothing launched): the caller takes the operator path.
bool LaunchNhwcEpilogue(const NhwcEpilogueArgs& args, void* stream, int* code);

}  // namespace colon3r::model::cuda
