#include "colon3r/tensor/kineto_trace.hpp"

#include <c10/util/Exception.h>
#include <torch/csrc/autograd/profiler_kineto.h>

#include <filesystem>
#include <set>

#include "colon3r/tensor/torch_compat.hpp"

namespace colon3r {

Status KinetoTrace(const std::function<Status()>& work, int64_t repeat, const std::string& out) {
  namespace prof = torch::profiler::impl;
  const prof::ProfilerConfig config(prof::ProfilerState::KINETO);
  std::set<prof::ActivityType> activities = {prof::ActivityType::CPU};
  if (CudaAvailable()) activities.insert(prof::ActivityType::CUDA);
  torch::autograd::profiler::prepareProfiler(config, activities);
  torch::autograd::profiler::enableProfiler(config, activities);
  Status status = OkStatus();
  for (int64_t i = 0; i < repeat && status.ok(); ++i) status = work();
  CudaSynchronize();
  const auto result = torch::autograd::profiler::disableProfiler();
  RETURN_IF_ERROR(status);
  // Kineto writes the file itself: into a temporary beside `out`, renamed when complete, so that
  // a failed write never leaves half a trace under the name.
  const std::string partial = out + ".partial";
  try {
    result->save(partial);
  } catch (const c10::Error& e) {
    // Debian's LibTorch 1.13 is built without Kineto: it profiles, but cannot save a trace.
    const std::string what = e.what_without_backtrace();
    return UnavailableError("KinetoTrace: this LibTorch cannot write " + out + " (" +
                            what.substr(0, what.find('\n')) + ")");
  }
  std::error_code ec;
  if (!std::filesystem::exists(partial, ec) || std::filesystem::file_size(partial, ec) == 0) {
    return UnavailableError("KinetoTrace: could not write " + out);
  }
  std::filesystem::rename(partial, out, ec);
  if (ec) return UnavailableError("KinetoTrace: cannot rename into " + out + ": " + ec.message());
  return OkStatus();
}

}  // namespace colon3r
