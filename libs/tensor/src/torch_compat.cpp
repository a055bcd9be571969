#include "colon3r/tensor/torch_compat.hpp"

#include <ATen/Context.h>

namespace colon3r {

std::string TorchVersionString() {
  return std::to_string(TORCH_VERSION_MAJOR) + "." + std::to_string(TORCH_VERSION_MINOR) + "." +
         std::to_string(TORCH_VERSION_PATCH);
}

bool CudaAvailable() { return at::hasCUDA(); }

}  // namespace colon3r
