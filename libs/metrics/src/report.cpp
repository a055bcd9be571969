#include "colon3r/metrics/report.hpp"

#include <cmath>
#include <cstdio>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <utility>

namespace colon3r::metrics {
namespace {

using Json = nlohmann::ordered_json;

struct MetricField {
  const char* key;    // JSON key
  const char* label;  // Markdown column
  std::optional<double> MetricValues::*member;
};

constexpr MetricField kFields[] = {
    {"abs_rel", "AbsRel", &MetricValues::abs_rel},
    {"delta1", "delta_1", &MetricValues::delta1},
    {"pointmap_l2", "L2", &MetricValues::pointmap_l2},
    {"pointmap_p95", "p95", &MetricValues::pointmap_p95},
    {"rpe_rot_deg", "RPE-rot (deg)", &MetricValues::rpe_rot_deg},
    {"rpe_trans", "RPE-trans", &MetricValues::rpe_trans},
    {"cv", "CV", &MetricValues::cv},
};

// Which metrics a row has, as a bit set over kFields.
unsigned PresentSet(const MetricValues& values) {
  unsigned bits = 0;
  for (size_t i = 0; i < std::size(kFields); ++i) {
    if ((values.*kFields[i].member).has_value()) bits |= 1u << i;
  }
  return bits;
}

std::string PresentNames(unsigned bits) {
  std::string out;
  for (size_t i = 0; i < std::size(kFields); ++i) {
    if (bits & (1u << i)) out += std::string(out.empty() ? "" : ",") + kFields[i].key;
  }
  return out.empty() ? "none" : out;
}

// nlohmann writes NaN and infinities as null; numbers in their shortest round-trip form.
void AddValues(const MetricValues& values, Json* json) {
  for (const MetricField& field : kFields) {
    if (const auto& v = values.*field.member) (*json)[field.key] = *v;
  }
}

std::string MarkdownHeader(const std::vector<std::string>& leading, unsigned bits) {
  std::string header = "|", rule = "|";
  for (const std::string& name : leading) {
    header += " " + name + " |";
    rule += "---|";
  }
  for (size_t i = 0; i < std::size(kFields); ++i) {
    if (!(bits & (1u << i))) continue;
    header += std::string(" ") + kFields[i].label + " |";
    rule += "---|";
  }
  return header + "\n" + rule + "\n";
}

std::string MarkdownRow(const std::vector<std::string>& leading, const MetricValues& values,
                        unsigned bits, int precision) {
  std::string row = "|";
  for (const std::string& cell : leading) row += " " + cell + " |";
  for (size_t i = 0; i < std::size(kFields); ++i) {
    if (!(bits & (1u << i))) continue;
    const auto& v = values.*kFields[i].member;
    row += " " + (v ? FormatNumber(*v, precision) : std::string("-")) + " |";
  }
  return row + "\n";
}

// Mean of each metric over `rows` (all with the same present set, as Add enforces).
MetricValues Mean(const std::vector<const WindowMetrics*>& rows) {
  MetricValues mean;
  for (const MetricField& field : kFields) {
    double sum = 0;
    int64_t count = 0;
    for (const WindowMetrics* row : rows) {
      if (const auto& v = row->values.*field.member) {
        sum += *v;
        ++count;
      }
    }
    if (count > 0) mean.*field.member = sum / static_cast<double>(count);
  }
  return mean;
}

}  // namespace

std::string FormatNumber(double value, int precision) {
  if (std::isnan(value)) return "nan";
  if (std::isinf(value)) return value > 0 ? "inf" : "-inf";
  char buffer[64];
  std::snprintf(buffer, sizeof(buffer), "%.*f", precision, value);
  return buffer;
}

MetricValues MetricValues::FromGroundTruth(const DepthMetrics& depth,
                                           const PointmapMetrics& pointmap, const PoseMetrics& pose,
                                           const std::optional<CrossViewResidual>& cv) {
  MetricValues values;
  values.abs_rel = depth.abs_rel;
  values.delta1 = depth.delta1;
  values.pointmap_l2 = pointmap.l2_mean;
  values.pointmap_p95 = pointmap.l2_p95;
  values.rpe_rot_deg = pose.rpe_rot_deg;
  values.rpe_trans = pose.rpe_trans;
  if (cv) values.cv = cv->cv;
  return values;
}

std::string ToJson(const MetricValues& values, int indent) {
  Json json = Json::object();
  AddValues(values, &json);
  return json.dump(indent);
}

std::string ToMarkdown(const MetricValues& values, int precision) {
  const unsigned bits = PresentSet(values);
  return MarkdownHeader({}, bits) + MarkdownRow({}, values, bits, precision);
}

Status MetricsTable::Add(WindowMetrics window) {
  const std::string name =
      "window '" + window.window_id + "' of sequence '" + window.sequence + "'";
  if (window.window_id.empty()) {
    return InvalidArgumentError("MetricsTable: window of sequence '" + window.sequence +
                                "' has an empty window_id");
  }
  const unsigned bits = PresentSet(window.values);
  if (bits == 0) return InvalidArgumentError("MetricsTable: " + name + " has no metric");
  if (!windows_.empty()) {
    const unsigned first = PresentSet(windows_.front().values);
    if (bits != first) {
      return InvalidArgumentError("MetricsTable: " + name + " has metrics {" + PresentNames(bits) +
                                  "}, expected {" + PresentNames(first) + "} like window '" +
                                  windows_.front().window_id + "'");
    }
  }
  for (const WindowMetrics& existing : windows_) {
    if (existing.window_id == window.window_id && existing.sequence == window.sequence) {
      return InvalidArgumentError("MetricsTable: " + name + " was already added");
    }
  }
  windows_.push_back(std::move(window));
  return OkStatus();
}

Result<MetricValues> MetricsTable::Average() const {
  if (windows_.empty()) return FailedPreconditionError("MetricsTable: no window to average");
  std::vector<const WindowMetrics*> rows;
  for (const WindowMetrics& w : windows_) rows.push_back(&w);
  return Mean(rows);
}

std::vector<SequenceRow> MetricsTable::PerSequence() const {
  std::vector<std::string> order;
  std::map<std::string, std::vector<const WindowMetrics*>> by_sequence;
  for (const WindowMetrics& w : windows_) {
    auto& rows = by_sequence[w.sequence];
    if (rows.empty()) order.push_back(w.sequence);
    rows.push_back(&w);
  }
  std::vector<SequenceRow> out;
  for (const std::string& sequence : order) {
    const auto& rows = by_sequence.at(sequence);
    out.push_back({sequence, static_cast<int64_t>(rows.size()), Mean(rows)});
  }
  return out;
}

std::string MetricsTable::ToMarkdown(int precision) const {
  const unsigned bits = windows_.empty() ? 0u : PresentSet(windows_.front().values);
  std::string out = MarkdownHeader({"sequence", "windows"}, bits);
  if (windows_.empty()) return out;
  for (const SequenceRow& row : PerSequence()) {
    out += MarkdownRow({row.sequence, std::to_string(row.windows)}, row.mean, bits, precision);
  }
  out += MarkdownRow({"all", std::to_string(windows_.size())}, *Average(), bits, precision);
  return out;
}

std::string MetricsTable::ToJson(int indent) const {
  Json json = Json::object();
  if (!windows_.empty()) AddValues(*Average(), &json);
  json["windows"] = windows_.size();
  Json sequences = Json::array();
  for (const SequenceRow& row : PerSequence()) {
    Json entry = Json::object();
    entry["sequence"] = row.sequence;
    entry["windows"] = row.windows;
    AddValues(row.mean, &entry);
    sequences.push_back(std::move(entry));
  }
  json["sequences"] = std::move(sequences);
  Json per_window = Json::array();
  for (const WindowMetrics& w : windows_) {
    Json entry = Json::object();
    entry["window"] = w.window_id;
    entry["sequence"] = w.sequence;
    AddValues(w.values, &entry);
    per_window.push_back(std::move(entry));
  }
  json["per_window"] = std::move(per_window);
  return json.dump(indent);
}

}  // namespace colon3r::metrics
