// Metrics in the Prometheus text exposition format, version 0.0.4
// (https://prometheus.io/docs/instrumenting/exposition_formats/): what a service's /metrics
// endpoint serves (the gate's dashboard, services/gate/dashboard.hpp).
//
// A family renders as
//   # HELP colon3r_gate_actions_total Gate decisions by action.
//   # TYPE colon3r_gate_actions_total counter
//   colon3r_gate_actions_total{action="hold"} 3
// HELP before TYPE before the samples, every family once, in the order given. A family without
// samples still gets its HELP and TYPE lines (a metric that exists but has no value yet).
//
// Names follow Prometheus' conventions as `promtool check metrics` lints them: snake_case
// [a-z_][a-z0-9_]* (colons are for recording rules, so refused here), base units in the name
// (`_seconds`, `_meters`, never `_ms` or `_cm`), counters end in `_total` and nothing else does.
#pragma once

#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "colon3r/core/status.hpp"

namespace colon3r::service {

// The Content-Type of a /metrics response.
inline constexpr char kPrometheusContentType[] = "text/plain; version=0.0.4; charset=utf-8";

enum class MetricType { kCounter, kGauge };

struct MetricSample {
  // (label name, label value) in output order; values are escaped on output, so any UTF-8 text
  // (a service name seen on the wire) is safe.
  std::vector<std::pair<std::string, std::string>> labels;
  double value = 0;
};

struct MetricFamily {
  std::string name;
  MetricType type = MetricType::kGauge;
  std::string help;  // one sentence; backslashes and line feeds are escaped on output
  std::vector<MetricSample> samples;
};

// The exposition text of `families`, '\n'-terminated lines. InvalidArgument naming the family
// (and the label) when a name is not snake_case as above, a label name starts with "__"
// (reserved) or is "le" / "quantile" (histogram / summary labels), a counter's name does not end
// in "_total" or a gauge's does, the help text is empty, a family name comes twice, a sample
// repeats a label name or repeats another sample's label set, or a counter value is negative or
// NaN.
Result<std::string> RenderPrometheusText(const std::vector<MetricFamily>& families);

// A label value as the format writes it between double quotes: \ -> \\, " -> \", LF -> \n.
std::string EscapeLabelValue(std::string_view value);

// A sample value: integers (|v| < 2^53) without exponent or decimals ("12", "-3"), others with
// 17 significant digits (round-trips a double), and "NaN", "+Inf", "-Inf".
std::string FormatMetricValue(double value);

}  // namespace colon3r::service
