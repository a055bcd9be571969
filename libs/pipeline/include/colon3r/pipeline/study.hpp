// `colon3r study`: Tables I and II of the paper over seeds, with intervals (docs/reproducing.md).
//
// For each seed: stage 1 once (Theta_0), then every requested stage-2 mode from it; Theta_0 and
// every mode are evaluated on every held-out set of `study.eval`. The summary gives, per set, arm
// (theta0 and the modes) and metric, the mean / std / Student-t ci95 over seeds, and for each mode
// against source_only the paired difference over the same seeds and windows with its two-level
// bootstrap interval and the number of seeds where the mode helps (metrics/study_stats.hpp).
//
// A stage-2 setting may be chosen first (`study.select`): each candidate value runs `select.mode`
// on seed `select.seed` and is scored by the mean cross-view residual relative to the window's
// median predicted depth (CV / median depth: CV alone rewards a model that shrinks its depths) on
// `study.validation` (target
// windows of sequences neither trained on nor evaluated; their labels are dropped before scoring,
// so the choice is one a real in-vivo target allows); the value with the lowest CV is then used
// for every seed and mode. The evaluation sets never influence any setting.
//
// Files under options.out (every one written atomically):
//   seed<S>/checkpoints/, seed<S>/logs/   the runs of seed S (pipeline/trainer.hpp)
//   seed<S>/eval/<arm>/<set>.json        EvaluationToJson of one arm on one set
//   select/<i>/                          the selection runs; select/<i>/validation.json
// Resumable: a finished run (final weights present) or evaluation (its JSON present) is reused,
// an unfinished run resumes from its state file (bit for bit on the CPU with the same threads),
// so a killed study started again with the same arguments ends with the same results.
#pragma once

#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "colon3r/core/status.hpp"
#include "colon3r/metrics/study_stats.hpp"

namespace colon3r::config {
class Colon3rConfig;
}  // namespace colon3r::config

namespace colon3r::pipeline {

// The six stage-2 modes in Table II order.
const std::vector<std::string>& StudyModes();

struct StudyOptions {
  std::string out;                  // the study folder
  std::vector<uint64_t> seeds;      // empty: study.seeds of the config, else 0..4
  std::vector<std::string> modes;   // empty: study.modes of the config, else StudyModes()
};

struct StudyMetric {
  std::string metric;                // abs_rel, delta1, pointmap_l2, pointmap_p95, rpe_*, cv
  bool lower_is_better = true;
  std::vector<double> per_seed;      // the arm's mean over the set's windows, per seed
  metrics::SeedSummary summary;      // over seeds
  std::optional<metrics::PairedComparison> paired;  // against source_only (modes only)
};

struct StudyArm {
  std::string arm;                   // "pretrained" (model.weights, zero-shot), "theta0", a mode
  std::vector<StudyMetric> metrics;
};

struct StudySet {
  std::string name, role, root;      // role: "source" or "target"
  int64_t windows = 0;
  bool ground_truth = false;
  std::vector<StudyArm> arms;        // [pretrained,] theta0, then the modes in the requested order
};

struct StudySelectionRecord {
  bool used = false;
  std::string field, mode, split;    // split: the validation root
  uint64_t seed = 0;
  int64_t windows = 0;
  std::vector<std::string> values;
  std::vector<double> validation_cv; // per value: mean CV / median predicted depth
  std::string chosen;
};

struct StudySummary {
  std::string config_path;
  std::vector<uint64_t> seeds;
  std::vector<std::string> modes;
  std::vector<StudySet> sets;
  StudySelectionRecord selection;
  std::map<uint64_t, std::string> gate_logs;  // seed -> logs/colon3r.jsonl (when colon3r ran)
  int resamples = 0;
  double tau_sup = 0, tau_scale = 0;  // the gate's thresholds (for the gate-trace plots)
  int64_t hold_updates = 0;
  double seconds = 0;
};

// Runs (or resumes) the study. InvalidArgument for an unknown mode, a study without source_only
// among its modes (the paired baseline), no study.eval set, or a selection value the config
// refuses; the errors of training and evaluation with seed, arm and set as context.
Result<StudySummary> RunStudy(const config::Colon3rConfig& config, const std::string& config_path,
                              const StudyOptions& options);

// study.json: {"config", "seeds", "modes", "selection", "sets": [{name, role, root, windows,
// ground_truth}], "results": {<set>: {<arm>: {<metric>: {mean, std, ci95, n, per_seed,
// [paired_diff, paired_ci95: [lo, hi], seeds_better, paired_windows]}}}}}; NaN as null.
std::string StudyToJson(const StudySummary& summary);

}  // namespace colon3r::pipeline
