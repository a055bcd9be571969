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

// True when this build links CUDA-enabled LibTorch and a CUDA device is visible.
bool CudaAvailable();

}  // namespace colon3r
