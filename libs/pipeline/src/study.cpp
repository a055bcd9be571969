#include "colon3r/pipeline/study.hpp"

#include <fcntl.h>
#include <google/protobuf/text_format.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <memory>
#include <nlohmann/json.hpp>
#include <sstream>

#include "colon3r/adaptation/checkpointer.hpp"
#include "colon3r/adaptation/mode.hpp"
#include "colon3r/adaptation/run.hpp"
#include "colon3r/core/config.hpp"
#include "colon3r/core/file_util.hpp"
#include "colon3r/core/logging.hpp"
#include "colon3r/idl/colon3r_config.pb.h"
#include "colon3r/model/checkpoint.hpp"
#include "colon3r/pipeline/evaluation.hpp"
#include "colon3r/pipeline/trainer.hpp"

namespace colon3r::pipeline {
namespace {

namespace fs = std::filesystem;
using Json = nlohmann::json;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// The metrics a study reports, in table order, and their direction.
struct MetricSpec {
  const char* name;
  bool lower_is_better;
};
constexpr MetricSpec kMetrics[] = {{"abs_rel", true},     {"delta1", false},
                                   {"pointmap_l2", true}, {"pointmap_p95", true},
                                   {"rpe_rot_deg", true}, {"rpe_trans", true},
                                   {"cv", true}};

// One arm's per-window values on one set: metric -> values in window order.
using WindowValues = std::map<std::string, std::vector<double>>;

Json NumberOrNull(double v) { return std::isfinite(v) ? Json(v) : Json(); }

// Besides the metrics, "cv_rel" = CV / the window's median predicted depth: the cross-view
// residual in units of the scene's depth, which the selection compares (CV itself falls when a
// model merely predicts smaller depths, and L_cv with a large weight does exactly that).
WindowValues FromEvaluationJson(const Json& j) {
  WindowValues out;
  for (const auto& w : j.at("per_window")) {
    for (const MetricSpec& m : kMetrics) {
      if (!w.contains(m.name)) continue;
      const Json& v = w.at(m.name);
      out[m.name].push_back(v.is_number() ? v.get<double>() : kNaN);
    }
    double rel = kNaN;
    if (w.contains("cv") && w["cv"].is_number() && w.contains("descriptive") &&
        w["descriptive"].contains("depth_median") && w["descriptive"]["depth_median"].is_number()) {
      const double median = w["descriptive"]["depth_median"].get<double>();
      if (median > 0) rel = w["cv"].get<double>() / median;
    }
    out["cv_rel"].push_back(rel);
  }
  return out;
}

double MeanOf(const std::vector<double>& v) {
  double s = 0;
  int64_t n = 0;
  for (double x : v) {
    if (std::isfinite(x)) {
      s += x;
      ++n;
    }
  }
  return n == 0 ? kNaN : s / static_cast<double>(n);
}

// "adaptation.gate.tau_sup" + "0.02" -> "adaptation { gate { tau_sup: 0.02 } }".
std::string FieldText(const std::string& path, const std::string& value) {
  std::vector<std::string> parts;
  std::stringstream ss(path);
  for (std::string p; std::getline(ss, p, '.');) parts.push_back(p);
  std::string text = parts.back() + ": " + value;
  for (size_t i = parts.size() - 1; i-- > 0;) text = parts[i] + " { " + text + " }";
  return text;
}

Status ApplySetting(config::Colon3rConfig* config, const std::string& field,
                    const std::string& value) {
  const std::string text = FieldText(field, value);
  if (!google::protobuf::TextFormat::MergeFromString(text, config)) {
    return InvalidArgumentError("study.select: '" + text + "' is not a valid setting of the configuration");
  }
  const std::vector<FieldViolation> violations = ValidateConfig(*config);
  if (!violations.empty()) {
    return InvalidArgumentError("study.select: " + field + " = " + value + ": " +
                                violations.front().field + " " + violations.front().problem);
  }
  return OkStatus();
}

Status MakeDirectories(const std::string& path) {
  std::error_code ec;
  fs::create_directories(path, ec);
  if (ec) return IoError(path + ": cannot create the folder: " + ec.message());
  return OkStatus();
}

class Study {
 public:
  Study(const config::Colon3rConfig& config, const StudyOptions& options)
      : config_(config), options_(options), log_(GetLogger("study")) {}

