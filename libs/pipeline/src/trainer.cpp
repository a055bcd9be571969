#include "colon3r/pipeline/trainer.hpp"

#include <ATen/ATen.h>
#include <ATen/Parallel.h>
#include <c10/core/GradMode.h>
#include <c10/util/Exception.h>
#include <nlohmann/json.hpp>

#include <filesystem>
#include <map>
#include <memory>
#include <optional>

#include "colon3r/adaptation/checkpointer.hpp"
#include "colon3r/adaptation/data_parallel.hpp"
#include "colon3r/adaptation/run.hpp"
#include "colon3r/adaptation/sampler.hpp"
#include "colon3r/adaptation/student_step.hpp"
#include "colon3r/adaptation/teacher.hpp"
#include "colon3r/adaptation/trainer_state.hpp"
#include "colon3r/adaptation/update_log.hpp"
#include "colon3r/core/logging.hpp"
#include "colon3r/data/window_dataset.hpp"
#include "colon3r/idl/colon3r_config.pb.h"
#include "colon3r/model/checkpoint.hpp"
#include "colon3r/model/lora.hpp"
#include "colon3r/model/parameter_groups.hpp"
#include "colon3r/training/adamw.hpp"
#include "colon3r/training/gate.hpp"
#include "colon3r/training/schedules.hpp"

