#include "colon3r/pipeline/trainer.hpp"

#include <ATen/ATen.h>
#include <ATen/Parallel.h>
#include <c10/core/GradMode.h>
#include <nlohmann/json.hpp>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <memory>
#include <sstream>

#include "colon3r/core/file_util.hpp"
#include "colon3r/core/logging.hpp"
#include "colon3r/idl/colon3r_config.pb.h"
#include "colon3r/model/checkpoint.hpp"
#include "colon3r/model/lora.hpp"
#include "colon3r/model/parameter_groups.hpp"
#include "colon3r/pipeline/window_dataset.hpp"
#include "colon3r/reliability/options.hpp"
#include "colon3r/reliability/reliability.hpp"
#include "colon3r/tensor/tensor_io.hpp"
#include "colon3r/tensor/torch_compat.hpp"
#include "colon3r/training/adamw.hpp"
#include "colon3r/training/ema.hpp"
#include "colon3r/training/gate.hpp"
#include "colon3r/training/schedules.hpp"
#include "colon3r/training/target_losses.hpp"
#include "colon3r/training/vggt_losses.hpp"
#include "colon3r/training/vggt_normalization.hpp"

namespace colon3r::pipeline {
namespace fs = std::filesystem;
using model::NamedTensors;
using model::Vggt;

namespace {

constexpr uint64_t kSourceStream = 0x5352430000000001ULL;  // "SRC"
constexpr uint64_t kTargetStream = 0x5447540000000002ULL;  // "TGT"

uint64_t SplitMix64(uint64_t x) {
  x += 0x9E3779B97F4A7C15ULL;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ULL;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBULL;
  return x ^ (x >> 31);
}

// The window index of (stream, update, slot) among n: a pure function (resumable sampling).
int64_t SampleIndex(uint64_t seed, uint64_t stream, int64_t update, int64_t slot, int64_t n) {
  uint64_t h = SplitMix64(seed ^ stream);
  h = SplitMix64(h ^ static_cast<uint64_t>(update));
  h = SplitMix64(h ^ static_cast<uint64_t>(slot));
  return static_cast<int64_t>(h % static_cast<uint64_t>(n));
}

std::string Seconds(double s) {
  if (!std::isfinite(s) || s < 0) return "?";
  const int64_t t = static_cast<int64_t>(std::llround(s));
  std::ostringstream o;
  if (t >= 3600) o << t / 3600 << "h";
  if (t >= 60) o << (t / 60) % 60 << "m";
  o << t % 60 << "s";
  return o.str();
}

// ---------- configuration ----------

struct Setup {
  model::VggtConfig model_config;
  int image_size = 0;
  at::Device device = at::kCPU;
  fs::path run_dir, checkpoints, logs;
};

// The architecture of a weights file: its metadata, or VGGT-1B for a file without any (the
// official checkpoint).
Result<model::VggtConfig> ModelConfigOfWeights(const std::string& path) {
  ASSIGN_OR_RETURN(SafetensorsFile file, SafetensorsFile::Open(path));
  auto from_file = model::ReadVggtConfig(file);
  if (!from_file.ok() && from_file.status().code() == StatusCode::kNotFound) {
    return model::VggtConfig::Vggt1B();
  }
  return from_file;
}

// model.image_size when set, else the model's own input size.
int ImageSizeOf(const config::Colon3rConfig& config, const model::VggtConfig& model_config) {
  return config.model().image_size() > 0 ? config.model().image_size()
                                         : static_cast<int>(model_config.img_size);
}

Result<Setup> MakeSetup(const config::Colon3rConfig& config) {
  Setup s;
  const std::string& weights = config.model().weights();
  if (!weights.empty()) {
    ASSIGN_OR_RETURN(s.model_config, ModelConfigOfWeights(weights));
  } else {
    ASSIGN_OR_RETURN(s.model_config, model::VggtConfig::FromPreset(config.model().preset()));
  }
  s.image_size = ImageSizeOf(config, s.model_config);
  const std::string& device = config.run().device();
  if (device == "cuda") {
    if (!CudaAvailable()) return UnavailableError("run.device = \"cuda\": no CUDA device here");
    s.device = at::Device(at::kCUDA);
  } else if (device != "cpu") {
    return InvalidArgumentError("run.device = \"" + device + "\": expected cpu or cuda");
  }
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

Result<data::DatasetFormat> FormatOf(const config::DatasetConfig& d, const std::string& field) {
  auto format = data::ParseDatasetFormat(d.format());
  if (!format.ok()) return format.status().WithContext(field + ".format");
  return *format;
}

Result<WindowDataset> LoadDatasets(const google::protobuf::RepeatedPtrField<config::DatasetConfig>&
                                       sets,
                                   const std::string& field, int64_t frames, int image_size,
                                   int patch_size) {
  if (sets.empty()) return InvalidArgumentError(field + ": no dataset configured");
  WindowDataset all;
  for (int i = 0; i < sets.size(); ++i) {
    const std::string name = field + "[" + std::to_string(i) + "]";
    const config::DatasetConfig& d = sets.Get(i);
    if (d.root().empty()) return InvalidArgumentError(name + ".root: not set");
    DatasetSpec spec;
    ASSIGN_OR_RETURN(spec.format, FormatOf(d, name));
    spec.root = d.root();
    spec.protocol = d.protocol();
    spec.window_frames = frames;
    spec.stride = d.stride();
    spec.max_windows = d.max_windows();
    data::PrepareOptions prepare;
    prepare.image_size = image_size;
    prepare.patch_size = patch_size;
    auto set = WindowDataset::Load(spec, prepare);
    if (!set.ok()) return set.status().WithContext(name);
    if (i == 0) {
      all = std::move(*set);
    } else {
      all.Append(*set);
    }
  }
  return all;
}

Status CheckLabeled(const WindowDataset& set, const std::string& field) {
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

// ---------- model ----------

model::LoraOptions LoraOf(const config::Colon3rConfig& config, const model::VggtConfig& mc) {
  model::LoraOptions lora;
  lora.rank = config.lora().rank();
  lora.alpha = config.lora().alpha();
  lora.last_global_blocks =
      static_cast<int>(std::min<int64_t>(config.lora().last_global_blocks(), mc.depth));
  return lora;
}

Result<std::shared_ptr<Vggt>> LoadOrCreate(const std::string& weights,
                                           const model::VggtConfig& config, uint64_t seed) {
  if (!weights.empty()) return model::LoadVggt(weights, at::kFloat, config);
  return model::CreateVggt(config, seed);
}

training::AdamWOptions AdamOf(const config::OptimizerConfig& o) {
  training::AdamWOptions a;
  a.weight_decay = o.weight_decay();
  return a;
}

// The optimiser settings of a stage: `specific` fields where set, else `general`.
config::OptimizerConfig Merge(const config::OptimizerConfig& general,
                              const config::OptimizerConfig& specific) {
  config::OptimizerConfig out = general;
  out.MergeFrom(specific);
  return out;
}

// Copies `tensors[prefix + key]` into every parameter of `params` (no grad).
Status RestoreParameters(const NamedTensors& params, const std::map<std::string, at::Tensor>& tensors,
                         const std::string& prefix, const std::string& file) {
  c10::NoGradGuard no_grad;
  for (const auto& [key, p] : params) {
    auto it = tensors.find(prefix + key);
    if (it == tensors.end()) {
      return DataLossError(file + ": state has no tensor '" + prefix + key + "'");
    }
    if (it->second.sizes() != p.sizes()) {
      return DataLossError(file + ": tensor '" + prefix + key + "' has shape " +
                           c10::str(it->second.sizes()) + ", the model expects " +
                           c10::str(p.sizes()));
    }
    p.copy_(it->second);
  }
  return OkStatus();
}

NamedTensors AllParameters(const Vggt& m) {
  NamedTensors out;
  for (const auto& item : m.named_parameters(/*recurse=*/true)) out.emplace_back(item.key(), item.value());
  return out;
}

// Plain weights for predict / eval: LoRA merged into the base weights (the run is over, so the
// student itself is merged).
Status SaveMergedWeights(const std::string& path, Vggt& student,
                         const std::map<std::string, std::string>& metadata) {
  model::MergeLora(student);
  return model::SaveVggtWeights(path, student, at::kFloat, metadata);
}

// ---------- per-window tensors ----------

struct Prediction {
  model::VggtOutput out;
  at::Tensor depth;  // [S,H,W]
};

Result<Prediction> Predict(Vggt& m, const data::WindowTensors& w, const at::Device& device) {
  Prediction p;
  ASSIGN_OR_RETURN(p.out, m.Forward(w.images.to(device).unsqueeze(0)));
  p.depth = p.out.depth.squeeze(0).squeeze(-1);
  return p;
}

training::VggtBatch BatchOf(const data::WindowTensors& w, const at::Device& device) {
  training::VggtBatch b;
  b.extrinsics = w.extrinsics.to(device).unsqueeze(0);
  b.intrinsics = w.intrinsics.to(device).unsqueeze(0);
  b.depths = w.depth.to(device).unsqueeze(0);
  b.world_points = w.world_points.to(device).unsqueeze(0);
  b.point_masks = w.valid.to(device).unsqueeze(0);
  b.images = w.images.to(device).unsqueeze(0);
  return b;
}

// L_src of one labeled window: the VGGT objective (metric GT unless normalize_scale).
Result<std::map<std::string, at::Tensor>> SourceLoss(Vggt& m, const data::WindowTensors& w,
                                                     const at::Device& device, bool normalize) {
  ASSIGN_OR_RETURN(Prediction p, Predict(m, w, device));
  training::VggtPredictions pred;
  pred.pose_enc_list = p.out.pose_enc_list;
  pred.depth = p.out.depth;
  pred.depth_conf = p.out.depth_conf;
  pred.world_points = p.out.world_points;
  pred.world_points_conf = p.out.world_points_conf;
  training::VggtBatch batch = BatchOf(w, device);
  if (normalize) {
    ASSIGN_OR_RETURN(training::VggtNormalizedBatch n, training::NormalizeVggtBatch(batch));
    batch = n.batch;
  }
  return training::ComputeVggtLosses(pred, batch);
}

double Item(const at::Tensor& t) { return t.defined() ? t.item<double>() : 0.0; }

// ---------- the JSON-lines log ----------

class RunLog {
 public:
  // Keeps the lines of updates <= keep_through (the rest is from after the state file) and opens
  // the file for appending.
  static Result<RunLog> Open(const std::string& path, int64_t keep_through) {
    std::string kept;
    std::ifstream in(path);
    std::string line;
    while (std::getline(in, line)) {
      if (line.empty()) continue;
      nlohmann::json j = nlohmann::json::parse(line, nullptr, /*allow_exceptions=*/false);
      if (j.is_discarded() || !j.contains("update")) break;  // a line cut by a kill
      if (j["update"].get<int64_t>() > keep_through) break;
      kept += line + "\n";
    }
    in.close();
    RETURN_IF_ERROR(WriteFileAtomically(path, kept));
    RunLog log;
    log.path_ = path;
    log.out_ = std::make_unique<std::ofstream>(path, std::ios::app);
    if (!*log.out_) return IoError("cannot append to '" + path + "'");
    return log;
  }
  Status Write(const nlohmann::json& j) {
    *out_ << j.dump() << "\n";
    out_->flush();
    if (!*out_) return IoError("cannot write to '" + path_ + "'");
    return OkStatus();
  }

 private:
  std::string path_;
  std::unique_ptr<std::ofstream> out_;
};

// A progress line about every 5% (and at the end): rate, ETA and the latest values.
class Progress {
 public:
  Progress(std::string stage, int64_t first, int64_t total)
      : log_(GetLogger(stage)), stage_(std::move(stage)), first_(first), total_(total),
        start_(std::chrono::steady_clock::now()) {
    every_ = std::max<int64_t>(1, total / 20);
  }
  void Update(int64_t k, const std::string& values) {
    if (k % every_ != 0 && k != total_ && k != first_ + 1) return;
    const double elapsed =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
    const double rate = (k - first_) / std::max(elapsed, 1e-9);
    log_->info("{} {}/{} ({:.0f}%) {:.2f} upd/s ETA {} {}", stage_, k, total_,
               100.0 * k / total_, rate, Seconds((total_ - k) / rate), values);
  }
  double Elapsed() const {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  }

 private:
  std::shared_ptr<spdlog::logger> log_;
  std::string stage_;
  int64_t first_, total_, every_;
  std::chrono::steady_clock::time_point start_;
};

// ---------- resumable state ----------

struct StateFile {
  int64_t update = 0;
  std::map<std::string, at::Tensor> tensors;
  std::map<std::string, std::string> metadata;
};

Result<std::optional<StateFile>> ReadState(const std::string& path, const std::string& fingerprint) {
  std::error_code ec;
  if (!fs::exists(path, ec)) return std::optional<StateFile>();
  ASSIGN_OR_RETURN(SafetensorsFile file, SafetensorsFile::Open(path));
  StateFile s;
  s.metadata = file.metadata();
  auto it = s.metadata.find("update");
  if (it == s.metadata.end()) return DataLossError(path + ": state file has no 'update' metadata");
  s.update = std::stoll(it->second);
  auto fp = s.metadata.find("fingerprint");
  if (fp == s.metadata.end() || fp->second != fingerprint) {
    return FailedPreconditionError(
        path + ": the state file was written by a run with another configuration (model, data "
               "or schedule); delete it or use another run.dir");
  }
  ASSIGN_OR_RETURN(s.tensors, ReadSafetensorsFile(path));
  return std::optional<StateFile>(std::move(s));
}

// What must match for a resume to be exact: the configuration text (minus logging) and stage.
std::string Fingerprint(const config::Colon3rConfig& config, const std::string& name) {
  config::Colon3rConfig c = config;
  c.clear_logging();
  c.mutable_run()->clear_checkpoint_every();
  std::string text;
  c.SerializeToString(&text);
  return name + ":" + std::to_string(std::hash<std::string>{}(text));
}

Status WriteState(const std::string& path, int64_t update, const std::string& fingerprint,
                  const NamedTensors& student, const training::AdamW& adam,
                  const NamedTensors& teacher, const std::optional<training::GateState>& gate) {
  std::vector<std::pair<std::string, at::Tensor>> tensors;
  for (const auto& [k, t] : student) tensors.emplace_back("student." + k, t.detach());
  for (const auto& [k, t] : adam.StateTensors()) tensors.emplace_back("adam." + k, t);
  for (const auto& [k, t] : teacher) tensors.emplace_back("teacher." + k, t.detach());
  std::map<std::string, std::string> meta = {{"update", std::to_string(update)},
                                             {"fingerprint", fingerprint}};
  if (gate) {
    meta["gate"] = nlohmann::json{{"last_update", gate->last_update},
                                  {"teacher_version", gate->teacher_version},
                                  {"accepted", gate->accepted},
                                  {"rejected", gate->rejected}}
                       .dump();
  }
  return WriteSafetensorsFile(path, tensors, meta);
}

std::map<std::string, at::Tensor> WithPrefix(const std::map<std::string, at::Tensor>& all,
                                             const std::string& prefix) {
  std::map<std::string, at::Tensor> out;
  for (const auto& [k, t] : all) {
    if (k.rfind(prefix, 0) == 0) out.emplace(k.substr(prefix.size()), t);
  }
  return out;
}

struct Mode {
  std::string name;
  bool target = true;   // target terms at all
  bool gate = true;     // stability gate (else EMA after K_h on every update)
  bool w_seq = true, w_pair = true, w_pix = true;
};

Result<Mode> ParseMode(const std::string& mode) {
  if (mode == "source_only") return Mode{"source_only", false, false, false, false, false};
  if (mode == "ema") return Mode{"ema", true, false, false, false, false};
  if (mode == "gated_ema") return Mode{"gated_ema", true, true, false, false, false};
  if (mode == "sequence") return Mode{"sequence", true, true, true, false, false};
  if (mode == "pair") return Mode{"pair", true, true, true, true, false};
  if (mode == "colon3r" || mode == "pixel") return Mode{"colon3r", true, true, true, true, true};
  return InvalidArgumentError("adaptation.mode = \"" + mode +
                              "\": expected source_only, ema, gated_ema, sequence, pair, "
                              "colon3r (or pixel)");
}

}  // namespace

std::string AdaptationRunName(const std::string& mode) {
  auto m = ParseMode(mode);
  return m.ok() ? m->name : mode;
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

  ASSIGN_OR_RETURN(WindowDataset source,
                   LoadDatasets(config.data().source(), "data.source", config.window().frames(),
                                setup.image_size, static_cast<int>(setup.model_config.patch_size)));
  RETURN_IF_ERROR(CheckLabeled(source, "data.source"));

  ASSIGN_OR_RETURN(std::shared_ptr<Vggt> student,
                   LoadOrCreate(config.model().weights(), setup.model_config, config.seed()));
  if (!train_aggregator) {
    RETURN_IF_ERROR(model::ApplyLora(*student, LoraOf(config, setup.model_config), config.seed()));
  }
  model::FreezeOptions freeze{train_aggregator};
  RETURN_IF_ERROR(model::FreezeForAdaptation(*student, freeze));
  student->to(setup.device);
  student->train();
  const NamedTensors trainable = model::NamedTrainableParameters(*student, freeze);
  const std::vector<at::Tensor> trainable_list = model::TrainableParameters(*student, freeze);
  training::AdamW adam(trainable, AdamOf(opt));
  RETURN_IF_ERROR(AdamOf(opt).Validate());

  TrainResult result;
  result.name = name;
  result.state_path = (setup.checkpoints / (name + ".state.safetensors")).string();
  result.log_path = (setup.logs / (name + ".jsonl")).string();
  const std::string fingerprint = Fingerprint(config, name);
  int64_t first = 0;
  if (options.resume) {
    ASSIGN_OR_RETURN(std::optional<StateFile> state, ReadState(result.state_path, fingerprint));
    if (state) {
      RETURN_IF_ERROR(RestoreParameters(AllParameters(*student), state->tensors, "student.",
                                        result.state_path));
      RETURN_IF_ERROR(adam.LoadState(WithPrefix(state->tensors, "adam.")));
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

  Progress progress("train-source", first, total);
  const int64_t every = std::max(1, config.run().checkpoint_every());
  for (int64_t k = first + 1; k <= total; ++k) {
    const int64_t index = SampleIndex(config.seed(), kSourceStream, k, 0, source.size());
    const double lr = training::LearningRate(k, total, opt.peak_lr(), opt.warmup_updates());
    adam.ZeroGrad();
    ASSIGN_OR_RETURN(auto losses, SourceLoss(*student, source.window(index), setup.device,
                                             config.source().normalize_scale()));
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
      RETURN_IF_ERROR(WriteState(result.state_path, k, fingerprint, AllParameters(*student), adam,
                                 {}, std::nullopt));
    }
    result.updates_done = k;
    if (stop && k < total) {
      log->info("stopped after update {} (state {})", k, result.state_path);
      result.seconds = progress.Elapsed();
      return result;
    }
  }
  result.weights_path = (setup.checkpoints / (name + ".safetensors")).string();
  RETURN_IF_ERROR(SaveMergedWeights(result.weights_path, *student, {{"stage", "source"}, {"updates", std::to_string(total)}}));
  result.seconds = progress.Elapsed();
  log->info("theta0 weights={} updates={} final_loss={:.5f} seconds={:.1f}", result.weights_path,
            total, result.final_loss, result.seconds);
  return result;
}

// ====================================================================== stage 2

Result<TrainResult> Adapt(const config::Colon3rConfig& config, const TrainOptions& options) {
  auto log = GetLogger("adapt");
  ASSIGN_OR_RETURN(Setup setup, MakeSetup(config));
  const config::AdaptationConfig& ac = config.adaptation();
  ASSIGN_OR_RETURN(const Mode mode, ParseMode(ac.mode()));
  const std::string name = mode.name;
  const int64_t total = ac.updates();
  if (total < 1) return InvalidArgumentError("adaptation.updates = " + std::to_string(total) + ": must be >= 1");
  const int64_t ms = ac.source_microbatches();
  if (ms < 1) return InvalidArgumentError("adaptation.source_microbatches = " + std::to_string(ms) + ": must be >= 1");
  const config::OptimizerConfig& opt = config.optimizer();
  RETURN_IF_ERROR(AdamOf(opt).Validate());
  training::GateOptions gate_options = training::GateOptions::FromConfig(ac.gate());
  gate_options.apply_gate = mode.gate;  // "ema": every update after K_h is accepted
  RETURN_IF_ERROR(gate_options.Validate());
  const std::string& target_camera = ac.target_camera();
  if (target_camera != "predicted" && target_camera != "calibrated") {
    return InvalidArgumentError("adaptation.target_camera = \"" + target_camera +
                                "\": expected predicted or calibrated");
  }
  const bool calibrated_target = target_camera == "calibrated";
  const reliability::ReliabilityOptions rel_options =
      reliability::ReliabilityOptions::FromConfig(config.reliability());
  RETURN_IF_ERROR(rel_options.Validate());

  const std::string init = !options.init_weights.empty()
                               ? options.init_weights
                               : (setup.checkpoints / "theta0.safetensors").string();
  ASSIGN_OR_RETURN(const model::VggtConfig theta0_config, ModelConfigOfWeights(init));
  const int image_size = ImageSizeOf(config, theta0_config);
  ASSIGN_OR_RETURN(WindowDataset source,
                   LoadDatasets(config.data().source(), "data.source", config.window().frames(),
                                image_size, static_cast<int>(theta0_config.patch_size)));
  RETURN_IF_ERROR(CheckLabeled(source, "data.source"));
  WindowDataset target;
  if (mode.target) {
    if (!config.data().has_target()) return InvalidArgumentError("data.target: not set");
    google::protobuf::RepeatedPtrField<config::DatasetConfig> t;
    *t.Add() = config.data().target();
    ASSIGN_OR_RETURN(target, LoadDatasets(t, "data.target", config.window().frames(), image_size,
                                          static_cast<int>(theta0_config.patch_size)));
    target.DropGroundTruth();  // the adaptation never sees target labels
    if (calibrated_target) {
      for (int64_t i = 0; i < target.size(); ++i) {
        if (!target.window(i).intrinsics.defined()) {
          return InvalidArgumentError(
              "adaptation.target_camera = \"calibrated\": target window " +
              target.window(i).sequence + "@" + std::to_string(target.window(i).start) +
              " has no pinhole calibration (camera_intrinsics.txt)");
        }
      }
    }
  }

  // Student, teacher (copies of Theta_0 with the same fresh adapters) and the frozen reference.
  const model::LoraOptions lora = LoraOf(config, theta0_config);
  ASSIGN_OR_RETURN(std::shared_ptr<Vggt> student, model::LoadVggt(init, at::kFloat, theta0_config));
  RETURN_IF_ERROR(model::ApplyLora(*student, lora, config.seed()));
  RETURN_IF_ERROR(model::FreezeForAdaptation(*student));
  student->to(setup.device);
  student->train();
  std::shared_ptr<Vggt> teacher, reference;
  if (mode.target) {
    ASSIGN_OR_RETURN(teacher, model::LoadVggt(init, at::kFloat, theta0_config));
    RETURN_IF_ERROR(model::ApplyLora(*teacher, lora, config.seed()));
    ASSIGN_OR_RETURN(reference, model::LoadVggt(init, at::kFloat, theta0_config));
    for (auto* m : {teacher.get(), reference.get()}) {
      for (auto& p : m->parameters()) p.set_requires_grad(false);
      m->to(setup.device);
      m->eval();
    }
  }
  const NamedTensors trainable = model::NamedTrainableParameters(*student);
  const std::vector<at::Tensor> source_branch = model::TrainableParameters(*student);
  const std::vector<at::Tensor> target_branch = model::TargetBranchParameters(*student);
  const NamedTensors teacher_trainable =
      teacher ? model::NamedTrainableParameters(*teacher) : NamedTensors{};
  training::AdamW adam(trainable, AdamOf(opt));
  training::TeacherGate gate(gate_options);

  TrainResult result;
  result.name = name;
  result.state_path = (setup.checkpoints / (name + ".state.safetensors")).string();
  result.log_path = (setup.logs / (name + ".jsonl")).string();
  const std::string fingerprint = Fingerprint(config, name) + ":" + init;
  int64_t first = 0;
  if (options.resume) {
    ASSIGN_OR_RETURN(std::optional<StateFile> state, ReadState(result.state_path, fingerprint));
    if (state) {
      RETURN_IF_ERROR(RestoreParameters(AllParameters(*student), state->tensors, "student.",
                                        result.state_path));
      RETURN_IF_ERROR(adam.LoadState(WithPrefix(state->tensors, "adam.")));
      if (teacher) {
        RETURN_IF_ERROR(RestoreParameters(teacher_trainable, state->tensors, "teacher.",
                                          result.state_path));
        auto g = nlohmann::json::parse(state->metadata["gate"], nullptr, false);
        if (g.is_discarded()) return DataLossError(result.state_path + ": bad 'gate' metadata");
        RETURN_IF_ERROR(gate.Restore({g["last_update"].get<int64_t>(),
                                      g["teacher_version"].get<int64_t>(),
                                      g["accepted"].get<int64_t>(), g["rejected"].get<int64_t>()}));
      }
      first = state->update;
      log->info("resume state={} update={}", result.state_path, first);
    }
  }
  // A resumed teacher's gate must be at the state file's update (a fresh gate starts at 0).
  if (teacher && first > 0 && gate.last_update() != first) {
    return DataLossError(result.state_path + ": gate state is at update " +
                         std::to_string(gate.last_update()) + ", the state file at " +
                         std::to_string(first));
  }
  result.resumed_from = first;
  result.updates_done = first;  // a finished run started again does no update
  ASSIGN_OR_RETURN(RunLog run_log, RunLog::Open(result.log_path, first));
  log->info("adapt mode={} init={} source_windows={} target_windows={} updates={} M_s={} K_h={} "
            "peak_lr={} lora_rank={} lora_blocks={} target_camera={} device={}",
            name, init, source.size(), target.size(), total, ms, gate_options.hold_updates,
            opt.peak_lr(), lora.rank, lora.last_global_blocks, target_camera,
            config.run().device());

  // The reference is frozen: its depth per target window is computed once.
  std::map<int64_t, at::Tensor> reference_depth;
  Progress progress("adapt[" + name + "]", first, total);
  const int64_t every = std::max(1, config.run().checkpoint_every());
  for (int64_t k = first + 1; k <= total; ++k) {
    const double lr = training::LearningRate(k, total, opt.peak_lr(), opt.warmup_updates());
    const double lambda_t =
        training::LambdaT(k, gate_options.hold_updates, ac.lambda_t_start(), ac.lambda_t_end());
    nlohmann::json j = {{"stage", "adapt"}, {"mode", name}, {"update", k}, {"lr", lr}};
    adam.ZeroGrad();
    // Source terms: (1/M_s) sum_v L_src^(v) -> {LoRA, cam, depth, point}.
    double l_src = 0;
    std::vector<int64_t> source_windows;
    for (int64_t v = 0; v < ms; ++v) {
      const int64_t index = SampleIndex(config.seed(), kSourceStream, k, v, source.size());
      source_windows.push_back(index);
      ASSIGN_OR_RETURN(auto losses, SourceLoss(*student, source.window(index), setup.device,
                                               config.source().normalize_scale()));
      const at::Tensor objective = losses.at("objective") / static_cast<double>(ms);
      l_src += Item(objective);
      RETURN_IF_ERROR(model::AccumulateGradients(objective, source_branch));
    }
    j["source_windows"] = source_windows;
    j["l_src"] = l_src;
    double loss = l_src;
    if (mode.target) {
      const int64_t ti = SampleIndex(config.seed(), kTargetStream, k, 0, target.size());
      const data::WindowTensors& tw = target.window(ti);
      j["target_window"] = ti;
      const at::Tensor images = tw.images.to(setup.device);
      // Teacher prediction and its reliability terms (no gradient).
      reliability::WindowGeometry geometry;
      {
        c10::NoGradGuard no_grad;
        ASSIGN_OR_RETURN(Prediction tp, Predict(*teacher, tw, setup.device));
        geometry.depth = tp.depth;
        geometry.depth_conf = tp.out.depth_conf.squeeze(0);
        geometry.extrinsics = tp.out.extrinsics.squeeze(0);
        geometry.intrinsics = calibrated_target ? tw.intrinsics.to(setup.device)
                                                : tp.out.intrinsics.squeeze(0);
        if (reference_depth.count(ti) == 0) {
          ASSIGN_OR_RETURN(Prediction rp, Predict(*reference, tw, setup.device));
          reference_depth[ti] = rp.depth;
        }
      }
      const at::Tensor& ref_depth = reference_depth.at(ti);
      ASSIGN_OR_RETURN(Prediction sp, Predict(*student, tw, setup.device));
      // C_geo's first clause (METHOD.md §5): a teacher with non-finite or non-positive outputs
      // (e.g. a collapsed field of view early in training) supervises nothing: w = 0.
      const bool teacher_finite =
          at::isfinite(geometry.depth).all().item<bool>() &&
          (geometry.depth > 0).all().item<bool>() &&
          at::isfinite(geometry.extrinsics).all().item<bool>() &&
          at::isfinite(geometry.intrinsics).all().item<bool>() &&
          (geometry.intrinsics.select(-1, 0).select(-1, 0) > 0).all().item<bool>() &&
          (geometry.intrinsics.select(-1, 1).select(-1, 1) > 0).all().item<bool>();
      reliability::TeacherReliability tr;
      reliability::Reliability rel;
      at::Tensor w;
      if (teacher_finite) {
        ASSIGN_OR_RETURN(tr, reliability::ComputeTeacherReliability(images, geometry, rel_options));
        ASSIGN_OR_RETURN(rel, reliability::CombineWithStudent(tr, sp.depth.detach(), rel_options));
        // The weights of this mode (Table II progression).
        c10::NoGradGuard no_grad;
        if (mode.w_pix) {
          w = rel.weights;
        } else {
          w = tr.mask.to(tr.transferred_depth.scalar_type());
          if (mode.w_pair) w = w * tr.w_pair.view({-1, 1, 1});
          if (mode.w_seq && !rel.w_seq) w = at::zeros_like(w);
        }
      } else {
        const int64_t s = geometry.depth.size(0);
        tr.pairs = geometry::AllDirectedPairs(s);
        const int64_t pairs = s * (s - 1);
        const auto hw = geometry.depth.sizes().slice(1);
        tr.pixels = at::zeros({pairs, hw[0], hw[1], 2}, geometry.depth.options());
        tr.transferred_depth = at::zeros({pairs, hw[0], hw[1]}, geometry.depth.options());
        tr.mask = at::zeros({pairs, hw[0], hw[1]}, geometry.depth.options().dtype(at::kBool));
        w = at::zeros({pairs, hw[0], hw[1]}, geometry.depth.options());
        rel.w_seq = false;
        rel.rho_n = std::numeric_limits<double>::quiet_NaN();
        rel.reason = "teacher output not finite or not positive";
      }
      const double s_k = w.mean().item<double>();
      geometry::CrossViewTransfer transfer;
      transfer.pairs = tr.pairs;
      transfer.pixels = tr.pixels;
      transfer.depth = tr.transferred_depth;
      transfer.valid = tr.mask;
      ASSIGN_OR_RETURN(training::CrossViewLoss cv,
                       training::ComputeCrossViewLoss(sp.depth, transfer, w));
      ASSIGN_OR_RETURN(at::Tensor l_anc, training::ComputeAnchorLoss(sp.depth, ref_depth, {}));
      const at::Tensor l_tgt = lambda_t * (cv.loss + ac.lambda_anc() * l_anc);
      RETURN_IF_ERROR(model::AccumulateGradients(l_tgt, target_branch));
      loss += Item(l_tgt);
      adam.Step(lr);
      // Gate: after the update, S_k and Delta_scale of the post-update student.
      double delta_scale = std::numeric_limits<double>::quiet_NaN();
      if (k > gate_options.hold_updates) {
        c10::NoGradGuard no_grad;
        ASSIGN_OR_RETURN(Prediction post, Predict(*student, tw, setup.device));
        ASSIGN_OR_RETURN(delta_scale, training::ScaleDrift(post.depth, ref_depth, {}));
      }
      const training::GateDecision d = gate.Decide(k, s_k, delta_scale);
      if (d.action == training::GateAction::kSync) {
        RETURN_IF_ERROR(training::CopyInto(teacher_trainable, trainable));
      } else if (d.action == training::GateAction::kAccept) {
        RETURN_IF_ERROR(
            training::EmaUpdate(teacher_trainable, trainable, gate_options.ema_momentum));
      }
      j["l_cv"] = Item(cv.loss);
      j["l_anc"] = Item(l_anc);
      j["lambda_t"] = lambda_t;
      j["s_k"] = s_k;
      j["delta_scale"] = std::isfinite(delta_scale) ? nlohmann::json(delta_scale) : nlohmann::json();
      j["w_seq"] = rel.w_seq;
      j["rho_n"] = std::isfinite(rel.rho_n) ? nlohmann::json(rel.rho_n) : nlohmann::json();
      if (!rel.reason.empty()) j["w_seq_reason"] = rel.reason;
      j["action"] = training::GateActionName(d.action);
      j["q"] = d.q;
      j["accepted"] = d.accepted;
      j["rejected"] = d.rejected;
      j["teacher_version"] = d.teacher_version;
      progress.Update(k, fmt::format("loss {:.4f} L_cv {:.4f} S_k {:.3f} {} acc {}/{} v{}", loss,
                                     Item(cv.loss), s_k, training::GateActionName(d.action),
                                     d.accepted, d.accepted + d.rejected, d.teacher_version));
    } else {
      adam.Step(lr);
      progress.Update(k, fmt::format("loss {:.4f}", loss));
    }
    j["loss"] = loss;
    RETURN_IF_ERROR(run_log.Write(j));
    result.final_loss = loss;
    const bool stop = options.stop_after > 0 && k >= options.stop_after;
    if (k % every == 0 || k == total || stop) {
      RETURN_IF_ERROR(WriteState(result.state_path, k, fingerprint, AllParameters(*student), adam,
                                 teacher_trainable,
                                 teacher ? std::optional<training::GateState>(gate.State())
                                         : std::nullopt));
    }
    result.updates_done = k;
    if (stop && k < total) {
      log->info("stopped after update {} (state {})", k, result.state_path);
      break;
    }
  }
  result.accepted = gate.accepted();
  result.rejected = gate.rejected();
  result.teacher_version = gate.teacher_version();
  result.seconds = progress.Elapsed();
  if (result.updates_done < total) return result;
  result.weights_path = (setup.checkpoints / (name + ".safetensors")).string();
  RETURN_IF_ERROR(SaveMergedWeights(result.weights_path, *student, {{"stage", "adapt"}, {"mode", name},
                                     {"updates", std::to_string(total)}, {"init", init}}));
  log->info("adapt done mode={} weights={} updates={} accepted={} rejected={} teacher_version={} "
            "final_loss={:.5f} seconds={:.1f}",
            name, result.weights_path, total, result.accepted, result.rejected,
            result.teacher_version, result.final_loss, result.seconds);
  return result;
}

}  // namespace colon3r::pipeline