  Result<StudySummary> Run(const std::string& config_path);

 private:
  config::Colon3rConfig SeedConfig(uint64_t seed, const std::string& dir) const {
    config::Colon3rConfig c = config_;
    c.set_seed(seed);
    c.mutable_run()->set_dir(dir);
    return c;
  }
  std::string SeedDir(uint64_t seed) const {
    return (fs::path(options_.out) / ("seed" + std::to_string(seed))).string();
  }
  // Stage 1 of `seed` (reused when its weights exist): the Theta_0 path.
  Result<std::string> Stage1(uint64_t seed);
  // Stage 2 of `mode` from Theta_0 into `dir` (reused when its weights exist): the weights path.
  Result<std::string> Stage2(const config::Colon3rConfig& base, const std::string& mode,
                             const std::string& dir, const std::string& theta0);
  // The evaluation of `weights` on `set` cached in `cache` (EvaluationToJson).
  Result<WindowValues> Evaluate(const std::string& weights, const std::string& set_name,
                                const config::DatasetConfig& data, bool drop_labels,
                                const std::string& cache);
  Result<data::WindowDataset*> Dataset(const std::string& name, const config::DatasetConfig& d,
                                       bool drop_labels);
  Status Select(StudySelectionRecord* record);
  Result<StudySet> SummarizeSet(int s,
                                const std::map<std::string, std::vector<WindowValues>>& values) const;
  Status AdoptSelectionRun(uint64_t seed, const std::string& mode);
  void Step(const std::string& what, bool executed);

