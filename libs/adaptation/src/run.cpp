#include "colon3r/adaptation/run.hpp"

#include <ATen/Parallel.h>
#include <ATen/record_function.h>
#include <c10/core/GradMode.h>

#include <system_error>

#include "colon3r/adaptation/checkpointer.hpp"
#include "colon3r/core/config.hpp"
#include "colon3r/core/safetensors.hpp"
#include "colon3r/model/checkpoint.hpp"
#include "colon3r/model/parameter_groups.hpp"
#include "colon3r/model/vggt_graph.hpp"
#include "colon3r/model/vggt_training_graph.hpp"
#include "colon3r/tensor/torch_compat.hpp"
#include "colon3r/tensor/upload.hpp"
#include "colon3r/training/schedules.hpp"
#include "colon3r/training/vggt_normalization.hpp"

namespace colon3r::adaptation {
namespace fs = std::filesystem;

Result<at::Device> ParseDevice(const std::string& text, const std::string& field) {
  ASSIGN_OR_RETURN(const DeviceName name, ParseDeviceName(text, field));
  if (!name.cuda) return at::Device(at::kCPU);
  if (!CudaAvailable()) return UnavailableError(field + " = \"" + text + "\": no CUDA device here");
  return name.index < 0 ? at::Device(at::kCUDA)
                        : at::Device(at::kCUDA, static_cast<c10::DeviceIndex>(name.index));
}

Result<model::VggtConfig> ModelConfigOfWeights(const std::string& path) {
  ASSIGN_OR_RETURN(SafetensorsFile file, SafetensorsFile::Open(path));
  auto from_file = model::ReadVggtConfig(file);
  if (!from_file.ok() && from_file.status().code() == StatusCode::kNotFound) {
    return model::VggtConfig::Vggt1B();
  }
  return from_file;
}

int ImageSizeOf(const config::Colon3rConfig& config, const model::VggtConfig& model_config) {
  return config.model().image_size() > 0 ? config.model().image_size()
                                         : static_cast<int>(model_config.img_size);
}

model::LoraOptions LoraOf(const config::Colon3rConfig& config, const model::VggtConfig& mc) {
  model::LoraOptions lora;
  lora.rank = config.lora().rank();
  lora.alpha = config.lora().alpha();
  lora.last_global_blocks =
      static_cast<int>(std::min<int64_t>(config.lora().last_global_blocks(), mc.depth));
  return lora;
}

training::AdamWOptions AdamOf(const config::OptimizerConfig& o) {
  training::AdamWOptions a;
  a.weight_decay = o.weight_decay();
  return a;
}

Result<data::WindowDataset> LoadDatasets(
    const google::protobuf::RepeatedPtrField<config::DatasetConfig>& sets,
    const std::string& field, int64_t frames, int image_size, int patch_size) {
  if (sets.empty()) return InvalidArgumentError(field + ": no dataset configured");
  data::WindowDataset all;
  for (int i = 0; i < sets.size(); ++i) {
    const std::string name = field + "[" + std::to_string(i) + "]";
    const config::DatasetConfig& d = sets.Get(i);
    if (d.root().empty()) return InvalidArgumentError(name + ".root: not set");
    data::DatasetSpec spec;
    auto format = data::ParseDatasetFormat(d.format());
    if (!format.ok()) return format.status().WithContext(name + ".format");
    spec.format = *format;
    spec.root = d.root();
    spec.protocol = d.protocol();
    spec.window_frames = frames;
    spec.stride = d.stride();
    spec.max_windows = d.max_windows();
    data::PrepareOptions prepare;
    prepare.image_size = image_size;
    prepare.patch_size = patch_size;
    auto set = data::WindowDataset::Load(spec, prepare);
    if (!set.ok()) return set.status().WithContext(name);
    if (i == 0) {
      all = std::move(*set);
    } else {
      all.Append(*set);
    }
  }
  return all;
}

Status CheckLabeled(const data::WindowDataset& set, const std::string& field) {
  for (int64_t i = 0; i < set.size(); ++i) {
    const data::WindowTensors& w = set.window(i);
    if (!w.has_depth() || !w.has_poses() || !w.intrinsics.defined() || !w.world_points.defined()) {
      return InvalidArgumentError(field + ": window " + w.sequence + "@" +
                                  std::to_string(w.start) +
                                  " has no complete ground truth (depth, poses, pinhole camera); "
                                  "source data must be labeled");
    }
  }
  return OkStatus();
}

Result<AdaptationRun> AdaptationRun::FromConfig(const config::Colon3rConfig& config,
                                                const AdaptationRunOptions& options) {
  AdaptationRun r;
  r.config = config;
  const config::AdaptationConfig& ac = config.adaptation();
  ASSIGN_OR_RETURN(r.mode, ParseAdaptationMode(ac.mode()));
  r.traits = TraitsOf(r.mode);
  r.name = AdaptationModeName(r.mode);
  r.updates = ac.updates();
  if (r.updates < 1) {
    return InvalidArgumentError("adaptation.updates = " + std::to_string(r.updates) +
                                ": must be >= 1");
  }
  r.source_microbatches = ac.source_microbatches();
  if (r.source_microbatches < 1) {
    return InvalidArgumentError("adaptation.source_microbatches = " +
                                std::to_string(r.source_microbatches) + ": must be >= 1");
  }
  r.adam = AdamOf(config.optimizer());
  RETURN_IF_ERROR(r.adam.Validate());
  r.gate = training::GateOptions::FromConfig(ac.gate());
  r.gate.apply_gate = r.traits.gate;  // "ema": every update after K_h is accepted
  RETURN_IF_ERROR(r.gate.Validate());
  ASSIGN_OR_RETURN(r.target_camera, ParseTargetCamera(ac.target_camera()));
  r.reliability = reliability::ReliabilityOptions::FromConfig(config.reliability());
  RETURN_IF_ERROR(r.reliability.Validate());

  const std::string device_text = options.device.empty() ? config.run().device() : options.device;
  ASSIGN_OR_RETURN(r.device, ParseDevice(device_text, options.device.empty()
                                                          ? "run.device"
                                                          : "device"));
  ASSIGN_OR_RETURN(r.forward, TrainingForwardOptions(config, r.device));
  if (r.device.is_cuda()) ApplyCudnnBenchmarkSwitch();
  r.batch_source = config.run().batch_source_microbatches();
  const bool graphs = config.run().cuda_graph_training();
  if (graphs && !r.device.is_cuda()) {
    return InvalidArgumentError("run.cuda_graph_training: needs a CUDA run.device, got '" +
                                device_text + "'");
  }
  if (graphs && r.forward.activation_checkpointing) {
    return InvalidArgumentError(
        "run.cuda_graph_training: not with run.activation_checkpointing (a graph keeps every "
        "activation, so checkpointing would save no memory): turn one off");
  }
  r.cuda_graphs = graphs && model::CudaGraphTrainingEnabled();
  if (config.run().threads() > 0) at::set_num_threads(config.run().threads());
  r.run_dir = config.run().dir();
  r.checkpoints = r.run_dir / "checkpoints";
  r.logs = r.run_dir / "logs";
  std::error_code ec;
  fs::create_directories(r.checkpoints, ec);
  fs::create_directories(r.logs, ec);
  if (ec) {
    return IoError("cannot create run directory '" + r.run_dir.string() + "': " + ec.message());
  }
  r.init = !options.init_weights.empty() ? options.init_weights
                                         : (r.checkpoints / "theta0.safetensors").string();
  ASSIGN_OR_RETURN(r.model_config, ModelConfigOfWeights(r.init));
  r.image_size = ImageSizeOf(config, r.model_config);
  r.lora = LoraOf(config, r.model_config);
  r.state_path = (r.checkpoints / (r.name + ".state.safetensors")).string();
  r.log_path = (r.logs / (r.name + ".jsonl")).string();
  r.weights_path = (r.checkpoints / (r.name + ".safetensors")).string();
  r.fingerprint = ConfigFingerprint(config, r.name) + ":" + r.init;
  return r;
}

double AdaptationRun::LearningRate(int64_t k) const {
  const config::OptimizerConfig& opt = config.optimizer();
  return training::LearningRate(k, updates, opt.peak_lr(), opt.warmup_updates());
}

double AdaptationRun::LambdaT(int64_t k) const {
  return training::LambdaT(k, gate.hold_updates, config.adaptation().lambda_t_start(),
                           config.adaptation().lambda_t_end());
}

Result<data::WindowDataset> LoadSourceWindows(const AdaptationRun& run) {
  ASSIGN_OR_RETURN(data::WindowDataset source,
                   LoadDatasets(run.config.data().source(), "data.source",
                                run.config.window().frames(), run.image_size,
                                static_cast<int>(run.model_config.patch_size)));
  RETURN_IF_ERROR(CheckLabeled(source, "data.source"));
  return source;
}

Result<data::WindowDataset> LoadTargetWindows(const AdaptationRun& run) {
  data::WindowDataset target;
  if (!run.traits.target) return target;
  if (!run.config.data().has_target()) return InvalidArgumentError("data.target: not set");
  google::protobuf::RepeatedPtrField<config::DatasetConfig> t;
  *t.Add() = run.config.data().target();
  ASSIGN_OR_RETURN(target, LoadDatasets(t, "data.target", run.config.window().frames(),
                                        run.image_size,
                                        static_cast<int>(run.model_config.patch_size)));
  target.DropGroundTruth();  // the adaptation never sees target labels
  if (run.target_camera == TargetCamera::kCalibrated) {
    for (int64_t i = 0; i < target.size(); ++i) {
      if (!target.window(i).intrinsics.defined()) {
        return InvalidArgumentError(
            "adaptation.target_camera = \"calibrated\": target window " +
            target.window(i).sequence + "@" + std::to_string(target.window(i).start) +
            " has no pinhole calibration (camera_intrinsics.txt)");
      }
    }
  }
  return target;
}

namespace {

void Freeze(model::Vggt& m, const at::Device& device) {
  for (auto& p : m.parameters()) p.set_requires_grad(false);
  m.to(device);
  m.eval();
}

}  // namespace

Result<std::shared_ptr<model::Vggt>> LoadTeacher(const AdaptationRun& run) {
  ASSIGN_OR_RETURN(std::shared_ptr<model::Vggt> teacher,
                   model::LoadVggt(run.init, at::kFloat, run.model_config));
  RETURN_IF_ERROR(model::ApplyLora(*teacher, run.lora, run.config.seed()));
  Freeze(*teacher, run.device);
  return teacher;
}

Result<std::shared_ptr<model::Vggt>> LoadReference(const AdaptationRun& run) {
  ASSIGN_OR_RETURN(std::shared_ptr<model::Vggt> reference,
                   model::LoadVggt(run.init, at::kFloat, run.model_config));
  Freeze(*reference, run.device);
  return reference;
}

Result<Prediction> Predict(model::Vggt& m, const data::WindowTensors& w, const at::Device& device,
                           const model::VggtForwardOptions& forward) {
  return Predict([&](const at::Tensor& images) { return m.Forward(images, forward); }, w, device);
}

Result<Prediction> Predict(const ModelForward& forward, const data::WindowTensors& w,
                           const at::Device& device) {
  Prediction p;
  ASSIGN_OR_RETURN(p.out, forward(UploadAsync(w.images, device).unsqueeze(0)));
  p.depth = p.out.depth.squeeze(0).squeeze(-1);
  return p;
}

ModelForward FrozenForward(std::shared_ptr<model::Vggt> model, const AdaptationRun& run) {
  const model::VggtForwardOptions options = run.forward;
  if (!run.cuda_graphs) {
    return [model, options](const at::Tensor& images) { return model->Forward(images, options); };
  }
  using Graphs = std::map<std::vector<int64_t>, std::unique_ptr<model::VggtGraph>>;
  auto graphs = std::make_shared<Graphs>();
  return [model, options, graphs](const at::Tensor& images) -> Result<model::VggtOutput> {
    c10::NoGradGuard no_grad;
    const std::vector<int64_t> shape = images.sizes().vec();
    auto it = graphs->find(shape);
    if (it == graphs->end()) {
      ASSIGN_OR_RETURN(std::unique_ptr<model::VggtGraph> graph,
                       model::VggtGraph::Capture(model, shape, options));
      it = graphs->emplace(shape, std::move(graph)).first;
    }
    return it->second->Run(images);
  };
}

training::VggtPredictions PredictionsOf(const model::VggtOutput& out) {
  training::VggtPredictions pred;
  pred.pose_enc_list = out.pose_enc_list;
  pred.depth = out.depth;
  pred.depth_conf = out.depth_conf;
  pred.world_points = out.world_points;
  pred.world_points_conf = out.world_points_conf;
  return pred;
}

namespace {

training::VggtBatch BatchOf(const data::WindowTensors& w, const at::Device& device) {
  training::VggtBatch b;
  b.extrinsics = UploadAsync(w.extrinsics, device).unsqueeze(0);
  b.intrinsics = UploadAsync(w.intrinsics, device).unsqueeze(0);
  b.depths = UploadAsync(w.depth, device).unsqueeze(0);
  b.world_points = UploadAsync(w.world_points, device).unsqueeze(0);
  b.point_masks = UploadAsync(w.valid, device).unsqueeze(0);
  // Optional for the losses (SourceObjectiveGraph leaves them out: they read no image).
  if (w.images.defined()) b.images = UploadAsync(w.images, device).unsqueeze(0);
  return b;
}

// BatchOf, normalised (NormalizeVggtBatch) when `normalize`.
Result<training::VggtBatch> TargetsOf(const data::WindowTensors& w, const at::Device& device,
                                      bool normalize) {
  training::VggtBatch batch = BatchOf(w, device);
  if (!normalize) return batch;
  ASSIGN_OR_RETURN(training::VggtNormalizedBatch n, training::NormalizeVggtBatch(batch));
  return n.batch;
}

// The loss dictionary of slice [first, first + 1) of a batch of predictions against window w.
Result<std::map<std::string, at::Tensor>> LossesOfSlice(const model::VggtOutput& out,
                                                        int64_t first,
                                                        const data::WindowTensors& w,
                                                        const at::Device& device, bool normalize) {
  ASSIGN_OR_RETURN(const training::VggtBatch batch, TargetsOf(w, device, normalize));
  return training::ComputeVggtLosses(training::ItemOf(PredictionsOf(out), first), batch);
}

}  // namespace

Result<training::VggtBatch> SourceTargets(const std::vector<const data::WindowTensors*>& windows,
                                          const at::Device& device, bool normalize) {
  std::vector<training::VggtBatch> parts;
  for (size_t v = 0; v < windows.size(); ++v) {
    const data::WindowTensors* w = windows[v];
    if (!w->depth.defined() || !w->world_points.defined() || !w->valid.defined() ||
        !w->extrinsics.defined() || !w->intrinsics.defined()) {
      return InvalidArgumentError("source window " + std::to_string(v) +
                                  " of the batch: no complete ground truth (depth, world_points, "
                                  "valid, extrinsics, intrinsics)");
    }
    ASSIGN_OR_RETURN(training::VggtBatch batch, TargetsOf(*w, device, normalize));
    parts.push_back(std::move(batch));
  }
  const auto cat = [&parts](at::Tensor training::VggtBatch::*field) {
    std::vector<at::Tensor> all;
    for (const training::VggtBatch& b : parts) all.push_back(b.*field);
    return all.front().defined() ? at::cat(all) : at::Tensor();
  };
  training::VggtBatch batch;
  batch.extrinsics = cat(&training::VggtBatch::extrinsics);
  batch.intrinsics = cat(&training::VggtBatch::intrinsics);
  batch.depths = cat(&training::VggtBatch::depths);
  batch.world_points = cat(&training::VggtBatch::world_points);
  batch.point_masks = cat(&training::VggtBatch::point_masks);
  batch.images = cat(&training::VggtBatch::images);
  return batch;
}

Result<std::map<std::string, at::Tensor>> SourceLoss(model::Vggt& m, const data::WindowTensors& w,
                                                     const at::Device& device, bool normalize,
                                                     const model::VggtForwardOptions& forward) {
  ASSIGN_OR_RETURN(Prediction p, Predict(m, w, device, forward));
  return LossesOfSlice(p.out, 0, w, device, normalize);
}

namespace {

std::vector<int64_t> SizesOf(const at::Tensor& t) {
  return t.defined() ? t.sizes().vec() : std::vector<int64_t>{};
}

}  // namespace

bool SameWindowShapes(const std::vector<const data::WindowTensors*>& windows) {
  if (windows.empty()) return true;
  const data::WindowTensors& f = *windows.front();
  for (const data::WindowTensors* w : windows) {
    if (SizesOf(w->images) != SizesOf(f.images) || SizesOf(w->depth) != SizesOf(f.depth) ||
        SizesOf(w->intrinsics) != SizesOf(f.intrinsics) ||
        SizesOf(w->extrinsics) != SizesOf(f.extrinsics)) {
      return false;
    }
  }
  return true;
}

Result<std::vector<std::map<std::string, at::Tensor>>> SourceLossesBatched(
    model::Vggt& m, const std::vector<const data::WindowTensors*>& windows,
    const at::Device& device, bool normalize, const model::VggtForwardOptions& forward) {
  return SourceLossesBatched([&](const at::Tensor& images) { return m.Forward(images, forward); },
                             windows, device, normalize);
}

Result<std::vector<std::map<std::string, at::Tensor>>> SourceLossesBatched(
    const ModelForward& forward, const std::vector<const data::WindowTensors*>& windows,
    const at::Device& device, bool normalize) {
  if (windows.empty()) return InvalidArgumentError("SourceLossesBatched: no windows");
  for (size_t v = 0; v < windows.size(); ++v) {
    if (!SameWindowShapes({windows.front(), windows[v]})) {
      return InvalidArgumentError(
          "source window " + std::to_string(v) + " of the batch: images " +
          ShapeString(SizesOf(windows[v]->images)) + ", depth " +
          ShapeString(SizesOf(windows[v]->depth)) + ", expected the shapes of window 0 (images " +
          ShapeString(SizesOf(windows.front()->images)) + ", depth " +
          ShapeString(SizesOf(windows.front()->depth)) + ")");
    }
  }
  std::vector<at::Tensor> images;
  for (const data::WindowTensors* w : windows) images.push_back(w->images);
  model::VggtOutput out;
  {
    RECORD_USER_SCOPE("colon3r::source_forward");
    ASSIGN_OR_RETURN(out, forward(UploadAsync(at::stack(images), device)));
  }
  if (windows.size() == 1) {
    ASSIGN_OR_RETURN(auto l, LossesOfSlice(out, 0, *windows.front(), device, normalize));
    return std::vector<std::map<std::string, at::Tensor>>{std::move(l)};
  }
  // The losses of each item alone (ComputeVggtLossesPerItem: one pass over the batch, no
  // device read).
  ASSIGN_OR_RETURN(const training::VggtBatch batch, SourceTargets(windows, device, normalize));
  return training::ComputeVggtLossesPerItem(PredictionsOf(out), batch);
}

Result<model::VggtForwardOptions> TrainingForwardOptions(const config::Colon3rConfig& config,
                                                         const at::Device& device) {
  model::VggtForwardOptions forward;
  forward.activation_checkpointing = config.run().activation_checkpointing();
  const std::string& precision = config.run().precision();
  if (precision == "f32") return forward;
  if (precision != "bf16" && precision != "bf16-heads") {
    return InvalidArgumentError("run.precision = '" + precision +
                                "': expected f32, bf16 or bf16-heads");
  }
  if (!device.is_cuda()) {
    return InvalidArgumentError("run.precision = '" + precision +
                                "': needs a CUDA device (run.device is " + device.str() + ")");
  }
  forward.autocast_dtype = at::kBFloat16;
  forward.autocast_dpt_heads = precision == "bf16-heads";
  return forward;
}

double Item(const at::Tensor& t) { return t.defined() ? t.item<double>() : 0.0; }

}  // namespace colon3r::adaptation
