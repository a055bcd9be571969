#pragma once

// The fused attention prologue of VGGT's frame and global blocks, as one CUDA kernel: q and k
// read out of the qkv Linear's output, each head vector LayerNorm'd (q_norm / k_norm), rotated by
// the 2-D RoPE of its token, and written as contiguous [B,heads,N,head_dim] tensors for SDPA. The
// unfused path is ~25 kernels per block (two strided copies, two LayerNorms, chunk / cat /
// mul / add of RoPE for q and for k), each a full pass over q or k; this is one pass.
//
// Numerics: every value is read into float32, normalised and rotated in float32, and rounded to
// the element type once at the end (the unfused path rounds after the LayerNorm and after each
// RoPE operation), so in bf16 it is at least as close to the float32 path as the unfused one.
//
// No torch header: the caller (layers.cpp) checks shapes and passes raw pointers.

#include <cstdint>

namespace colon3r::model::cuda {

enum class ElementType { kFloat32, kFloat16, kBfloat16 };

struct QkNormRopeArgs {
  ElementType type = ElementType::kFloat32;
  // qkv: [batch, tokens, 3, heads, head_dim] in elements (the last dimension contiguous); only
  // the q (0) and k (1) slots are read.
  const void* qkv = nullptr;
  int64_t batch = 0, tokens = 0, heads = 0, head_dim = 0;
  int64_t stride_batch = 0, stride_token = 0, stride_slot = 0, stride_head = 0;
  // LayerNorm affine parameters [head_dim] of the element type (nullptr: weight 1, bias 0).
  const void* q_weight = nullptr;
  const void* q_bias = nullptr;
  const void* k_weight = nullptr;
  const void* k_bias = nullptr;
  float eps = 1e-5F;
  // positions: int64 (y, x) per token, [batch or 1, tokens, 2] contiguous;
  // positions_batch_stride 0 broadcasts one table over the batch. Every value < table_length.
  const int64_t* positions = nullptr;
  int64_t positions_batch_stride = 0;
  // cos / sin tables [table_length, head_dim / 2] of the element type, contiguous: row p is
  // the angle table at coordinate p (Rope2D's tables).
  const void* cos = nullptr;
  const void* sin = nullptr;
  // Outputs [batch, heads, tokens, head_dim], contiguous, of the element type.
  void* q_out = nullptr;
  void* k_out = nullptr;
  // The vectorised kernel (16-byte loads, a head vector in registers over head_dim / V threads)
  // where it applies: head_dim a multiple of 4 V with head_dim / V a power of two <= 32 (V = 4
  // float32, 8 half / bf16: VGGT-1B's 64), 16-byte aligned pointers and strides; otherwise, or
  // when false, the warp-per-row kernel. The same numerics (float32 until one rounding at the
  // store); the sums of the statistics in another order.
  bool vectorised = true;
};

// The largest head_dim the kernel takes (one warp's float32 row in shared memory).
constexpr int64_t kQkNormRopeMaxHeadDim = 1024;

// Launches on `stream` (a cudaStream_t); returns the cudaError_t of the launch as an int
// (0 = success). head_dim must be a multiple of 4 and <= kQkNormRopeMaxHeadDim.
int LaunchQkNormRope(const QkNormRopeArgs& args, void* stream);
// cudaGetErrorString of such a code.
const char* CudaErrorName(int code);

}  // namespace colon3r::model::cuda