  config::Colon3rConfig config_;  // with the selected setting once chosen
  StudyOptions options_;
  std::shared_ptr<spdlog::logger> log_;
  std::map<std::string, std::unique_ptr<data::WindowDataset>> datasets_;
  std::optional<model::VggtConfig> model_config_;  // Theta_0's, once stage 1 exists
  std::string chosen_dir_;  // the selection run of the chosen value (it is a seed's run too)
  int64_t steps_total_ = 0, steps_done_ = 0, steps_executed_ = 0;
  double executed_seconds_ = 0;
  std::chrono::steady_clock::time_point step_start_ = std::chrono::steady_clock::now();
  std::chrono::steady_clock::time_point start_ = std::chrono::steady_clock::now();
};

void Study::Step(const std::string& what, bool executed) {
  const auto now = std::chrono::steady_clock::now();
  const double took = std::chrono::duration<double>(now - step_start_).count();
  step_start_ = now;
  ++steps_done_;
  if (executed) {
    ++steps_executed_;
    executed_seconds_ += took;
  }
  const double per_step = steps_executed_ > 0 ? executed_seconds_ / steps_executed_ : 0;
  const double eta = per_step * static_cast<double>(steps_total_ - steps_done_);
  log_->info("study step {}/{} ({:.0f}%) {} {} in {:.1f} s; {:.2f} steps/min, ETA {:.0f} s",
             steps_done_, steps_total_, 100.0 * steps_done_ / std::max<int64_t>(1, steps_total_),
             what, executed ? "done" : "reused", took, per_step > 0 ? 60.0 / per_step : 0.0, eta);
}

Result<std::string> Study::Stage1(uint64_t seed) {
  const config::Colon3rConfig c = SeedConfig(seed, SeedDir(seed));
  const std::string weights = SeedDir(seed) + "/checkpoints/theta0.safetensors";
  const std::string what = "seed " + std::to_string(seed) + " stage 1";
  const bool reuse = fs::exists(weights);
  if (!reuse) {
    auto r = TrainSource(c);
    if (!r.ok()) return r.status().WithContext("study " + what);
  }
  if (!model_config_) {
    ASSIGN_OR_RETURN(model_config_, adaptation::ModelConfigOfWeights(weights));
  }
  Step(what, !reuse);
  return weights;
}

Result<std::string> Study::Stage2(const config::Colon3rConfig& base, const std::string& mode,
                                  const std::string& dir, const std::string& theta0) {
  config::Colon3rConfig c = base;
  c.mutable_run()->set_dir(dir);
  c.mutable_adaptation()->set_mode(mode);
  const std::string weights = dir + "/checkpoints/" + AdaptationRunName(mode) + ".safetensors";
  const std::string what = "seed " + std::to_string(c.seed()) + " " + mode + " (" + dir + ")";
  if (fs::exists(weights)) {
    Step(what, false);
    return weights;
  }
  TrainOptions o;
  o.init_weights = theta0;
  auto r = Adapt(c, o);
  if (!r.ok()) return r.status().WithContext("study " + what);
  Step(what, true);
  return r->weights_path;
}

Result<data::WindowDataset*> Study::Dataset(const std::string& name,
                                            const config::DatasetConfig& d, bool drop_labels) {
  auto it = datasets_.find(name);
  if (it != datasets_.end()) return it->second.get();
  // The model's input size and patch (every arm of a study shares Theta_0's architecture).
  if (!model_config_) return InternalError("study: a dataset was needed before stage 1 ran");
  const model::VggtConfig& mc = *model_config_;
  google::protobuf::RepeatedPtrField<config::DatasetConfig> sets;
  *sets.Add() = d;
  ASSIGN_OR_RETURN(data::WindowDataset set,
                   adaptation::LoadDatasets(sets, name, config_.window().frames(),
                                            adaptation::ImageSizeOf(config_, mc),
                                            static_cast<int>(mc.patch_size)));
  if (drop_labels) set.DropGroundTruth();
  auto owned = std::make_unique<data::WindowDataset>(std::move(set));
  data::WindowDataset* p = owned.get();
  datasets_.emplace(name, std::move(owned));
  return p;
}

Result<WindowValues> Study::Evaluate(const std::string& weights, const std::string& set_name,
                                     const config::DatasetConfig& data, bool drop_labels,
                                     const std::string& cache) {
  if (fs::exists(cache)) {
    ASSIGN_OR_RETURN(const std::string text, ReadFileToString(cache));
    const Json j = Json::parse(text, nullptr, false);
    if (!j.is_object() || !j.contains("per_window") || !j["per_window"].is_array()) {
      return DataLossError(cache + ": not an evaluation JSON (no per_window array); delete it to "
                           "evaluate again");
    }
    Step("eval " + cache, false);
    return FromEvaluationJson(j);
  }
  ASSIGN_OR_RETURN(data::WindowDataset * set, Dataset(set_name, data, drop_labels));
  auto model = model::LoadVggt(weights, at::kFloat);
  if (!model.ok()) return model.status().WithContext("study: " + weights);
  EvalOptions eval;
  eval.device = config_.run().device().rfind("cuda", 0) == 0 ? "cuda" : "cpu";
  auto result = pipeline::Evaluate(**model, *set, eval);
  if (!result.ok()) return result.status().WithContext("study: " + weights + " on " + set_name);
  const std::string json = EvaluationToJson(*result);
  RETURN_IF_ERROR(WriteFileAtomically(cache, json));
  Step("eval " + cache, true);
  return FromEvaluationJson(Json::parse(json));
}

// The selection run of the chosen value is exactly the run of (select.seed, select.mode) with
// the chosen setting (same configuration but for run.dir, same Theta_0): its weights and log are
// copied into the seed's folder instead of training it again.
Status Study::AdoptSelectionRun(uint64_t seed, const std::string& mode) {
  if (chosen_dir_.empty()) return OkStatus();
  const std::string name = AdaptationRunName(mode);
  const std::string weights = "/checkpoints/" + name + ".safetensors";
  const std::string log = "/logs/" + name + ".jsonl";
  const std::string to = SeedDir(seed);
  if (fs::exists(to + weights) || !fs::exists(chosen_dir_ + weights)) return OkStatus();
  RETURN_IF_ERROR(MakeDirectories(to + "/checkpoints"));
  RETURN_IF_ERROR(MakeDirectories(to + "/logs"));
  for (const std::string& file : {log, weights}) {  // the weights last: they mark the run done
    ASSIGN_OR_RETURN(const std::string bytes, ReadFileToString(chosen_dir_ + file));
    RETURN_IF_ERROR(WriteFileAtomically(to + file, bytes));
  }
  log_->info("study seed {} {}: the selection run {} (chosen value) is this run", seed, mode,
             chosen_dir_);
  return OkStatus();
}

Status Study::Select(StudySelectionRecord* record) {
  const config::StudySelection& sel = config_.study().select();
  const uint64_t seed = sel.seed();
  // Two studies of disjoint seeds into one folder choose once: the second waits for the first's
  // selection runs and then reuses them.
  RETURN_IF_ERROR(MakeDirectories(options_.out + "/select"));
  const std::string lock_path = options_.out + "/select/.lock";
  const int lock = open(lock_path.c_str(), O_CREAT | O_RDWR | O_CLOEXEC, 0600);
  if (lock < 0) return IoError(lock_path + ": cannot open the selection lock", errno);
  struct Unlock {
    int fd;
    ~Unlock() { close(fd); }
  } unlock{lock};
  if (flock(lock, LOCK_EX) != 0) return IoError(lock_path + ": cannot lock", errno);
  record->used = true;
  record->field = sel.field();
  record->mode = sel.mode();
  record->split = config_.study().validation().root();
  record->seed = seed;
  record->values.assign(sel.values().begin(), sel.values().end());
  ASSIGN_OR_RETURN(const std::string theta0, Stage1(seed));
  double best = std::numeric_limits<double>::infinity();
  for (size_t i = 0; i < record->values.size(); ++i) {
    config::Colon3rConfig c = SeedConfig(seed, "");
    RETURN_IF_ERROR(ApplySetting(&c, sel.field(), record->values[i]));
    const std::string dir = options_.out + "/select/" + std::to_string(i);
    ASSIGN_OR_RETURN(const std::string weights, Stage2(c, sel.mode(), dir, theta0));
    ASSIGN_OR_RETURN(const WindowValues v,
                     Evaluate(weights, "study.validation", config_.study().validation(),
                              /*drop_labels=*/true, dir + "/validation.json"));
    const auto cv = v.find("cv_rel");
    if (cv == v.end()) return InternalError("study.validation: no CV computed");
    record->windows = static_cast<int64_t>(cv->second.size());
    const double mean = MeanOf(cv->second);
    record->validation_cv.push_back(mean);
    log_->info("study select {} = {}: validation CV / median depth {:.5f} ({} windows of {})",
               sel.field(),
               record->values[i], mean, record->windows, record->split);
    if (std::isfinite(mean) && mean < best) {
      best = mean;
      record->chosen = record->values[i];
      chosen_dir_ = dir;
    }
  }
  if (record->chosen.empty()) {
    return FailedPreconditionError("study.select: no candidate of " + sel.field() +
                                   " has a finite validation CV");
  }
  log_->info("study select {} = {} (lowest validation CV, chosen on {})", sel.field(),
             record->chosen, record->split);
  return ApplySetting(&config_, sel.field(), record->chosen);
}

// Table rows of evaluation set `s` from values[arm][seed] (per-window metrics): per arm and
// metric the seeds' summary, and for each mode the paired comparison with source_only.
Result<StudySet> Study::SummarizeSet(
    int s, const std::map<std::string, std::vector<WindowValues>>& values) const {
  const config::StudyEvalSet& set = config_.study().eval(s);
  StudySet out;
  out.name = set.name();
  out.role = set.role();
  out.root = set.data().root();
  const WindowValues& first = values.at("theta0").front();
  out.windows = first.empty() ? 0 : static_cast<int64_t>(first.begin()->second.size());
  out.ground_truth = first.count("abs_rel") > 0;
  std::vector<std::string> arm_names;
  if (!config_.model().weights().empty()) arm_names.push_back("pretrained");
  arm_names.push_back("theta0");
  arm_names.insert(arm_names.end(), options_.modes.begin(), options_.modes.end());
  for (const std::string& arm : arm_names) {
    StudyArm a;
    a.arm = arm;
    for (const MetricSpec& m : kMetrics) {
      if (first.count(m.name) == 0) continue;
      StudyMetric sm;
      sm.metric = m.name;
      sm.lower_is_better = m.lower_is_better;
      std::vector<std::vector<double>> mine, base;
      for (size_t i = 0; i < options_.seeds.size(); ++i) {
        const auto& v = values.at(arm)[i].at(m.name);
        sm.per_seed.push_back(MeanOf(v));
        mine.push_back(v);
        base.push_back(values.at("source_only")[i].at(m.name));
      }
      sm.summary = metrics::SummarizeSeeds(sm.per_seed);
      if (arm != "pretrained" && arm != "theta0" && arm != "source_only") {
        metrics::PairedOptions po;
        po.lower_is_better = m.lower_is_better;
        po.resamples = config_.study().bootstrap_resamples();
        auto p = metrics::ComparePaired(mine, base, po);
        if (!p.ok()) {
          return p.status().WithContext("study: " + arm + " vs source_only, " + m.name +
                                        " on " + set.name());
        }
        sm.paired = *p;
      }
      a.metrics.push_back(std::move(sm));
    }
    out.arms.push_back(std::move(a));
  }
  return out;
}

Result<StudySummary> Study::Run(const std::string& config_path) {
  StudySummary summary;
  summary.config_path = config_path;
  const config::StudyConfig& st = config_.study();
  if (options_.seeds.empty()) options_.seeds.assign(st.seeds().begin(), st.seeds().end());
  if (options_.seeds.empty()) options_.seeds = {0, 1, 2, 3, 4};
  if (options_.modes.empty()) options_.modes.assign(st.modes().begin(), st.modes().end());
  if (options_.modes.empty()) options_.modes = StudyModes();
  for (const std::string& m : options_.modes) {
    if (auto parsed = adaptation::ParseAdaptationMode(m); !parsed.ok()) {
      return parsed.status().WithContext("--modes");
    }
  }
  if (std::find(options_.modes.begin(), options_.modes.end(), "source_only") ==
      options_.modes.end()) {
    return InvalidArgumentError(
        "--modes: must include source_only (the baseline every mode is paired with)");
  }
  // source_only first: the baseline's runs and evaluations exist before any comparison.
  std::stable_partition(options_.modes.begin(), options_.modes.end(),
                        [](const std::string& m) { return m == "source_only"; });
  if (st.eval_size() == 0) {
    return InvalidArgumentError("study.eval: no held-out evaluation set configured");
  }
  summary.seeds = options_.seeds;
  summary.modes = options_.modes;
  summary.resamples = st.bootstrap_resamples();
  const int64_t seeds = static_cast<int64_t>(options_.seeds.size());
  const int64_t arms = (config_.model().weights().empty() ? 1 : 2) +
                       static_cast<int64_t>(options_.modes.size());
  steps_total_ = seeds * arms + seeds * arms * st.eval_size();
  if (st.has_select()) steps_total_ += 2 * st.select().values_size() + 1;
  log_->info("study out={} seeds={} modes={} sets={} steps={}", options_.out, seeds,
             options_.modes.size(), st.eval_size(), steps_total_);
  RETURN_IF_ERROR(MakeDirectories(options_.out));
  // Stage 1 of every seed first: it does not depend on the selection, so a second study of other
  // seeds into the same folder trains meanwhile instead of waiting for the selection lock.
  steps_total_ += seeds;
  for (uint64_t seed : options_.seeds) RETURN_IF_ERROR(Stage1(seed).status());
  if (st.has_select()) RETURN_IF_ERROR(Select(&summary.selection));

  // values[set][arm][seed]
  std::vector<std::map<std::string, std::vector<WindowValues>>> values(st.eval_size());
  for (uint64_t seed : options_.seeds) {
    ASSIGN_OR_RETURN(const std::string theta0, Stage1(seed));
    std::vector<std::pair<std::string, std::string>> weights;
    // With pretrained weights (the official checkpoint), the zero-shot model is Table I's first
    // row; it does not depend on the seed, but is evaluated per seed like the rest (cheap, and the
    // tables stay uniform).
    if (!config_.model().weights().empty()) weights.emplace_back("pretrained", config_.model().weights());
    weights.emplace_back("theta0", theta0);
    for (const std::string& mode : options_.modes) {
      if (st.has_select() && seed == st.select().seed() && mode == st.select().mode()) {
        RETURN_IF_ERROR(AdoptSelectionRun(seed, mode));
      }
      ASSIGN_OR_RETURN(std::string w,
                       Stage2(SeedConfig(seed, SeedDir(seed)), mode, SeedDir(seed), theta0));
      weights.emplace_back(mode, std::move(w));
    }
    if (std::find(options_.modes.begin(), options_.modes.end(), "colon3r") !=
        options_.modes.end()) {
      summary.gate_logs[seed] = SeedDir(seed) + "/logs/colon3r.jsonl";
    }
    for (int s = 0; s < st.eval_size(); ++s) {
      const config::StudyEvalSet& set = st.eval(s);
      for (const auto& [arm, w] : weights) {
        const std::string cache = SeedDir(seed) + "/eval/" + arm + "/" + set.name() + ".json";
        RETURN_IF_ERROR(MakeDirectories(fs::path(cache).parent_path().string()));
        ASSIGN_OR_RETURN(WindowValues v,
                         Evaluate(w, "study.eval[" + set.name() + "]", set.data(), false, cache));
        values[s][arm].push_back(std::move(v));
      }
    }
  }

  for (int s = 0; s < st.eval_size(); ++s) {
    ASSIGN_OR_RETURN(StudySet out, SummarizeSet(s, values[s]));
    summary.sets.push_back(std::move(out));
  }
  summary.tau_sup = config_.adaptation().gate().tau_sup();
  summary.tau_scale = config_.adaptation().gate().tau_scale();
  summary.hold_updates = config_.adaptation().gate().hold_updates();
  summary.seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  return summary;
}

}  // namespace

const std::vector<std::string>& StudyModes() {
  static const std::vector<std::string> modes = {"source_only", "ema",  "gated_ema",
                                                 "sequence",    "pair", "colon3r"};
  return modes;
}

Result<StudySummary> RunStudy(const config::Colon3rConfig& config, const std::string& config_path,
                              const StudyOptions& options) {
  if (options.out.empty()) return InvalidArgumentError("--out: the study folder is required");
  Study study(config, options);
  return study.Run(config_path);
}

std::string StudyToJson(const StudySummary& s) {
  Json j;
  j["config"] = s.config_path;
  j["seeds"] = s.seeds;
  j["modes"] = s.modes;
  j["bootstrap_resamples"] = s.resamples;
  if (s.selection.used) {
    Json cv = Json::array();
    for (double v : s.selection.validation_cv) cv.push_back(NumberOrNull(v));
    j["selection"] = {{"field", s.selection.field},
                      {"values", s.selection.values},
                      {"validation_cv_rel", cv},
                      {"chosen", s.selection.chosen},
                      {"chosen_on", "study.validation: " + s.selection.split},
                      {"criterion", "lowest mean CV / median predicted depth (label-free, "
                                    "scale-free), mode " + s.selection.mode +
                                        ", seed " + std::to_string(s.selection.seed)},
                      {"validation_windows", s.selection.windows}};
  } else {
    j["selection"] = nullptr;
  }
  j["sets"] = Json::array();
  j["results"] = Json::object();
  for (const StudySet& set : s.sets) {
    j["sets"].push_back({{"name", set.name},
                         {"role", set.role},
                         {"root", set.root},
                         {"windows", set.windows},
                         {"ground_truth", set.ground_truth}});
    Json& r = j["results"][set.name];
    for (const StudyArm& arm : set.arms) {
      for (const StudyMetric& m : arm.metrics) {
        Json per_seed = Json::array();
        for (double v : m.per_seed) per_seed.push_back(NumberOrNull(v));
        Json e = {{"mean", NumberOrNull(m.summary.mean)},
                  {"std", NumberOrNull(m.summary.std)},
                  {"ci95", NumberOrNull(m.summary.ci95)},
                  {"n", m.summary.n},
                  {"per_seed", per_seed},
                  {"lower_is_better", m.lower_is_better}};
        if (m.paired) {
          e["paired_diff"] = NumberOrNull(m.paired->diff);
          e["paired_ci95"] = {NumberOrNull(m.paired->ci95_lo), NumberOrNull(m.paired->ci95_hi)};
          e["seeds_better"] = m.paired->seeds_better;
          e["paired_windows"] = m.paired->windows;
        }
        r[arm.arm][m.metric] = std::move(e);
      }
    }
  }
  return j.dump(2) + "\n";
}

}  // namespace colon3r::pipeline
