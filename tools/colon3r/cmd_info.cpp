// `colon3r version`: the build's versions (LibTorch, CUDA), for bug reports.
#include <cstdio>

#include "colon3r/tensor/torch_compat.hpp"
#include "commands.hpp"

namespace colon3r::cli {
namespace {

Status RunVersion(const Flags&) {
#ifdef COLON3R_WITH_CUDA
  const char* cuda_build = "on";
#else
  const char* cuda_build = "off";
#endif
  std::printf("colon3r 0.1.0\nlibtorch %s\ncuda build %s, device %s\n", TorchVersionString().c_str(),
              cuda_build, CudaAvailable() ? "available" : "not available");
  return OkStatus();
}

}  // namespace

Command VersionCommand() {
  return {"version", "print the versions this build links (LibTorch, CUDA)", "colon3r version", {},
          &RunVersion};
}

}  // namespace colon3r::cli
