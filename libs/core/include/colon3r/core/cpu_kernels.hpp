// Which CPU kernels LibTorch and oneDNN run, fixed for reproducibility (README "When are two runs
// bit-identical?"). LibTorch picks its vectorised kernels by the CPU (AVX-512 where the CPU has
// it, else AVX2) and oneDNN its convolution code the same way; the two families round
// differently, so the same run on an AVX-512 machine and on an AVX2-only machine gives different
// bytes, and after a few hundred updates different third digits. Pinning both to AVX2, which
// every x86-64 CPU of the last decade has, makes those machines agree (with the same thread
// count, run.threads).
//
// Called first thing in the CLI's and every service's main, before any tensor exists (both
// libraries read their variables once, at the first kernel they dispatch):
//   ATEN_CPU_CAPABILITY=avx2 and ONEDNN_MAX_CPU_ISA=AVX2, each unless already set;
//   COLON3R_CPU_KERNELS=native leaves both to the libraries (the fastest kernels of this CPU).
// No effect on CUDA kernels.
#pragma once

#include <string>

namespace colon3r {

// Sets the variables above; returns a one-line description for the log ("avx2 (pinned)",
// "native", or the user's own values).
std::string PinCpuKernels();

}  // namespace colon3r
