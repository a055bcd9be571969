#pragma once
// A Chrome trace (chrome://tracing, Perfetto) of a stretch of work from LibTorch's Kineto
// profiler: every operator on the host and every kernel and copy on the CUDA device, for
// tools/gpu/trace_summary.py (GPU busy share of the span, time per kernel family).
//
//   RETURN_IF_ERROR(KinetoTrace([&] { return RunOneUpdate(); }, /*repeat=*/1, "update.json"));
//
// The profiler itself slows the host: the trace tells where the device's time goes and how much
// of the span it idles, not the untraced wall time. One trace at a time per process.
#include <cstdint>
#include <functional>
#include <string>

#include "colon3r/core/status.hpp"

namespace colon3r {

// Runs `work` `repeat` times under the profiler (the device synchronised at the end) and writes
// the trace to `out`; the first error of `work` ends it (the profiler stopped, nothing written).
// Unavailable when the file cannot be written, or this LibTorch cannot save traces (built without
// Kineto, as Debian's 1.13: the message says so; the GPU machine's wheels can).
Status KinetoTrace(const std::function<Status()>& work, int64_t repeat, const std::string& out);

}  // namespace colon3r
