// `colon3r bench-update --config F [--init W | --random-theta0]`: the time of one stage-2 update
// (the mode of the config: teacher prediction, teacher-side reliability, the student step with
// its M_s source and one target microbatch, the gate and the EMA) and the peak GPU memory, as a
// Markdown table per phase (median and p90 over --updates timed updates after --warmup) and
// optionally JSON. The same library calls as `colon3r adapt` (pipeline::Adapt), on the config's
// data and device, without the state files and the log (nothing is written to the run).
// The device is synchronised between phases so that each phase's time is its own. --trace writes
// a Kineto trace of one more update (where the device's time goes; the profiler slows the host).
#include <ATen/ATen.h>
#include <ATen/record_function.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "colon3r/adaptation/run.hpp"
#include "colon3r/adaptation/sampler.hpp"
#include "colon3r/adaptation/student_step.hpp"
#include "colon3r/adaptation/teacher.hpp"
#include "colon3r/core/config.hpp"
#include "colon3r/core/file_util.hpp"
#include "colon3r/core/logging.hpp"
#include "colon3r/idl/colon3r_config.pb.h"
#include "colon3r/model/checkpoint.hpp"
#include "colon3r/model/parameter_groups.hpp"
#include "colon3r/tensor/kineto_trace.hpp"
#include "colon3r/tensor/op_census.hpp"
#include "colon3r/tensor/torch_compat.hpp"
#include "colon3r/training/gate.hpp"
#include "bench_util.hpp"
#include "commands.hpp"

