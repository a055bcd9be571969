// `colon3r bench-predict --config vggt_1b --frames 1,8,32 --device cuda`: VGGT inference latency
// (median and p90 over --iters timed runs after --warmup runs) and peak GPU memory per frame
// count, with random weights (the numbers do not depend on the values), as a Markdown table and
// optionally JSON. The official PyTorch README measures 518x518 frames with bf16 autocast.
#include <ATen/ATen.h>
#include <c10/core/GradMode.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <sstream>
#include <string>
#include <vector>

#include "colon3r/core/file_util.hpp"
#include "colon3r/core/logging.hpp"
#include "colon3r/model/vggt.hpp"
#include "colon3r/model/vggt_config.hpp"
#include "colon3r/tensor/torch_compat.hpp"
#include "commands.hpp"

namespace colon3r::cli {
namespace {

Result<std::vector<int64_t>> ParseFrames(const std::string& text) {
  std::vector<int64_t> out;
  std::stringstream in(text);
  std::string item;
  while (std::getline(in, item, ',')) {
    char* end = nullptr;
    const long long v = std::strtoll(item.c_str(), &end, 10);
    if (item.empty() || *end != '\0' || v < 1) {
      return InvalidArgumentError("--frames '" + text + "': expected positive integers like 1,8,32");
    }
    out.push_back(v);
  }
  if (out.empty()) return InvalidArgumentError("--frames: empty");
  return out;
}

double Percentile(std::vector<double> v, double q) {
  std::sort(v.begin(), v.end());
  const double pos = q * (v.size() - 1);
  const size_t lo = static_cast<size_t>(pos);
  const size_t hi = std::min(lo + 1, v.size() - 1);
  return v[lo] + (pos - lo) * (v[hi] - v[lo]);
}

Status RunBenchPredict(const Flags& flags) {
  auto log = GetLogger("bench");
  ASSIGN_OR_RETURN(const model::VggtConfig config,
                   model::VggtConfig::FromPreset(flags.Get("config")));
  ASSIGN_OR_RETURN(const std::vector<int64_t> frame_counts, ParseFrames(flags.Get("frames")));
  ASSIGN_OR_RETURN(const long long size, flags.GetInt("size"));
  ASSIGN_OR_RETURN(const long long iters, flags.GetInt("iters"));
  ASSIGN_OR_RETURN(const long long warmup, flags.GetInt("warmup"));
  if (size < config.patch_size || size % config.patch_size != 0) {
    return InvalidArgumentError("--size " + std::to_string(size) + ": must be a multiple of " +
                                std::to_string(config.patch_size));
  }
  if (iters < 1 || warmup < 0) return InvalidArgumentError("--iters must be >= 1, --warmup >= 0");
  const std::string device_name = flags.Get("device");
  const std::string dtype = flags.Get("dtype");
  if (device_name != "cpu" && device_name != "cuda") {
    return InvalidArgumentError("--device '" + device_name + "': expected cpu or cuda");
  }
  if (dtype != "bf16" && dtype != "f32") {
    return InvalidArgumentError("--dtype '" + dtype + "': expected bf16 or f32");
  }
  const bool cuda = device_name == "cuda";
  if (cuda && !CudaAvailable()) {
    return UnavailableError("--device cuda: this build or machine has no CUDA device");
  }
  if (dtype == "bf16" && !cuda) return InvalidArgumentError("--dtype bf16 needs --device cuda");
  const AttentionBackend backend =
      dtype == "bf16" ? AttentionBackend::kFlashOrEfficient
                      : (cuda ? AttentionBackend::kEfficient : AttentionBackend::kMath);
  RETURN_IF_ERROR(SetAttentionBackend(backend));

  log->info("building {} with random weights", flags.Get("config"));
  ASSIGN_OR_RETURN(std::shared_ptr<model::Vggt> vggt, model::CreateVggt(config, 0));
  vggt->eval();
  const at::Device device = cuda ? at::Device(at::kCUDA) : at::Device(at::kCPU);
  vggt->to(device);
  model::VggtForwardOptions options;
  if (dtype == "bf16") options.autocast_dtype = at::kBFloat16;
  c10::NoGradGuard no_grad;

  nlohmann::json rows = nlohmann::json::array();
  std::string table =
      "| frames | size | dtype | attention | median ms | p90 ms | ms / frame | peak alloc GiB | "
      "peak reserved GiB |\n|---|---|---|---|---|---|---|---|---|\n";
  for (const int64_t frames : frame_counts) {
    const at::Tensor images = at::rand({1, frames, 3, size, size}, at::kFloat).to(device);
    CudaSynchronize();
    CudaResetPeakMemory();
    std::vector<double> ms;
    for (long long i = 0; i < warmup + iters; ++i) {
      CudaSynchronize();
      const auto t0 = std::chrono::steady_clock::now();
      auto out = vggt->Forward(images, options);
      if (!out.ok()) return out.status();
      CudaSynchronize();
      const double elapsed =
          std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
      if (i >= warmup) ms.push_back(elapsed);
    }
    const double gib = 1024.0 * 1024.0 * 1024.0;
    const double median = Percentile(ms, 0.5), p90 = Percentile(ms, 0.9);
    const double alloc = CudaPeakAllocatedBytes() / gib, reserved = CudaPeakReservedBytes() / gib;
    char line[256];
    std::snprintf(line, sizeof(line), "| %lld | %lldx%lld | %s | %s | %.1f | %.1f | %.1f | %.2f | %.2f |\n",
                  static_cast<long long>(frames), size, size, dtype.c_str(),
                  AttentionBackendName(backend), median, p90, median / frames, alloc, reserved);
    table += line;
    log->info("frames={} median_ms={:.1f} p90_ms={:.1f} peak_alloc_gib={:.2f}", frames, median,
              p90, alloc);
    rows.push_back({{"frames", frames}, {"size", size}, {"dtype", dtype},
                    {"attention", AttentionBackendName(backend)}, {"median_ms", median},
                    {"p90_ms", p90}, {"peak_allocated_gib", alloc},
                    {"peak_reserved_gib", reserved}, {"iters", iters}});
  }
  std::printf("VGGT %s on %s (%s), LibTorch %s\n\n%s", flags.Get("config").c_str(),
              cuda ? CudaDeviceName().c_str() : "CPU", device_name.c_str(),
              TorchVersionString().c_str(), table.c_str());
  if (flags.Has("json")) {
    const nlohmann::json doc = {{"config", flags.Get("config")},
                                {"device", cuda ? CudaDeviceName() : "cpu"},
                                {"torch", TorchVersionString()},
                                {"rows", rows}};
    RETURN_IF_ERROR(WriteFileAtomically(flags.Get("json"), doc.dump(2) + "\n"));
  }
  return OkStatus();
}

}  // namespace

Command BenchPredictCommand() {
  return {"bench-predict",
          "VGGT inference benchmark (random weights): median latency and peak GPU memory per "
          "frame count",
          "colon3r bench-predict --config vggt_1b --frames 1,8,32 --device cuda [--dtype bf16|f32] "
          "[--size 518] [--iters 10] [--warmup 3] [--json FILE]",
          {{"config", "model preset: vggt_1b, small or tiny", false, false, "vggt_1b"},
           {"frames", "comma-separated frame counts", false, false, "1,8,32"},
           {"device", "cuda or cpu", false, false, "cuda"},
           {"dtype", "bf16 (aggregator under autocast, heads f32) or f32", false, false, "bf16"},
           {"size", "square frame size in pixels (multiple of 14)", false, false, "518"},
           {"iters", "timed runs per frame count", false, false, "10"},
           {"warmup", "untimed runs first", false, false, "3"},
           {"json", "also write the rows to this JSON file", false, false, ""}},
          &RunBenchPredict};
}

}  // namespace colon3r::cli
