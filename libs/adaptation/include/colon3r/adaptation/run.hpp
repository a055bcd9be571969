// Everything stage 2 derives from a configuration, validated once and shared by the single-process
// trainer (`colon3r adapt`) and every service of the distributed run: mode, schedules, options,
// file paths, the model of Theta_0, and the loading of the source / target windows and models.
//
//   ASSIGN_OR_RETURN(AdaptationRun run, AdaptationRun::FromConfig(config, {}));
//   ASSIGN_OR_RETURN(data::WindowDataset target, LoadTargetWindows(run));
//   ASSIGN_OR_RETURN(std::shared_ptr<model::Vggt> teacher, LoadTeacher(run));
#pragma once

#include <ATen/ATen.h>

#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <string>

#include "colon3r/adaptation/mode.hpp"
#include "colon3r/core/status.hpp"
#include "colon3r/data/window_dataset.hpp"
#include "colon3r/idl/colon3r_config.pb.h"
#include "colon3r/model/lora.hpp"
#include "colon3r/model/vggt.hpp"
#include "colon3r/model/vggt_config.hpp"
#include "colon3r/reliability/options.hpp"
#include "colon3r/training/adamw.hpp"
#include "colon3r/training/gate.hpp"
#include "colon3r/training/vggt_losses.hpp"

namespace colon3r::adaptation {

// "cpu", "cuda" or "cuda:N" -> a device; `field` names the configuration field in errors
// (InvalidArgument for other text, Unavailable when CUDA or that card is absent).
Result<at::Device> ParseDevice(const std::string& text, const std::string& field);

// The architecture of a weights file: its metadata, or VGGT-1B for a file without any (the
// official checkpoint).
Result<model::VggtConfig> ModelConfigOfWeights(const std::string& path);
// model.image_size when set, else the model's own input size.
int ImageSizeOf(const config::Colon3rConfig& config, const model::VggtConfig& model_config);

// The LoRA of `config` for a model with `model_config.depth` blocks.
model::LoraOptions LoraOf(const config::Colon3rConfig& config,
                          const model::VggtConfig& model_config);
training::AdamWOptions AdamOf(const config::OptimizerConfig& optimizer);

// Datasets of `field` (e.g. "data.source") prepared to the model's input; errors name the entry.
Result<data::WindowDataset> LoadDatasets(
    const google::protobuf::RepeatedPtrField<config::DatasetConfig>& sets,
    const std::string& field, int64_t frames, int image_size, int patch_size);
// InvalidArgument naming `field` and the window when one has no complete ground truth.
Status CheckLabeled(const data::WindowDataset& set, const std::string& field);

struct AdaptationRunOptions {
  std::string init_weights;  // Theta_0; empty = <run>/checkpoints/theta0.safetensors
  std::string device;        // empty = run.device
};

struct AdaptationRun {
  config::Colon3rConfig config;
  AdaptationMode mode = AdaptationMode::kColon3r;
  ModeTraits traits;
  TargetCamera target_camera = TargetCamera::kPredicted;
  std::string name;  // AdaptationModeName(mode): checkpoints/<name>.*, logs/<name>.jsonl
  int64_t updates = 0, source_microbatches = 0;
  training::GateOptions gate;  // apply_gate = traits.gate
  reliability::ReliabilityOptions reliability;
  training::AdamWOptions adam;
  model::LoraOptions lora;
  std::string init;  // Theta_0
  model::VggtConfig model_config;
  int image_size = 0;
  at::Device device = at::kCPU;
  model::VggtForwardOptions forward;  // run.precision on `device` (every model forward)
  bool batch_source = false;          // run.batch_source_microbatches
  bool cuda_graphs = false;           // run.cuda_graph_training (and not switched off)
  std::filesystem::path run_dir, checkpoints, logs;
  std::string state_path, log_path, weights_path, fingerprint;

  // Validates adaptation.* (mode, target_camera, updates, microbatches, gate, reliability,
  // optimizer), reads Theta_0's architecture and creates the run directories. Errors name the
  // field.
  static Result<AdaptationRun> FromConfig(const config::Colon3rConfig& config,
                                          const AdaptationRunOptions& options);