namespace colon3r::cli {
namespace {

using Clock = std::chrono::steady_clock;

double MsSince(Clock::time_point t0) {
  CudaSynchronize();
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

// A random Theta_0 of the config's model preset, written beside the run (the benchmark's times
// do not depend on the weights' values).
Result<std::string> WriteRandomTheta0(const config::Colon3rConfig& config) {
  const std::string preset = config.model().preset().empty() ? "vggt_1b" : config.model().preset();
  ASSIGN_OR_RETURN(const model::VggtConfig model_config, model::VggtConfig::FromPreset(preset));
  const std::filesystem::path dir = std::filesystem::path(config.run().dir()) / "bench";
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) return UnavailableError("bench-update: cannot create " + dir.string() + ": " + ec.message());
  const std::string path = (dir / ("theta0-random-" + preset + ".safetensors")).string();
  if (std::filesystem::exists(path)) return path;
  ASSIGN_OR_RETURN(std::shared_ptr<model::Vggt> vggt, model::CreateVggt(model_config, config.seed()));
  RETURN_IF_ERROR(model::SaveVggtWeights(path, *vggt));
  return path;
}

// Everything one update needs, as colon3r adapt holds it. On the heap and never moved: the
// student trainer keeps a reference to `run`.
struct Bench {
  adaptation::AdaptationRun run;
  data::WindowDataset source, target;
  std::optional<adaptation::WindowSampler> sampler;
  std::unique_ptr<adaptation::StudentTrainer> student;
  adaptation::Teacher teacher;
  adaptation::ModelForward teacher_forward;  // FrozenForward of teacher.model
  std::optional<adaptation::TeacherScorer> scorer;  // ScoreTeacher, graphed as the run says
  std::optional<training::TeacherGate> gate;
  bool overlap = false;  // the teacher beside the source terms (COLON3R_OVERLAP_TEACHER, CUDA)
  int64_t student_bytes = 0, resident_bytes = 0;  // GPU memory after the student, + teacher
};

Result<std::unique_ptr<Bench>> SetUp(const Flags& flags, config::Colon3rConfig& config,
                                     int64_t total) {
  adaptation::AdaptationRunOptions run_options;
  if (flags.Has("init") && flags.GetSwitch("random-theta0")) {
    return InvalidArgumentError("bench-update: --init and --random-theta0 exclude each other");
  }
  if (flags.Has("init")) run_options.init_weights = flags.Get("init");
  if (flags.GetSwitch("random-theta0")) {
    ASSIGN_OR_RETURN(run_options.init_weights, WriteRandomTheta0(config));
  }
  config.mutable_adaptation()->set_updates(std::max<int64_t>(config.adaptation().updates(), total));
  auto b = std::make_unique<Bench>();
  ASSIGN_OR_RETURN(b->run, adaptation::AdaptationRun::FromConfig(config, run_options));
  ASSIGN_OR_RETURN(b->source, adaptation::LoadSourceWindows(b->run));
  ASSIGN_OR_RETURN(b->target, adaptation::LoadTargetWindows(b->run));
  b->sampler.emplace(config.seed(), b->source.size(), b->target.size(),
                     b->run.source_microbatches);
  CudaResetPeakMemory();
  ASSIGN_OR_RETURN(b->student, adaptation::StudentTrainer::Create(b->run));
  CudaSynchronize();
  b->student_bytes = CudaPeakAllocatedBytes();
  ASSIGN_OR_RETURN(b->teacher, adaptation::LoadTeacherWithState(b->run));
  if (b->teacher.model) b->teacher_forward = adaptation::FrozenForward(b->teacher.model, b->run);
  b->scorer.emplace(adaptation::TeacherScorer::ForRun(b->run, "bench"));
  b->gate.emplace(b->run.gate);
  b->overlap = adaptation::OverlapTeacherEnabled() && b->run.device.is_cuda();
  CudaSynchronize();
  b->resident_bytes = CudaPeakAllocatedBytes();
  return b;
}

// The phases of an update, in the order of the tables.
const char* const kPhaseNames[] = {"teacher prediction", "teacher reliability", "student step",
                                   "gate + EMA"};

// The milliseconds of each phase over the timed updates; the operator census of one more update.
struct Phases {
  std::vector<double> predict, score, step, gate, total;
  int64_t step_peak = 0, usable_maps = 0;
  std::vector<OpCounts> census;  // per phase (kPhaseNames), empty until the census update ran
};

// The teacher's side of update k, the target window's prediction and reliability, each phase
// timed on the host into *predict_ms / *score_ms and closed by `phase_done` (the census).
Result<adaptation::ReliabilityMap> TeacherSide(Bench& b, int64_t k,
                                               const adaptation::StudentInputs& in,
                                               double* predict_ms, double* score_ms,
                                               const std::function<void()>& phase_done) {
  const adaptation::AdaptationRun& run = b.run;
  auto t = Clock::now();
  const adaptation::TeacherState& state = b.teacher.state;
  adaptation::TeacherPrediction prediction;
  {
    RECORD_USER_SCOPE("colon3r::teacher_prediction");  // named ranges of a --trace
    ASSIGN_OR_RETURN(prediction,
                     adaptation::PredictTeacher(b.teacher_forward, *in.target, run.device, k,
                                                in.target_index, state.version(),
                                                state.weights_update()));
  }
  *predict_ms = MsSince(t);
  phase_done();
  t = Clock::now();
  RECORD_USER_SCOPE("colon3r::teacher_reliability");
  ASSIGN_OR_RETURN(adaptation::ReliabilityMap map,
                   b.scorer->Score(*in.target, prediction));
  *score_ms = MsSince(t);
  phase_done();
  return map;
}

// The teacher's side of update k launched beside the source terms (TeacherWork, as colon3r adapt
// runs it): the host's launch time into *launch_ms (its device time falls in the student step),
// both teacher phases closed by `phase_done`.
Result<adaptation::TeacherWork> TeacherBeside(Bench& b, int64_t k,
                                              const adaptation::StudentInputs& in,
                                              double* launch_ms,
                                              const std::function<void()>& phase_done) {
  const auto t = Clock::now();
  std::optional<adaptation::TeacherWork> work;
  {
    RECORD_USER_SCOPE("colon3r::teacher_launch");
    ASSIGN_OR_RETURN(work, adaptation::TeacherWork::Launch(
                               b.teacher_forward, *b.scorer, *in.target, b.run.device,
                               adaptation::TeacherStamps(k, in.target_index, b.teacher.state),
                               /*overlap=*/true));
  }
  *launch_ms = std::chrono::duration<double, std::milli>(Clock::now() - t).count();
  phase_done();
  phase_done();
  return std::move(*work);
}

// Update k, each phase timed on the host (a phase's reads wait for its work); `timed` adds it to
// `phases`. With `census`, the operators of each phase are counted instead (OpCensus; its
// callbacks cost time, so that update is not timed).
Status TimeUpdate(Bench& b, int64_t k, bool timed, Phases& phases, bool census = false) {
  const adaptation::AdaptationRun& run = b.run;
  CudaSynchronize();
  std::unique_ptr<OpCensus> counting;
  OpCounts last;
  auto phase_done = [&] {
    if (!counting) return;
    const OpCounts now = counting->counts();
    phases.census.push_back(now - last);
    last = now;
  };
  if (census) counting = std::make_unique<OpCensus>();
  const auto t0 = Clock::now();
  adaptation::StudentInputs in;
  in.update = k;
  in.source_indices = b.sampler->SourceWindows(k);
  for (int64_t i : in.source_indices) in.source.push_back(&b.source.window(i));
  adaptation::ReliabilityMap map;
  double predict = 0, score = 0;
  std::optional<adaptation::TeacherWork> overlapped;
  if (run.traits.target) {
    in.target_index = b.sampler->Target(k);
    in.target = &b.target.window(in.target_index);
  }
  if (run.traits.target && b.overlap) {
    ASSIGN_OR_RETURN(overlapped, TeacherBeside(b, k, in, &predict, phase_done));
    in.reliability_later = [&]() -> Result<const adaptation::ReliabilityMap*> {
      RECORD_USER_SCOPE("colon3r::teacher_join");
      ASSIGN_OR_RETURN(map, overlapped->Map());
      return &map;
    };
  } else if (run.traits.target) {
    ASSIGN_OR_RETURN(map, TeacherSide(b, k, in, &predict, &score, phase_done));
    in.reliability = &map;
  } else {
    phase_done();
    phase_done();
  }
  CudaResetPeakMemory();
  auto t = Clock::now();
  ASSIGN_OR_RETURN(const adaptation::GateStats stats, b.student->Step(in));
  const double step = MsSince(t);
  phase_done();
  phases.step_peak = std::max(phases.step_peak, CudaPeakAllocatedBytes());  // warm-up too
  t = Clock::now();
  if (run.traits.target) {
    RECORD_USER_SCOPE("colon3r::gate_ema");
    const training::GateDecision decision = b.gate->Decide(k, stats.s_k, stats.delta_scale);
    RETURN_IF_ERROR(b.teacher.state.Apply(decision, b.student->trainable()));
  }
  const double gate_time = MsSince(t);
  phase_done();
  const double all = MsSince(t0);
  GetLogger("bench")->info("update={} total_ms={:.1f} step_ms={:.1f} loss={:.5f}", k, all, step,
                           stats.loss);
  if (!timed) return OkStatus();
  phases.predict.push_back(predict);
  phases.score.push_back(score);
  phases.step.push_back(step);
  phases.gate.push_back(gate_time);
  phases.total.push_back(all);
  if (map.usable) ++phases.usable_maps;
  return OkStatus();
}

// The operator census of the extra update: a table on stdout, "census" and the host cost of one
// eager op in `j`.
void ReportCensus(const adaptation::AdaptationRun& run, const std::vector<OpCounts>& census,
                  nlohmann::json& j) {
  // Eager LibTorch pays a host cost per operator: ops x the cost of one small op on this host
  // is the floor of the host's time (the device's is the bytes over its bandwidth).
  const double op_us = run.device.is_cuda() ? EagerOpHostMicros() : -1.0;
  char cost[32] = "n/a (CPU)";
  if (op_us > 0) std::snprintf(cost, sizeof(cost), "%.1f us", op_us);
  std::printf("\noperator census of one more update (OpCensus; one small eager CUDA op costs "
              "%s on this host; host syncs: reads, blocking uploads, size reads):\n\n"
              "| phase | ATen ops | host syncs | autograd nodes | "
              "input MB | host floor ms |\n|---|---|---|---|---|---|\n",
              cost);
  for (size_t i = 0; i < 4; ++i) {
    const OpCounts& c = census[i];
    const std::string floor =
        op_us > 0 ? std::to_string(static_cast<int64_t>(c.top_level * op_us / 1000.0 + 0.5))
                  : "-";
    std::printf("| %s | %lld | %lld | %lld | %.1f | %s |\n", kPhaseNames[i],
                static_cast<long long>(c.top_level), static_cast<long long>(c.syncs),
                static_cast<long long>(c.backward_nodes), c.input_bytes / 1e6, floor.c_str());
    nlohmann::json& e = j["census"][kPhaseNames[i]];
    e = {{"ops", c.top_level}, {"ops_nested", c.all}, {"host_syncs", c.syncs},
         {"autograd_nodes", c.backward_nodes}, {"input_mb", c.input_bytes / 1e6}};
    for (const auto& [name, count] : c.Top(12)) e["top"][name] = count;
    for (const auto& [name, count] : c.syncs_by_name) e["syncs_by_operator"][name] = count;
  }
  for (size_t i = 0; i < 4; ++i) {
    if (census[i].syncs_by_name.empty()) continue;
    std::printf("\n%s's host syncs by operator:", kPhaseNames[i]);
    for (const auto& [name, count] : census[i].syncs_by_name) {
      std::printf(" %s %lld,", name.c_str(), static_cast<long long>(count));
    }
  }
  std::printf("\nthe student step's operators (autograd nodes) by named range:");
  for (const auto& [range, count] : census[2].ops_by_range) {
    const auto nodes = census[2].nodes_by_range.find(range);
    std::printf(" %s %lld (%lld),", range.c_str(), static_cast<long long>(count),
                static_cast<long long>(nodes == census[2].nodes_by_range.end() ? 0
                                                                               : nodes->second));
    j["census"][kPhaseNames[2]]["ops_by_range"][range] = count;
  }
  std::printf("\nthe student step's most frequent operators:");
  for (const auto& [name, count] : census[2].Top(8)) {
    std::printf(" %s %lld,", name.c_str(), static_cast<long long>(count));
  }
  std::printf("\n");
  j["eager_op_host_us"] = op_us;
}

// The table on stdout and, with --json, the same numbers in a file.
Status Report(const Flags& flags, const config::Colon3rConfig& config, const Bench& b,
              const Phases& phases, long long updates, long long warmup, double seconds) {
  const adaptation::AdaptationRun& run = b.run;
  const double gib = 1024.0 * 1024.0 * 1024.0;
  const double median_total = Percentile(phases.total, 0.5);
  const double rate = median_total > 0 ? 1000.0 / median_total : 0.0;
  std::printf("bench-update: %s, mode %s, %s on %s, %d px, M_s %lld + %s target, %lld timed "
              "updates after %lld warm-up (%.1f s)\n\n",
              config.model().preset().empty() ? run.init.c_str() : config.model().preset().c_str(),
              run.name.c_str(), run.device.str().c_str(),
              run.device.is_cuda() ? CudaDeviceName().c_str() : "CPU", run.image_size,
              static_cast<long long>(run.source_microbatches), run.traits.target ? "1" : "no",
              updates, warmup, seconds);
  const int64_t reliability_graphs = b.scorer ? b.scorer->graphs() : 0;
  std::printf("run.precision %s, activation checkpointing %s, batched source %s, "
              "CUDA graphs %s (teacher reliability: %lld graph%s), cuDNN benchmark %s\n\n",
              config.run().precision().c_str(),
              config.run().activation_checkpointing() ? "on" : "off",
              run.batch_source ? "on" : "off", run.cuda_graphs ? "on" : "off",
              static_cast<long long>(reliability_graphs), reliability_graphs == 1 ? "" : "s",
              CudnnBenchmarkEnabled() ? "on" : "off");
  if (b.overlap) {
    std::printf("teacher overlapped with the source terms (COLON3R_OVERLAP_TEACHER): its row is "
                "the host's launch of prediction + reliability, its device time is inside the "
                "student step\n\n");
  }
  std::printf("| phase | median ms | p90 ms |\n|---|---|---|\n");
  nlohmann::json j{{"mode", run.name},
                   {"device", run.device.is_cuda() ? CudaDeviceName() : "cpu"},
                   {"image_size", run.image_size},
                   {"source_microbatches", run.source_microbatches},
                   {"updates", updates},
                   {"warmup", warmup},
                   {"torch", TorchVersionString()},
                   {"precision", config.run().precision()},
                   {"activation_checkpointing", config.run().activation_checkpointing()},
                   {"batch_source_microbatches", run.batch_source},
                   {"cuda_graph_training", run.cuda_graphs},
                   {"reliability_graphs", reliability_graphs},
                   {"cudnn_benchmark", CudnnBenchmarkEnabled()},
                   {"overlap_teacher", b.overlap}};
  const std::vector<std::pair<std::string, const std::vector<double>*>> rows = {
      {"teacher prediction", &phases.predict}, {"teacher reliability", &phases.score},
      {"student step", &phases.step}, {"gate + EMA", &phases.gate}, {"update", &phases.total}};
  for (const auto& [name, v] : rows) {
    const double median = Percentile(*v, 0.5), p90 = Percentile(*v, 0.9);
    std::printf("| %s | %.1f | %.1f |\n", name.c_str(), median, p90);
    j["phases"][name] = {{"median_ms", median}, {"p90_ms", p90}};
  }
  const int64_t teacher_bytes = b.resident_bytes - b.student_bytes;
  std::printf("\n%.2f updates/s; peak GPU memory: student resident %.2f GiB, student + teacher "
              "resident %.2f GiB, during the student step %.2f GiB (teacher's own share on a "
              "second card: %.2f GiB)\n",
              rate, b.student_bytes / gib, b.resident_bytes / gib, phases.step_peak / gib,
              teacher_bytes / gib);
  if (run.traits.target) {
    std::printf("target terms on %lld of %lld timed updates (the others' teacher output was not "
                "usable: the step then skips them and is faster)\n",
                static_cast<long long>(phases.usable_maps), updates);
  }
  if (phases.census.size() == 4) ReportCensus(run, phases.census, j);
  j["usable_teacher_maps"] = phases.usable_maps;
  j["updates_per_s"] = rate;
  j["student_resident_gib"] = b.student_bytes / gib;
  j["resident_gib"] = b.resident_bytes / gib;
  j["student_step_peak_gib"] = phases.step_peak / gib;
  j["student_card_peak_gib"] = (phases.step_peak - teacher_bytes) / gib;
  if (flags.Has("json")) RETURN_IF_ERROR(WriteFileAtomically(flags.Get("json"), j.dump(2) + "\n"));
  return OkStatus();
}

Status RunBenchUpdate(const Flags& flags) {
  config::Colon3rConfig config;
  RETURN_IF_ERROR(LoadConfig(flags.Get("config"), &config));
  if (flags.Has("mode")) config.mutable_adaptation()->set_mode(flags.Get("mode"));
  RETURN_IF_ERROR(InitLogging(config.logging().level()));
  ASSIGN_OR_RETURN(const long long updates, flags.GetIntAtLeast("updates", 1));
  ASSIGN_OR_RETURN(const long long warmup, flags.GetIntAtLeast("warmup", 0));
  const int64_t total = warmup + updates;
  // One more update after the timed ones, for the operator census; one more for --trace.
  const bool trace = !flags.Get("trace").empty();
  ASSIGN_OR_RETURN(std::unique_ptr<Bench> bench, SetUp(flags, config, total + (trace ? 2 : 1)));
  const adaptation::AdaptationRun& run = bench->run;
  GetLogger("bench")->info(
      "bench-update mode={} init={} device={} source_windows={} target_windows={} M_s={} "
      "updates={} warmup={}",
      run.name, run.init, run.device.str(), bench->source.size(), bench->target.size(),
      run.source_microbatches, updates, warmup);
  Phases phases;
  const auto t_all = Clock::now();
  for (int64_t k = 1; k <= total; ++k) RETURN_IF_ERROR(TimeUpdate(*bench, k, k > warmup, phases));
  const double seconds = std::chrono::duration<double>(Clock::now() - t_all).count();
  RETURN_IF_ERROR(TimeUpdate(*bench, total + 1, /*timed=*/false, phases, /*census=*/true));
  if (trace) {
    RETURN_IF_ERROR(KinetoTrace([&] { return TimeUpdate(*bench, total + 2, false, phases); }, 1,
                                flags.Get("trace")));
    GetLogger("bench")->info("trace of update {} -> {}", total + 2, flags.Get("trace"));
  }
  return Report(flags, config, *bench, phases, updates, warmup, seconds);
}

}  // namespace

Command BenchUpdateCommand() {
  return {"bench-update",
          "stage-2 update benchmark: time per phase (teacher, reliability, student step, gate) "
          "and peak GPU memory, on the config's data and device",
          "colon3r bench-update --config F [--init W | --random-theta0] [--mode M] "
          "[--updates 10] [--warmup 2] [--json FILE] [--trace FILE]",
          {{"config", "pipeline configuration (.pbtxt), as for colon3r adapt", false, true, ""},
           {"init", "Theta_0 weights (default: <run>/checkpoints/theta0.safetensors)", false,
            false, ""},
           {"random-theta0",
            "Theta_0 with random weights of model.preset, written to <run>/bench/", true, false,
            ""},
           {"mode", "override adaptation.mode", false, false, ""},
           {"updates", "timed updates", false, false, "10"},
           {"warmup", "untimed updates first", false, false, "2"},
           {"json", "also write the table to this JSON file", false, false, ""},
           {"trace",
            "a Kineto trace (Chrome JSON, tools/gpu/trace_summary.py) of one more update, after "
            "the census",
            false, false, ""}},
          &RunBenchUpdate};
}

}  // namespace colon3r::cli
