// `colon3r bench-predict --config vggt_1b --frames 1,8,32 --device cuda`: VGGT inference latency
// (median and p90 over --iters timed runs after --warmup runs) and peak GPU memory per inference
// precision and frame count, eager and (--graph) as a replayed CUDA graph, with random weights
// (the times do not depend on the values), as a Markdown table and optionally JSON. Each reduced
// precision is checked against the float32 forward of the same weights on the same input: depth
// and confidence (mean relative error), world points (relative L2 error) and the pose encoding
// (largest absolute difference). The official PyTorch README measures 518x518 frames with bf16
// autocast (--precision autocast).
#include <ATen/ATen.h>
#include <ATen/CPUGeneratorImpl.h>
#include <c10/core/GradMode.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "colon3r/core/file_util.hpp"
#include "colon3r/core/logging.hpp"
#include "colon3r/model/layers.hpp"
#include "colon3r/model/vggt.hpp"
#include "colon3r/model/vggt_config.hpp"
#include "colon3r/model/vggt_graph.hpp"
#include "colon3r/tensor/torch_compat.hpp"
#include "bench_util.hpp"
#include "commands.hpp"

namespace colon3r::cli {
namespace {

using model::InferencePrecision;

Result<std::vector<int64_t>> ParseFrames(const std::string& text) {
  std::vector<int64_t> out;
  for (const std::string& item : SplitCommas(text)) {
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

// The precisions of `text`, in the order the one-way casts allow (f32, autocast, bf16,
// bf16-heads), each once.
Result<std::vector<InferencePrecision>> ParsePrecisions(const std::string& text) {
  std::vector<InferencePrecision> out;
  for (const std::string& item : SplitCommas(text)) {
    auto p = model::ParseInferencePrecision(item);
    if (!p.ok()) return InvalidArgumentError("--precision '" + text + "': " + p.status().message());
    if (std::find(out.begin(), out.end(), *p) == out.end()) out.push_back(*p);
  }
  if (out.empty()) return InvalidArgumentError("--precision: empty");
  std::sort(out.begin(), out.end());
  return out;
}

Result<std::vector<AttentionBackend>> ParseBackends(const std::string& text) {
  std::vector<AttentionBackend> out;
  for (const std::string& item : SplitCommas(text)) {
    ASSIGN_OR_RETURN(const AttentionBackend b, ParseAttentionBackend(item));
    out.push_back(b);
  }
  if (out.empty()) return InvalidArgumentError("--attention: empty");
  return out;
}

// --fused: "on", "off" or both, in the given order; empty: the process's own setting
// (COLON3R_FUSED_QK_NORM_ROPE, on unless it says off).
Result<std::vector<bool>> ParseOnOff(const std::string& text) {
  if (text.empty()) return std::vector<bool>{model::FusedQkNormRopeEnabled()};
  std::vector<bool> out;
  for (const std::string& item : SplitCommas(text)) {
    if (item != "on" && item != "off") {
      return InvalidArgumentError("--fused '" + text + "': expected on, off or on,off");
    }
    out.push_back(item == "on");
  }
  if (out.empty()) return InvalidArgumentError("--fused: empty");
  return out;
}

// The outputs the check compares, on the CPU in float64.
struct Reference {
  at::Tensor depth, depth_conf, points, pose_enc;
};

Reference ReferenceOf(const model::VggtOutput& out) {
  auto cpu = [](const at::Tensor& t) { return t.detach().to(at::kCPU, at::kDouble); };
  return {cpu(out.depth), cpu(out.depth_conf), cpu(out.world_points), cpu(out.pose_enc)};
}

struct Errors {
  // pose: the largest absolute difference of the pose encoding (the table's column);
  // pose_mean: the mean one (the log and JSON), steadier across roundings than a maximum.
  double depth = 0, depth_conf = 0, points = 0, pose = 0, pose_mean = 0;
};

Errors Compare(const Reference& got, const Reference& ref) {
  auto mean_rel = [](const at::Tensor& a, const at::Tensor& b) {
    return ((a - b).abs() / b.abs().clamp_min(1e-12)).mean().item<double>();
  };
  Errors e;
  e.depth = mean_rel(got.depth, ref.depth);
  e.depth_conf = mean_rel(got.depth_conf, ref.depth_conf);
  e.points = ((got.points - ref.points).norm() / ref.points.norm().clamp_min(1e-12)).item<double>();
  e.pose = (got.pose_enc - ref.pose_enc).abs().max().item<double>();
  e.pose_mean = (got.pose_enc - ref.pose_enc).abs().mean().item<double>();
  return e;
}

struct Timing {
  double median = 0, p90 = 0, alloc_gib = 0, reserved_gib = 0;
};

Result<Timing> TimeRuns(long long warmup, long long iters, const std::function<Status()>& run) {
  CudaSynchronize();
  CudaResetPeakMemory();
  std::vector<double> ms;
  for (long long i = 0; i < warmup + iters; ++i) {
    CudaSynchronize();
    const auto t0 = std::chrono::steady_clock::now();
    RETURN_IF_ERROR(run());
    CudaSynchronize();
    const double elapsed =
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    if (i >= warmup) ms.push_back(elapsed);
  }
  const double gib = 1024.0 * 1024.0 * 1024.0;
  return Timing{Percentile(ms, 0.5), Percentile(ms, 0.9), CudaPeakAllocatedBytes() / gib,
                CudaPeakReservedBytes() / gib};
}

// What the flags ask for, validated.
struct Plan {
  std::string preset;
  model::VggtConfig config;
  std::vector<int64_t> frames;
  std::vector<InferencePrecision> precisions;
  // Fused attention on CUDA (by default kAuto: cuDNN for bf16 on sm90+, flash elsewhere,
  // memory-efficient for float32; never the silent math fallback); the reference kernel on the CPU.
  std::vector<AttentionBackend> backends;
  // The fused q/k norm + RoPE kernel on / off (model::SetFusedQkNormRope), for the A/B.
  std::vector<bool> fused;
  long long size = 0, iters = 0, warmup = 0;
  bool cuda = false, graphs = false, heads = true;
};

Result<Plan> PlanOf(const Flags& flags) {
  Plan plan;
  plan.preset = flags.Get("config");
  ASSIGN_OR_RETURN(plan.config, model::VggtConfig::FromPreset(plan.preset));
  ASSIGN_OR_RETURN(plan.frames, ParseFrames(flags.Get("frames")));
  ASSIGN_OR_RETURN(plan.precisions, ParsePrecisions(flags.Get("precision")));
  ASSIGN_OR_RETURN(plan.size, flags.GetInt("size"));
  ASSIGN_OR_RETURN(plan.iters, flags.GetInt("iters"));
  ASSIGN_OR_RETURN(plan.warmup, flags.GetInt("warmup"));
  plan.graphs = flags.GetSwitch("graph");
  const std::string parts = flags.Get("parts");
  if (parts != "all" && parts != "aggregator") {
    return InvalidArgumentError("--parts '" + parts + "': expected all or aggregator");
  }
  plan.heads = parts == "all";
  const int64_t patch = plan.config.patch_size;
  if (plan.size < patch || plan.size % patch != 0) {
    return InvalidArgumentError("--size " + std::to_string(plan.size) +
                                ": must be a multiple of " + std::to_string(patch));
  }
  if (plan.iters < 1 || plan.warmup < 0) {
    return InvalidArgumentError("--iters must be >= 1, --warmup >= 0");
  }
  const std::string device = flags.Get("device");
  if (device != "cpu" && device != "cuda") {
    return InvalidArgumentError("--device '" + device + "': expected cpu or cuda");
  }
  plan.cuda = device == "cuda";
  if (plan.cuda && !CudaAvailable()) {
    return UnavailableError("--device cuda: this build or machine has no CUDA device");
  }
  if (!plan.cuda && (plan.precisions.size() != 1 ||
                     plan.precisions[0] != InferencePrecision::kFloat32 || plan.graphs)) {
    return InvalidArgumentError("--device cpu: only --precision f32, without --graph");
  }
  ASSIGN_OR_RETURN(plan.backends, ParseBackends(plan.cuda ? flags.Get("attention") : "math"));
  ASSIGN_OR_RETURN(plan.fused, ParseOnOff(flags.Get("fused")));
  return plan;
}

// The Markdown table and the JSON rows.
class ResultTable {
 public:
  explicit ResultTable(const Plan& plan) : plan_(plan) {}

  void Add(int64_t frames, InferencePrecision precision, AttentionBackend backend, bool graph,
           const Timing& t, const Errors& e) {
    const bool fused = model::FusedQkNormRopeEnabled();
    char line[512];
    std::snprintf(line, sizeof(line),
                  "| %lld | %s | %s | %s | %s | %.1f | %.1f | %.1f | %.2f | %.2f | %.2e | %.2e | "
                  "%.2e | %.2e |\n",
                  static_cast<long long>(frames), model::InferencePrecisionName(precision),
                  AttentionBackendName(backend), fused ? "on" : "off", graph ? "yes" : "no",
                  t.median, t.p90,
                  t.median / frames, t.alloc_gib, t.reserved_gib, e.depth, e.depth_conf,
                  e.points, e.pose);
    markdown_ += line;
    GetLogger("bench")->info(
        "frames={} precision={} attention={} fused={} graph={} median_ms={:.1f} p90_ms={:.1f} "
        "peak_alloc_gib={:.2f} depth_rel_err={:.2e} points_rel_err={:.2e} "
        "pose_mean_abs_err={:.2e}",
        frames, model::InferencePrecisionName(precision), AttentionBackendName(backend), fused,
        graph,
        t.median, t.p90, t.alloc_gib, e.depth, e.points, e.pose_mean);
    rows_.push_back({{"frames", frames}, {"size", plan_.size},
                     {"precision", model::InferencePrecisionName(precision)}, {"graph", graph},
                     {"attention", AttentionBackendName(backend)}, {"fused_qk_norm_rope", fused},
                     {"median_ms", t.median},
                     {"p90_ms", t.p90}, {"peak_allocated_gib", t.alloc_gib},
                     {"peak_reserved_gib", t.reserved_gib}, {"iters", plan_.iters},
                     {"depth_rel_err", e.depth}, {"depth_conf_rel_err", e.depth_conf},
                     {"points_rel_err", e.points}, {"pose_max_abs_err", e.pose},
                     {"pose_mean_abs_err", e.pose_mean}});
  }

  // A combination that does not run (e.g. no kernel of this backend for the shape): said, and
  // the table goes on.
  void Failed(int64_t frames, InferencePrecision precision, AttentionBackend backend,
              const std::string& message) {
    markdown_ += "| " + std::to_string(frames) + " | " + model::InferencePrecisionName(precision) +
                 " | " + AttentionBackendName(backend) + " | failed: " + message + " |\n";
    GetLogger("bench")->warn("frames={} precision={} attention={} failed: {}", frames,
                             model::InferencePrecisionName(precision),
                             AttentionBackendName(backend), message);
  }

  std::string Markdown() const {
    return "| frames | precision | attention | fused q/k norm + RoPE | graph | median ms | p90 ms "
           "| ms / frame | peak alloc GiB | peak reserved GiB | depth rel err | conf rel err | "
           "points rel err | pose max err |\n"
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n" +
           markdown_;
  }
  const nlohmann::json& rows() const { return rows_; }

 private:
  const Plan& plan_;
  std::string markdown_;
  nlohmann::json rows_ = nlohmann::json::array();
};

// One frame count at one precision and attention backend: eager, then (--graph, not autocast)
// as a replayed CUDA graph; each row checked against `reference` when the heads run.
Status MeasureFrames(const Plan& plan, const std::shared_ptr<model::Vggt>& vggt,
                     const model::VggtForwardOptions& options, InferencePrecision precision,
                     AttentionBackend backend, const at::Tensor& images,
                     const Reference& reference, ResultTable& table) {
  const int64_t frames = images.size(1);
  auto first = vggt->Forward(images, options);
  if (!first.ok()) {
    table.Failed(frames, precision, backend, first.status().message());
    return OkStatus();
  }
  const Errors eager_err = plan.heads ? Compare(ReferenceOf(*first), reference) : Errors{};
  ASSIGN_OR_RETURN(const Timing t, TimeRuns(plan.warmup, plan.iters, [&]() -> Status {
                     return vggt->Forward(images, options).status();
                   }));
  table.Add(frames, precision, backend, false, t, eager_err);
  if (!plan.graphs || precision == InferencePrecision::kAutocastBf16) return OkStatus();
  CudaResetPeakMemory();
  ASSIGN_OR_RETURN(std::unique_ptr<model::VggtGraph> graph,
                   model::VggtGraph::Capture(vggt, images.sizes().vec(), options));
  ASSIGN_OR_RETURN(const model::VggtOutput replayed, graph->Run(images));
  const Errors graph_err = plan.heads ? Compare(ReferenceOf(replayed), reference) : Errors{};
  ASSIGN_OR_RETURN(const Timing g, TimeRuns(plan.warmup, plan.iters, [&]() -> Status {
                     return graph->Run(images).status();
                   }));
  table.Add(frames, precision, backend, true, g, graph_err);
  return OkStatus();
}

Status RunBenchPredict(const Flags& flags) {
  ASSIGN_OR_RETURN(const Plan plan, PlanOf(flags));
  RETURN_IF_ERROR(SetAttentionBackend(plan.cuda ? AttentionBackend::kAll : AttentionBackend::kMath));
  GetLogger("bench")->info("building {} with random weights", plan.preset);
  ASSIGN_OR_RETURN(std::shared_ptr<model::Vggt> vggt, model::CreateVggt(plan.config, 0));
  vggt->eval();
  const at::Device device = plan.cuda ? at::Device(at::kCUDA) : at::Device(at::kCPU);
  vggt->to(device);
  c10::NoGradGuard no_grad;

  // One seeded input per frame count and its float32 outputs, before any cast.
  std::map<int64_t, at::Tensor> inputs;
  std::map<int64_t, Reference> references;
  at::Generator generator = at::detail::createCPUGenerator(1234);
  for (const int64_t frames : plan.frames) {
    inputs[frames] =
        at::rand({1, frames, 3, plan.size, plan.size}, generator, at::kFloat).to(device);
    ASSIGN_OR_RETURN(const model::VggtOutput out, vggt->Forward(inputs[frames], {}));
    references[frames] = ReferenceOf(out);
  }
  ResultTable table(plan);
  for (const InferencePrecision precision : plan.precisions) {
    model::VggtForwardOptions options;
    RETURN_IF_ERROR(vggt->SetInferencePrecision(precision, &options));
    if (!plan.heads) options.camera = options.depth = options.points = false;
    for (const AttentionBackend backend : plan.backends) {
      // cuDNN and flash attention have no float32 kernels.
      if (precision == InferencePrecision::kFloat32 &&
          (backend == AttentionBackend::kCudnn || backend == AttentionBackend::kFlash)) {
        continue;
      }
      RETURN_IF_ERROR(SetAttentionBackend(backend));
      for (const bool fused : plan.fused) {
        model::SetFusedQkNormRope(fused);
        for (const int64_t frames : plan.frames) {
          RETURN_IF_ERROR(MeasureFrames(plan, vggt, options, precision, backend, inputs[frames],
                                        references[frames], table));
        }
      }
    }
  }
  const std::string device_name = plan.cuda ? CudaDeviceName() : "CPU";
  std::printf("VGGT %s on %s, LibTorch %s, %lldx%lld\n\n%s", plan.preset.c_str(),
              device_name.c_str(), TorchVersionString().c_str(), plan.size, plan.size,
              table.Markdown().c_str());
  if (flags.Has("json")) {
    const nlohmann::json doc = {{"config", plan.preset},
                                {"device", plan.cuda ? CudaDeviceName() : "cpu"},
                                {"torch", TorchVersionString()},
                                {"rows", table.rows()}};
    RETURN_IF_ERROR(WriteFileAtomically(flags.Get("json"), doc.dump(2) + "\n"));
  }
  return OkStatus();
}

}  // namespace

Command BenchPredictCommand() {
  return {"bench-predict",
          "VGGT inference benchmark (random weights): latency, peak GPU memory and error against "
          "float32 per precision and frame count",
          "colon3r bench-predict --config vggt_1b --frames 1,8,32 --device cuda "
          "[--precision autocast,bf16,bf16-heads] [--attention flash_or_efficient,cudnn] "
          "[--fused on|off|on,off] [--graph] [--parts all|aggregator] [--size 518] [--iters 10] [--warmup 3] "
          "[--json FILE]",
          {{"config", "model preset: vggt_1b, small or tiny", false, false, "vggt_1b"},
           {"frames", "comma-separated frame counts", false, false, "1,8,32"},
           {"device", "cuda or cpu", false, false, "cuda"},
           {"precision",
            "comma-separated: f32, autocast (official: bf16 autocast, heads f32), bf16 (bf16 "
            "aggregator weights), bf16-heads (DPT heads bf16 too)",
            false, false, "autocast,bf16,bf16-heads"},
           {"attention",
            "comma-separated SDPA backends (CUDA): auto (chosen per call, the fastest measured), "
            "flash_or_efficient, cudnn, ...",
            false, false, "auto"},
           {"fused",
            "the fused q/k norm + RoPE kernel (CUDA, bf16 / f32 without autocast): on, off or "
            "on,off (both, for the A/B); default: as COLON3R_FUSED_QK_NORM_ROPE says (on)",
            false, false, ""},
           {"parts", "all (every head but track) or aggregator (no head: the split of the time)",
            false, false, "all"},
           {"graph", "also time each non-autocast precision as a replayed CUDA graph", true, false,
            ""},
           {"size", "square frame size in pixels (multiple of 14)", false, false, "518"},
           {"iters", "timed runs per frame count", false, false, "10"},
           {"warmup", "untimed runs first", false, false, "3"},
           {"json", "also write the rows to this JSON file", false, false, ""}},
          &RunBenchPredict};
}

}  // namespace colon3r::cli