namespace colon3r::pipeline {
namespace fs = std::filesystem;
using adaptation::AdaptationRun;
using adaptation::Item;
using adaptation::RunLog;
using adaptation::StateCheckpointer;
using model::NamedTensors;
using model::Vggt;

namespace {

// ---------- configuration ----------

struct Setup {
  model::VggtConfig model_config;
  int image_size = 0;
  at::Device device = at::kCPU;
  fs::path run_dir, checkpoints, logs;
};

Result<Setup> MakeSetup(const config::Colon3rConfig& config) {
  Setup s;
  const std::string& weights = config.model().weights();
  if (!weights.empty()) {
    ASSIGN_OR_RETURN(s.model_config, adaptation::ModelConfigOfWeights(weights));
  } else {
    ASSIGN_OR_RETURN(s.model_config, model::VggtConfig::FromPreset(config.model().preset()));
  }
  s.image_size = adaptation::ImageSizeOf(config, s.model_config);
  ASSIGN_OR_RETURN(s.device, adaptation::ParseDevice(config.run().device(), "run.device"));
  if (config.run().threads() > 0) at::set_num_threads(config.run().threads());
  s.run_dir = config.run().dir();
  s.checkpoints = s.run_dir / "checkpoints";
  s.logs = s.run_dir / "logs";
  std::error_code ec;
  fs::create_directories(s.checkpoints, ec);
  fs::create_directories(s.logs, ec);
  if (ec) return IoError("cannot create run directory '" + s.run_dir.string() + "': " + ec.message());
  return s;
}

Result<std::shared_ptr<Vggt>> LoadOrCreate(const std::string& weights,
                                           const model::VggtConfig& config, uint64_t seed) {
  if (!weights.empty()) return model::LoadVggt(weights, at::kFloat, config);
  return model::CreateVggt(config, seed);
}

// The optimiser settings of a stage: `specific` fields where set, else `general`.
config::OptimizerConfig Merge(const config::OptimizerConfig& general,
                              const config::OptimizerConfig& specific) {
  config::OptimizerConfig out = general;
  out.MergeFrom(specific);
  return out;
}

NamedTensors AllParameters(const Vggt& m) {
  NamedTensors out;
  for (const auto& item : m.named_parameters(/*recurse=*/true)) out.emplace_back(item.key(), item.value());
  return out;
}

}  // namespace

std::string AdaptationRunName(const std::string& mode) {
  auto m = adaptation::ParseAdaptationMode(mode);
  return m.ok() ? adaptation::AdaptationModeName(*m) : mode;
}

// ====================================================================== stage 1

Result<TrainResult> TrainSource(const config::Colon3rConfig& config, const TrainOptions& options) {
  auto log = GetLogger("train");
  ASSIGN_OR_RETURN(Setup setup, MakeSetup(config));
  const std::string name = "theta0";
  const int64_t total = config.source().updates();
  if (total < 1) return InvalidArgumentError("source.updates = " + std::to_string(total) + ": must be >= 1");
  const config::OptimizerConfig opt = Merge(config.optimizer(), config.source().optimizer());
  const bool from_scratch = config.model().weights().empty();
  const bool train_aggregator =
      config.source().has_train_aggregator() ? config.source().train_aggregator() : from_scratch;

  ASSIGN_OR_RETURN(data::WindowDataset source,
                   adaptation::LoadDatasets(config.data().source(), "data.source",
                                            config.window().frames(), setup.image_size,
                                            static_cast<int>(setup.model_config.patch_size)));
  RETURN_IF_ERROR(adaptation::CheckLabeled(source, "data.source"));

  ASSIGN_OR_RETURN(std::shared_ptr<Vggt> student,
                   LoadOrCreate(config.model().weights(), setup.model_config, config.seed()));
  if (!train_aggregator) {
    RETURN_IF_ERROR(
        model::ApplyLora(*student, adaptation::LoraOf(config, setup.model_config), config.seed()));
  }
  model::FreezeOptions freeze{train_aggregator};
  RETURN_IF_ERROR(model::FreezeForAdaptation(*student, freeze));
  student->to(setup.device);
  student->train();
  const NamedTensors trainable = model::NamedTrainableParameters(*student, freeze);
  const std::vector<at::Tensor> trainable_list = model::TrainableParameters(*student, freeze);
  training::AdamW adam(trainable, adaptation::AdamOf(opt));
  RETURN_IF_ERROR(adaptation::AdamOf(opt).Validate());

  TrainResult result;
  result.name = name;
  result.state_path = (setup.checkpoints / (name + ".state.safetensors")).string();
  result.log_path = (setup.logs / (name + ".jsonl")).string();
  const StateCheckpointer checkpointer(result.state_path,
                                       adaptation::ConfigFingerprint(config, name));
  int64_t first = 0;
  if (options.resume) {
    ASSIGN_OR_RETURN(std::optional<adaptation::StateFile> state, checkpointer.Read());
    if (state) {
      RETURN_IF_ERROR(adaptation::RestoreTensors(AllParameters(*student), state->tensors,
                                                 "student.", result.state_path));
      RETURN_IF_ERROR(adam.LoadState(adaptation::WithPrefix(state->tensors, "adam.")));
      first = state->update;
      log->info("resume state={} update={}", result.state_path, first);
    }
  }
  result.resumed_from = first;
  result.updates_done = first;  // a finished run started again does no update
  ASSIGN_OR_RETURN(RunLog run_log, RunLog::Open(result.log_path, first));
  log->info("train-source windows={} params={} trainable={} from_scratch={} updates={} "
            "peak_lr={} size={} device={}",
            source.size(), AllParameters(*student).size(), trainable.size(), from_scratch, total,
            opt.peak_lr(), setup.image_size, config.run().device());

  ASSIGN_OR_RETURN(const model::VggtForwardOptions forward,
                   adaptation::TrainingForwardOptions(config, setup.device));
  adaptation::Progress progress("train-source", first, total);
  const int64_t every = std::max(1, config.run().checkpoint_every());
  for (int64_t k = first + 1; k <= total; ++k) {
    const int64_t index = adaptation::SampleIndex(config.seed(), adaptation::SampleStream::kSource,
                                                  k, 0, source.size());
    const double lr = training::LearningRate(k, total, opt.peak_lr(), opt.warmup_updates());
    adam.ZeroGrad();
    ASSIGN_OR_RETURN(auto losses, adaptation::SourceLoss(*student, source.window(index),
                                                         setup.device,
                                                         config.source().normalize_scale(),
                                                         forward));
    const at::Tensor objective = losses.at("objective");
    RETURN_IF_ERROR(model::AccumulateGradients(objective, trainable_list));
    adam.Step(lr);
    nlohmann::json j = {{"stage", "train-source"}, {"update", k}, {"window", index}, {"lr", lr}};
    for (const auto& [key, t] : losses) j[key] = Item(t);
    RETURN_IF_ERROR(run_log.Write(j));
    result.final_loss = Item(objective);
    progress.Update(k, fmt::format("loss {:.4f}", result.final_loss));
    const bool stop = options.stop_after > 0 && k >= options.stop_after;
    if (k % every == 0 || k == total || stop) {
      std::vector<std::pair<std::string, at::Tensor>> tensors;
      for (const auto& [key, t] : AllParameters(*student)) tensors.emplace_back("student." + key, t.detach());
      for (const auto& [key, t] : adam.StateTensors()) tensors.emplace_back("adam." + key, t);
      RETURN_IF_ERROR(checkpointer.Write(k, tensors));
    }
    result.updates_done = k;
    if (stop && k < total) {
      log->info("stopped after update {} (state {})", k, result.state_path);
      result.seconds = progress.Elapsed();
      return result;
    }
  }
  result.weights_path = (setup.checkpoints / (name + ".safetensors")).string();
  model::MergeLora(*student);
  RETURN_IF_ERROR(model::SaveVggtWeights(result.weights_path, *student, at::kFloat,
                                         {{"stage", "source"}, {"updates", std::to_string(total)}}));
  result.seconds = progress.Elapsed();
  log->info("theta0 weights={} updates={} final_loss={:.5f} seconds={:.1f}", result.weights_path,
            total, result.final_loss, result.seconds);
  return result;
}

// ====================================================================== stage 2

Result<TrainResult> Adapt(const config::Colon3rConfig& config, const TrainOptions& options) {
  auto log = GetLogger("adapt");
  adaptation::AdaptationRunOptions run_options;
  run_options.init_weights = options.init_weights;
  ASSIGN_OR_RETURN(const AdaptationRun run, AdaptationRun::FromConfig(config, run_options));
  ASSIGN_OR_RETURN(const data::WindowDataset source, adaptation::LoadSourceWindows(run));
  ASSIGN_OR_RETURN(const data::WindowDataset target, adaptation::LoadTargetWindows(run));
  const adaptation::WindowSampler sampler(config.seed(), source.size(), target.size(),
                                          run.source_microbatches);

  ASSIGN_OR_RETURN(std::unique_ptr<adaptation::StudentTrainer> student,
                   adaptation::StudentTrainer::Create(run));
  // Data-parallel ranks (pipeline.data_parallel): rank 0 is the run (teacher, gate, logs, state,
  // weights); the others only add their microbatches' gradients.
  const auto& dp_config = config.pipeline().data_parallel();
  std::unique_ptr<adaptation::DataParallel> dp;
  if (dp_config.ranks() > 1 || options.rank != 0) {
    adaptation::DataParallelOptions dpo;
    dpo.store = dp_config.store();
    dpo.rank = options.rank;
    dpo.ranks = dp_config.ranks();
    dpo.timeout_s = dp_config.timeout_s();
    log->info("data_parallel rank={} ranks={} store={} (waiting for every rank)", dpo.rank,
              dpo.ranks, dpo.store);
    ASSIGN_OR_RETURN(dp, adaptation::DataParallel::Connect(dpo));
    student->SetDataParallel(dp.get());
  }
  const bool lead = dp == nullptr || dp->rank() == 0;  // writes and gates
  // The teacher: Theta_0 with the student's fresh adapters; its trainable tensors are the
  // TeacherState the gate's decisions move.
  ASSIGN_OR_RETURN(adaptation::Teacher loaded_teacher, adaptation::LoadTeacherWithState(run));
  const std::shared_ptr<Vggt> teacher_model = loaded_teacher.model;
  const adaptation::ModelForward teacher_forward =
      teacher_model ? adaptation::FrozenForward(teacher_model, run) : adaptation::ModelForward();
  adaptation::TeacherScorer scorer = adaptation::TeacherScorer::ForRun(run, "adapt");
  adaptation::TeacherState& teacher = loaded_teacher.state;
  training::TeacherGate gate(run.gate);

  TrainResult result;
  result.name = run.name;
  result.state_path = run.state_path;
  result.log_path = run.log_path;
  ASSIGN_OR_RETURN(adaptation::AdaptationState state, adaptation::OpenAdaptationState(run, options.resume));
  const int64_t first = state.update;
  if (first > 0) {
    RETURN_IF_ERROR(student->Restore(state.tensors, run.state_path));
    if (run.traits.target) {
      RETURN_IF_ERROR(adaptation::RestoreTensors(teacher.tensors(), state.tensors, "teacher.",
                                                 run.state_path));
      RETURN_IF_ERROR(gate.Restore(state.gate));
      teacher.Restore(first, state.gate.teacher_version, state.teacher_weights_update);
    }
    log->info("resume state={} update={}", run.state_path, first);
  }
  state.tensors.clear();
  result.resumed_from = first;
  result.updates_done = first;  // a finished run started again does no update
  std::optional<RunLog> run_log;
  if (lead) {
    ASSIGN_OR_RETURN(RunLog opened, RunLog::Open(run.log_path, first));
    run_log.emplace(std::move(opened));
  }
  log->info("adapt mode={} init={} source_windows={} target_windows={} updates={} M_s={} K_h={} "
            "peak_lr={} lora_rank={} lora_blocks={} target_camera={} device={}",
            run.name, run.init, source.size(), target.size(), run.updates,
            run.source_microbatches, run.gate.hold_updates, config.optimizer().peak_lr(),
            run.lora.rank, run.lora.last_global_blocks, TargetCameraName(run.target_camera),
            run.device.str());

  adaptation::Progress progress("adapt[" + run.name + "]", first, run.updates);
  const int64_t every = std::max(1, config.run().checkpoint_every());
  for (int64_t k = first + 1; k <= run.updates; ++k) {
    adaptation::StudentInputs in;
    in.update = k;
    in.source_indices = sampler.SourceWindows(k);
    for (int64_t i : in.source_indices) in.source.push_back(&source.window(i));
    adaptation::ReliabilityMap map;
    std::optional<adaptation::TeacherWork> teacher_work;
    if (run.traits.target && lead) {
      in.target_index = sampler.Target(k);
      in.target = &target.window(in.target_index);
      // The teacher of update k, beside the student's source terms where it overlaps.
      ASSIGN_OR_RETURN(teacher_work,
                       adaptation::TeacherWork::Launch(
                           teacher_forward, scorer, *in.target, run.device,
                           adaptation::TeacherStamps(k, in.target_index, teacher),
                           adaptation::OverlapTeacherEnabled()));
      in.reliability_later = [&]() -> Result<const adaptation::ReliabilityMap*> {
        ASSIGN_OR_RETURN(map, teacher_work->Map());
        return &map;
      };
    }
    ASSIGN_OR_RETURN(const adaptation::GateStats stats, student->Step(in));
    std::optional<training::GateDecision> decision;
    if (run.traits.target && lead) {
      decision = gate.Decide(k, stats.s_k, stats.delta_scale);
      RETURN_IF_ERROR(teacher.Apply(*decision, student->trainable()));
    }
    if (run_log) RETURN_IF_ERROR(run_log->Write(adaptation::UpdateLogLine(run.name, stats, decision)));
    result.final_loss = stats.loss;
    progress.Update(k, adaptation::UpdateSummary(stats, decision));
    const bool stop = options.stop_after > 0 && k >= options.stop_after;
    if (lead && (k % every == 0 || k == run.updates || stop)) {
      RETURN_IF_ERROR(adaptation::WriteAdaptationState(
          state, k, *student, run.traits.target ? &teacher : nullptr,
          run.traits.target ? std::optional<training::GateState>(gate.State()) : std::nullopt));
    }
    result.updates_done = k;
    if (stop && k < run.updates) {
      log->info("stopped after update {} (state {})", k, run.state_path);
      break;
    }
  }
  result.accepted = gate.accepted();
  result.rejected = gate.rejected();
  result.teacher_version = gate.teacher_version();
  result.seconds = progress.Elapsed();
  if (dp) {
    log->info("data_parallel done rank={} ranks={} updates={} seconds={:.3f} all_reduces={} "
              "all_reduce_seconds={:.3f}",
              dp->rank(), dp->ranks(), result.updates_done - first, result.seconds,
              dp->timing().collectives, dp->timing().seconds);
  }
  if (result.updates_done < run.updates || !lead) return result;
  result.weights_path = run.weights_path;
  RETURN_IF_ERROR(student->SaveMergedWeights(run.weights_path, adaptation::FinalWeightsMetadata(run)));
  log->info("adapt done mode={} weights={} updates={} accepted={} rejected={} teacher_version={} "
            "final_loss={:.5f} seconds={:.1f}",
            run.name, run.weights_path, run.updates, result.accepted, result.rejected,
            result.teacher_version, result.final_loss, result.seconds);
  return result;
}

}  // namespace colon3r::pipeline
