#include "colon3r/core/cpu_kernels.hpp"

#include <cstdlib>
#include <string>

namespace colon3r {

std::string PinCpuKernels() {
  const char* mode = std::getenv("COLON3R_CPU_KERNELS");
  if (mode != nullptr && std::string(mode) == "native") return "native (COLON3R_CPU_KERNELS)";
  const char* aten = std::getenv("ATEN_CPU_CAPABILITY");
  const char* dnnl = std::getenv("ONEDNN_MAX_CPU_ISA");
  const bool user = aten != nullptr || dnnl != nullptr;
  setenv("ATEN_CPU_CAPABILITY", "avx2", /*overwrite=*/0);
  setenv("ONEDNN_MAX_CPU_ISA", "AVX2", /*overwrite=*/0);
  if (!user) return "avx2 (pinned; COLON3R_CPU_KERNELS=native for this CPU's own)";
  return std::string("ATEN_CPU_CAPABILITY=") + std::getenv("ATEN_CPU_CAPABILITY") +
         " ONEDNN_MAX_CPU_ISA=" + std::getenv("ONEDNN_MAX_CPU_ISA");
}

}  // namespace colon3r