  double LearningRate(int64_t k) const;  // warm-up + cosine (optimizer.*)
  double LambdaT(int64_t k) const;       // the lambda_t ramp over K_h
};

// Labeled source windows of data.source (ground truth checked).
Result<data::WindowDataset> LoadSourceWindows(const AdaptationRun& run);
// Unlabeled target windows of data.target (labels dropped; with a calibrated target camera every
// window must carry its pinhole calibration). Empty in source-only mode.
Result<data::WindowDataset> LoadTargetWindows(const AdaptationRun& run);

// Theta_0 with the run's fresh LoRA adapters (seeded as the student's), frozen, in eval mode on
// run.device: the teacher at version 0, and (without LoRA use) the reference.
Result<std::shared_ptr<model::Vggt>> LoadTeacher(const AdaptationRun& run);
// Theta_0 as is, frozen, eval, on run.device: the anchor of L_anc and Delta_scale.
Result<std::shared_ptr<model::Vggt>> LoadReference(const AdaptationRun& run);

// One window through a model: the outputs and the depth [S,H,W].
struct Prediction {
  model::VggtOutput out;
  at::Tensor depth;
};
Result<Prediction> Predict(model::Vggt& model, const data::WindowTensors& window,
                           const at::Device& device, const model::VggtForwardOptions& forward = {});
// A model's forward of images [B,S,3,H,W] on its device: Vggt::Forward with fixed options, or a
// replay of its CUDA graphs (StudentTrainer with run.cuda_graph_training).
using ModelForward = std::function<Result<model::VggtOutput>(const at::Tensor& images)>;
Result<Prediction> Predict(const ModelForward& forward, const data::WindowTensors& window,
                           const at::Device& device);
// A frozen model's forward for the run (the teacher's, with no gradient): Vggt::Forward with
// run.forward, or with run.cuda_graphs one inference CUDA graph per input shape, captured at
// first use (model::VggtGraph). Weights changed in place between calls (the EMA step, a synced
// copy, a received snapshot) are seen by the next replay. The outputs of a replay are the graph's
// own memory, overwritten by the next call of the same shape.
ModelForward FrozenForward(std::shared_ptr<model::Vggt> model, const AdaptationRun& run);

// The outputs the VGGT losses read (shared tensors, no copy).
training::VggtPredictions PredictionsOf(const model::VggtOutput& out);

// L_src of one labeled window: the VGGT objective (metric GT unless normalize_scale).
Result<std::map<std::string, at::Tensor>> SourceLoss(model::Vggt& model,
                                                     const data::WindowTensors& window,
                                                     const at::Device& device, bool normalize,
                                                     const model::VggtForwardOptions& forward = {});

// L_src of several labeled windows of one shape through one forward of batch B = windows.size():
// each window's own loss dictionary, the losses of its slice of the batch (SourceLoss's values to
// float rounding; one window: SourceLoss's exactly), all computed in one pass without a device
// read (training::ComputeVggtLossesPerItem). InvalidArgument naming the window when the shapes
// differ or its ground truth is incomplete.
Result<std::vector<std::map<std::string, at::Tensor>>> SourceLossesBatched(
    model::Vggt& model, const std::vector<const data::WindowTensors*>& windows,
    const at::Device& device, bool normalize, const model::VggtForwardOptions& forward = {});
Result<std::vector<std::map<std::string, at::Tensor>>> SourceLossesBatched(
    const ModelForward& forward, const std::vector<const data::WindowTensors*>& windows,
    const at::Device& device, bool normalize);
// The ground truth of `windows` on `device` (each normalised alone when `normalize`) as one batch
// [B = windows.size(), ...], what SourceLossesBatched compares with; no device read.
// InvalidArgument naming the window whose ground truth is incomplete.
Result<training::VggtBatch> SourceTargets(const std::vector<const data::WindowTensors*>& windows,
                                          const at::Device& device, bool normalize);
// Whether SourceLossesBatched takes these windows: the same images, depth and camera shapes.
bool SameWindowShapes(const std::vector<const data::WindowTensors*>& windows);

// The forward options of run.precision on `device`: InvalidArgument naming run.precision for
// another value or bf16 / bf16-heads on the CPU.
Result<model::VggtForwardOptions> TrainingForwardOptions(const config::Colon3rConfig& config,
                                                         const at::Device& device);

// A 0-dim tensor's value (0 when undefined).
double Item(const at::Tensor& t);

}  // namespace colon3r::adaptation
