// `colon3r bench-update --config F [--init W | --random-theta0]`: the time of one stage-2 update
// (the mode of the config: teacher prediction, teacher-side reliability, the student step with
// its M_s source and one target microbatch, the gate and the EMA) and the peak GPU memory, as a
// Markdown table per phase (median and p90 over --updates timed updates after --warmup) and
// optionally JSON. The same library calls as `colon3r adapt` (pipeline::Adapt), on the config's
// data and device, without the state files and the log (nothing is written to the run).
// The device is synchronised between phases so that each phase's time is its own.
#include <ATen/ATen.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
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
#include "colon3r/tensor/torch_compat.hpp"
#include "colon3r/training/gate.hpp"
#include "commands.hpp"

namespace colon3r::cli {
namespace {

using Clock = std::chrono::steady_clock;

double Percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const double pos = q * (v.size() - 1);
  const size_t lo = static_cast<size_t>(pos);
  const size_t hi = std::min(lo + 1, v.size() - 1);
  return v[lo] + (pos - lo) * (v[hi] - v[lo]);
}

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

Status RunBenchUpdate(const Flags& flags) {
  config::Colon3rConfig config;
  RETURN_IF_ERROR(LoadConfig(flags.Get("config"), &config));
  if (flags.Has("mode")) config.mutable_adaptation()->set_mode(flags.Get("mode"));
  RETURN_IF_ERROR(InitLogging(config.logging().level()));
  auto log = GetLogger("bench");
  ASSIGN_OR_RETURN(const long long updates, flags.GetIntAtLeast("updates", 1));
  ASSIGN_OR_RETURN(const long long warmup, flags.GetIntAtLeast("warmup", 0));

  adaptation::AdaptationRunOptions run_options;
  if (flags.Has("init") && flags.GetSwitch("random-theta0")) {
    return InvalidArgumentError("bench-update: --init and --random-theta0 exclude each other");
  }
  if (flags.Has("init")) run_options.init_weights = flags.Get("init");
  if (flags.GetSwitch("random-theta0")) {
    ASSIGN_OR_RETURN(run_options.init_weights, WriteRandomTheta0(config));
  }
  const long long total = warmup + updates;
  config.mutable_adaptation()->set_updates(std::max<int64_t>(config.adaptation().updates(), total));
  ASSIGN_OR_RETURN(const adaptation::AdaptationRun run,
                   adaptation::AdaptationRun::FromConfig(config, run_options));
  ASSIGN_OR_RETURN(const data::WindowDataset source, adaptation::LoadSourceWindows(run));
  ASSIGN_OR_RETURN(const data::WindowDataset target, adaptation::LoadTargetWindows(run));
  const adaptation::WindowSampler sampler(config.seed(), source.size(), target.size(),
                                          run.source_microbatches);
  CudaResetPeakMemory();
  ASSIGN_OR_RETURN(std::unique_ptr<adaptation::StudentTrainer> student,
                   adaptation::StudentTrainer::Create(run));
  CudaSynchronize();
  const int64_t student_bytes = CudaPeakAllocatedBytes();
  std::shared_ptr<model::Vggt> teacher_model;
  adaptation::TeacherState teacher;
  if (run.traits.target) {
    ASSIGN_OR_RETURN(teacher_model, adaptation::LoadTeacher(run));
    teacher = adaptation::TeacherState(model::NamedTrainableParameters(*teacher_model),
                                       run.gate.ema_momentum);
  }
  training::TeacherGate gate(run.gate);
  CudaSynchronize();
  const int64_t resident_bytes = CudaPeakAllocatedBytes();
  log->info("bench-update mode={} init={} device={} source_windows={} target_windows={} M_s={} "
            "updates={} warmup={}",
            run.name, run.init, run.device.str(), source.size(), target.size(),
            run.source_microbatches, updates, warmup);

  std::vector<double> predict_ms, score_ms, step_ms, gate_ms, total_ms;
  int64_t step_peak = 0, usable_maps = 0;
  const auto t_all = Clock::now();
  for (int64_t k = 1; k <= total; ++k) {
    const bool timed = k > warmup;
    CudaSynchronize();
    const auto t0 = Clock::now();
    adaptation::StudentInputs in;
    in.update = k;
    in.source_indices = sampler.SourceWindows(k);
    for (int64_t i : in.source_indices) in.source.push_back(&source.window(i));
    adaptation::ReliabilityMap map;
    double predict = 0, score = 0;
    if (run.traits.target) {
      in.target_index = sampler.Target(k);
      in.target = &target.window(in.target_index);
      auto t = Clock::now();
      ASSIGN_OR_RETURN(const adaptation::TeacherPrediction prediction,
                       adaptation::PredictTeacher(*teacher_model, *in.target, run.device, k,
                                                  in.target_index, teacher.version(),
                                                  teacher.weights_update(), run.forward));
      predict = MsSince(t);
      t = Clock::now();
      ASSIGN_OR_RETURN(map, adaptation::ScoreTeacher(*in.target, prediction, run.target_camera,
                                                     run.reliability, run.device));
      score = MsSince(t);
      if (timed && map.usable) ++usable_maps;
      in.reliability = &map;
    }
    CudaResetPeakMemory();
    auto t = Clock::now();
    ASSIGN_OR_RETURN(const adaptation::GateStats stats, student->Step(in));
    const double step = MsSince(t);
    step_peak = std::max(step_peak, CudaPeakAllocatedBytes());
    t = Clock::now();
    if (run.traits.target) {
      const training::GateDecision decision = gate.Decide(k, stats.s_k, stats.delta_scale);
      RETURN_IF_ERROR(teacher.Apply(decision, student->trainable()));
    }
    const double gate_time = MsSince(t);
    const double all = MsSince(t0);
    if (timed) {
      predict_ms.push_back(predict);
      score_ms.push_back(score);
      step_ms.push_back(step);
      gate_ms.push_back(gate_time);
      total_ms.push_back(all);
    }
    log->info("update={}/{} total_ms={:.1f} step_ms={:.1f} loss={:.5f}", k, total, all, step,
              stats.loss);
  }
  const double seconds = std::chrono::duration<double>(Clock::now() - t_all).count();
  const double gib = 1024.0 * 1024.0 * 1024.0;
  const double median_total = Percentile(total_ms, 0.5);
  std::printf("bench-update: %s, mode %s, %s on %s, %d px, M_s %lld + %s target, %lld timed "
              "updates after %lld warm-up (%.1f s)\n\n",
              config.model().preset().empty() ? run.init.c_str() : config.model().preset().c_str(),
              run.name.c_str(), run.device.str().c_str(),
              run.device.is_cuda() ? CudaDeviceName().c_str() : "CPU", run.image_size,
              static_cast<long long>(run.source_microbatches), run.traits.target ? "1" : "no",
              updates, warmup, seconds);
  std::printf("| phase | median ms | p90 ms |\n|---|---|---|\n");
  nlohmann::json j{{"mode", run.name},
                   {"device", run.device.is_cuda() ? CudaDeviceName() : "cpu"},
                   {"image_size", run.image_size},
                   {"source_microbatches", run.source_microbatches},
                   {"updates", updates},
                   {"warmup", warmup},
                   {"torch", TorchVersionString()}};
  const std::vector<std::pair<std::string, std::vector<double>*>> rows = {
      {"teacher prediction", &predict_ms}, {"teacher reliability", &score_ms},
      {"student step", &step_ms}, {"gate + EMA", &gate_ms}, {"update", &total_ms}};
  for (const auto& [name, v] : rows) {
    const double median = Percentile(*v, 0.5), p90 = Percentile(*v, 0.9);
    std::printf("| %s | %.1f | %.1f |\n", name.c_str(), median, p90);
    j["phases"][name] = {{"median_ms", median}, {"p90_ms", p90}};
  }
  std::printf("\n%.2f updates/s; peak GPU memory: student resident %.2f GiB, student + teacher "
              "resident %.2f GiB, during the student step %.2f GiB (teacher's own share on a "
              "second card: %.2f GiB)\n",
              median_total > 0 ? 1000.0 / median_total : 0.0, student_bytes / gib,
              resident_bytes / gib, step_peak / gib, (resident_bytes - student_bytes) / gib);
  if (run.traits.target) {
    std::printf("target terms on %lld of %lld timed updates (the others' teacher output was not "
                "usable: the step then skips them and is faster)\n",
                static_cast<long long>(usable_maps), updates);
  }
  j["usable_teacher_maps"] = usable_maps;
  j["updates_per_s"] = median_total > 0 ? 1000.0 / median_total : 0.0;
  j["student_resident_gib"] = student_bytes / gib;
  j["resident_gib"] = resident_bytes / gib;
  j["student_step_peak_gib"] = step_peak / gib;
  j["student_card_peak_gib"] = (step_peak - (resident_bytes - student_bytes)) / gib;
  if (flags.Has("json")) RETURN_IF_ERROR(WriteFileAtomically(flags.Get("json"), j.dump(2) + "\n"));
  return OkStatus();
}

}  // namespace

Command BenchUpdateCommand() {
  return {"bench-update",
          "stage-2 update benchmark: time per phase (teacher, reliability, student step, gate) "
          "and peak GPU memory, on the config's data and device",
          "colon3r bench-update --config F [--init W | --random-theta0] [--mode M] "
          "[--updates 10] [--warmup 2] [--json FILE]",
          {{"config", "pipeline configuration (.pbtxt), as for colon3r adapt", false, true, ""},
           {"init", "Theta_0 weights (default: <run>/checkpoints/theta0.safetensors)", false,
            false, ""},
           {"random-theta0",
            "Theta_0 with random weights of model.preset, written to <run>/bench/", true, false,
            ""},
           {"mode", "override adaptation.mode", false, false, ""},
           {"updates", "timed updates", false, false, "10"},
           {"warmup", "untimed updates first", false, false, "2"},
           {"json", "also write the table to this JSON file", false, false, ""}},
          &RunBenchUpdate};
}

}  // namespace colon3r::cli
