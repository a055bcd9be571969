// `colon3r train-source --config FILE` (stage 1, Theta_0) and `colon3r adapt --config FILE`
// (stage 2: Colon3R, its ablations and the source-only baseline), single-process, resumable
// (pipeline/trainer.hpp).
#include <string>

#include "colon3r/core/config.hpp"
#include "colon3r/core/logging.hpp"
#include "colon3r/idl/colon3r_config.pb.h"
#include "colon3r/pipeline/trainer.hpp"
#include "commands.hpp"

namespace colon3r::cli {
namespace {

Result<config::Colon3rConfig> ConfigFromFlags(const Flags& flags) {
  config::Colon3rConfig config;
  RETURN_IF_ERROR(LoadConfig(flags.Get("config"), &config));
  if (flags.Has("run-dir")) config.mutable_run()->set_dir(flags.Get("run-dir"));
  if (flags.Has("mode")) config.mutable_adaptation()->set_mode(flags.Get("mode"));
  return config;
}

Result<pipeline::TrainOptions> OptionsFromFlags(const Flags& flags) {
  pipeline::TrainOptions options;
  if (flags.Has("stop-after")) {
    ASSIGN_OR_RETURN(const long long stop, flags.GetInt("stop-after"));
    if (stop < 1) return InvalidArgumentError("--stop-after " + std::to_string(stop) + ": must be >= 1");
    options.stop_after = stop;
  }
  options.resume = !flags.GetSwitch("fresh");
  if (flags.Has("init")) options.init_weights = flags.Get("init");
  if (flags.Has("rank")) {
    ASSIGN_OR_RETURN(const long long rank, flags.GetIntAtLeast("rank", 0));
    options.rank = static_cast<int>(rank);
  }
  return options;
}

void Report(const pipeline::TrainResult& r) {
  std::printf("%s: %lld updates (resumed from %lld) in %.1f s, final loss %.5f\n", r.name.c_str(),
              static_cast<long long>(r.updates_done), static_cast<long long>(r.resumed_from),
              r.seconds, r.final_loss);
  if (r.teacher_version > 0 || r.accepted + r.rejected > 0) {
    std::printf("gate: %lld accepted, %lld rejected, teacher version %lld\n",
                static_cast<long long>(r.accepted), static_cast<long long>(r.rejected),
                static_cast<long long>(r.teacher_version));
  }
  std::printf("weights: %s\nstate:   %s\nlog:     %s\n",
              r.weights_path.empty() ? "(not written: stopped early)" : r.weights_path.c_str(),
              r.state_path.c_str(), r.log_path.c_str());
}

Status RunTrainSource(const Flags& flags) {
  ASSIGN_OR_RETURN(const config::Colon3rConfig config, ConfigFromFlags(flags));
  RETURN_IF_ERROR(InitLogging(config.logging().level()));
  ASSIGN_OR_RETURN(const pipeline::TrainOptions options, OptionsFromFlags(flags));
  ASSIGN_OR_RETURN(const pipeline::TrainResult result, pipeline::TrainSource(config, options));
  Report(result);
  return OkStatus();
}

Status RunAdapt(const Flags& flags) {
  ASSIGN_OR_RETURN(const config::Colon3rConfig config, ConfigFromFlags(flags));
  RETURN_IF_ERROR(InitLogging(config.logging().level()));
  ASSIGN_OR_RETURN(const pipeline::TrainOptions options, OptionsFromFlags(flags));
  ASSIGN_OR_RETURN(const pipeline::TrainResult result, pipeline::Adapt(config, options));
  Report(result);
  return OkStatus();
}

std::vector<FlagSpec> CommonFlags() {
  return {{"config", "Colon3R configuration (protobuf text, e.g. configs/demo.pbtxt)", false, true,
           ""},
          {"run-dir", "override run.dir (checkpoints/ and logs/ go below)", false, false, ""},
          {"stop-after", "stop after this update (state file written), e.g. to split a run",
           false, false, ""},
          {"fresh", "ignore an existing state file and start over", true, false, ""}};
}

}  // namespace

Command TrainSourceCommand() {
  return {"train-source",
          "stage 1: VGGT losses on labeled source windows -> Theta_0 "
          "(<run>/checkpoints/theta0.safetensors); resumes after a kill",
          "colon3r train-source --config FILE [--run-dir DIR] [--stop-after K] [--fresh]",
          CommonFlags(), &RunTrainSource};
}

Command AdaptCommand() {
  std::vector<FlagSpec> flags = CommonFlags();
  flags.push_back({"mode",
                   "override adaptation.mode: colon3r, source_only, ema, gated_ema, sequence, pair",
                   false, false, ""});
  flags.push_back({"init", "Theta_0 weights (default <run>/checkpoints/theta0.safetensors)", false,
                   false, ""});
  flags.push_back({"rank",
                   "this process's rank in pipeline.data_parallel (0 .. ranks - 1; rank 0 writes "
                   "the log, state and weights)",
                   false, false, ""});
  return {"adapt",
          "stage 2: reliability-gated teacher-student adaptation to the target "
          "(<run>/checkpoints/<mode>.safetensors, gate log <run>/logs/<mode>.jsonl)",
          "colon3r adapt --config FILE [--mode M] [--init W] [--run-dir DIR] [--stop-after K] "
          "[--fresh] [--rank R]",
          flags, &RunAdapt};
}

}  // namespace colon3r::cli
