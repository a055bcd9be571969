// The evaluation report of METHOD.md §6: per-window metric rows, their average over windows and
// per-sequence rows, printed as a Markdown table and as JSON. No LibTorch here.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "colon3r/core/status.hpp"
#include "colon3r/metrics/cross_view_residual.hpp"
#include "colon3r/metrics/depth_metrics.hpp"
#include "colon3r/metrics/pointmap_metrics.hpp"
#include "colon3r/metrics/pose_metrics.hpp"

namespace colon3r::metrics {

// The metrics of one window (or a mean of windows). A metric is absent when it was not computed:
// benchmark windows (C3VD, SimCol3D) have the six ground-truth metrics and optionally cv; in-vivo
// windows have only cv. JSON keys are the member names.
struct MetricValues {
  std::optional<double> abs_rel;       // depth AbsRel
  std::optional<double> delta1;        // depth delta_1, fraction in [0,1]
  std::optional<double> pointmap_l2;   // normalised pointmap mean L2
  std::optional<double> pointmap_p95;  // normalised pointmap 95th-percentile L2
  std::optional<double> rpe_rot_deg;   // RPE rotation, degrees
  std::optional<double> rpe_trans;     // RPE translation, cm
  std::optional<double> cv;            // unweighted cross-view residual, depth unit

  // The six ground-truth metrics, and cv when given.
  static MetricValues FromGroundTruth(const DepthMetrics& depth, const PointmapMetrics& pointmap,
                                      const PoseMetrics& pose,
                                      const std::optional<CrossViewResidual>& cv = std::nullopt);
};

// {"abs_rel": ..., "delta1": ...}: exactly the present metrics, in the member order above, each a
// number printed with the shortest decimal form that round-trips the double exactly; a non-finite
// value is written as null (JSON has no NaN). `indent` < 0 prints one line.
std::string ToJson(const MetricValues& values, int indent = -1);

// `value` with `precision` decimals ("%.*f"); "nan", "inf", "-inf" spelled out.
std::string FormatNumber(double value, int precision = 4);

// A one-row Markdown table of the present metrics (header AbsRel | delta_1 | L2 | p95 |
// RPE-rot (deg) | RPE-trans | CV), values with `precision` decimals.
std::string ToMarkdown(const MetricValues& values, int precision = 4);

struct WindowMetrics {
  std::string window_id;  // unique within its sequence, e.g. "0003" or "c1_t4_b_0003"
  std::string sequence;   // e.g. "cecum_t1_a", "O2", "invivo_07"
  MetricValues values;
};

struct SequenceRow {
  std::string sequence;
  int64_t windows = 0;
  MetricValues mean;  // mean of each metric over this sequence's windows
};

// Accumulates per-window rows. Every metric is averaged over windows with equal weight (a window's
// metrics are already pooled over its pixels / pairs). Not thread-safe.
class MetricsTable {
 public:
  // Appends a row. InvalidArgument when window_id is empty, when (sequence, window_id) was added
  // before, when the row has no metric, or when the set of present metrics differs from the first
  // row's (averages would cover different windows otherwise); the message names the window.
  Status Add(WindowMetrics window);

  int64_t size() const { return static_cast<int64_t>(windows_.size()); }
  bool empty() const { return windows_.empty(); }
  const std::vector<WindowMetrics>& windows() const { return windows_; }

  // Mean of every present metric over all windows. FailedPrecondition when the table is empty.
  Result<MetricValues> Average() const;
  // One row per sequence, in order of first appearance.
  std::vector<SequenceRow> PerSequence() const;

  // | sequence | windows | <metrics...> | with one row per sequence, then a final "all" row.
  // An empty table prints the header only.
  std::string ToMarkdown(int precision = 4) const;
  // {"abs_rel": <mean>, ..., "cv": <mean, only when computed>, "windows": N,
  //  "sequences": [{"sequence": s, "windows": n, "abs_rel": ..., ...}, ...],
  //  "per_window": [{"window": id, "sequence": s, "abs_rel": ..., ...}, ...]}
  // Numbers round-trip exactly (shortest exact decimal form); non-finite values are null.
  std::string ToJson(int indent = 2) const;

 private:
  std::vector<WindowMetrics> windows_;
};

}  // namespace colon3r::metrics
