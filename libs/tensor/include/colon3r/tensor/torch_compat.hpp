// The one place where LibTorch 1.13 (Debian, CPU) and 2.x (CUDA, GPU machine) differ.
// Every version-specific call goes through a function here.
#pragma once

#include <ATen/ATen.h>
#include <torch/version.h>

#include <string>

#define COLON3R_TORCH_AT_LEAST(major, minor) \
  (TORCH_VERSION_MAJOR > (major) ||          \
   (TORCH_VERSION_MAJOR == (major) && TORCH_VERSION_MINOR >= (minor)))

namespace colon3r {

// "1.13.1" / "2.11.0".
std::string TorchVersionString();

// Seeds LibTorch's default CPU generator only. at::manual_seed also seeds every CUDA device,
// which initialises CUDA in processes that never use it (tests, CPU tools).
void ManualSeedCpu(uint64_t seed);

// True when this build links CUDA-enabled LibTorch and a CUDA device is visible.
bool CudaAvailable();

// Attention without mask or dropout: softmax(q k^T / sqrt(D)) v for q [...,Nq,D] and
// k, v [...,Nk,D] (same leading dims and dtype) -> [...,Nq,D]. LibTorch >= 2.0:
// at::scaled_dot_product_attention (fused kernels, autograd-aware); 1.13: the plain formula
// (q * D^-1/2) k^T -> softmax -> v. Same math; the rounding differs by kernel.
at::Tensor ScaledDotProductAttention(const at::Tensor& q, const at::Tensor& k,
                                     const at::Tensor& v);

}  // namespace colon3r
