#include "colon3r/service/prometheus.hpp"

#include <cmath>
#include <cstdio>
#include <set>

namespace colon3r::service {
namespace {

bool IsSnakeName(const std::string& name) {
  if (name.empty() || (name[0] >= '0' && name[0] <= '9')) return false;
  for (const char ch : name) {
    if (!((ch >= 'a' && ch <= 'z') || (ch >= '0' && ch <= '9') || ch == '_')) return false;
  }
  return true;
}

bool EndsWith(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

std::string EscapeHelp(const std::string& help) {
  std::string out;
  for (const char ch : help) {
    if (ch == '\\') {
      out += "\\\\";
    } else if (ch == '\n') {
      out += "\\n";
    } else {
      out += ch;
    }
  }
  return out;
}

Status CheckFamily(const MetricFamily& f) {
  const std::string where = "metric " + f.name + ": ";
  if (!IsSnakeName(f.name)) {
    return InvalidArgumentError("metric '" + f.name + "': expected a snake_case name [a-z_][a-z0-9_]*");
  }
  const bool total = EndsWith(f.name, "_total");
  if (f.type == MetricType::kCounter && !total) {
    return InvalidArgumentError(where + "a counter's name must end in _total");
  }
  if (f.type == MetricType::kGauge && total) {
    return InvalidArgumentError(where + "only counters end in _total (this is a gauge)");
  }
  if (f.help.empty()) return InvalidArgumentError(where + "help text is empty");
  return OkStatus();
}

Status CheckSample(const MetricFamily& f, const MetricSample& s,
                   std::set<std::vector<std::pair<std::string, std::string>>>& seen) {
  const std::string where = "metric " + f.name + ": ";
  std::set<std::string> names;
  for (const auto& [name, value] : s.labels) {
    if (!IsSnakeName(name) || name.rfind("__", 0) == 0 || name == "le" || name == "quantile") {
      return InvalidArgumentError(where + "label name '" + name +
                                  "' is not a snake_case name of its own (reserved: __*, le, quantile)");
    }
    if (!names.insert(name).second) {
      return InvalidArgumentError(where + "label '" + name + "' given twice in one sample");
    }
  }
  if (!seen.insert(s.labels).second) {
    return InvalidArgumentError(where + "two samples with the same labels");
  }
  if (f.type == MetricType::kCounter && !(s.value >= 0)) {
    return InvalidArgumentError(where + "a counter must be >= 0, got " + FormatMetricValue(s.value));
  }
  return OkStatus();
}

}  // namespace

std::string EscapeLabelValue(std::string_view value) {
  std::string out;
  out.reserve(value.size());
  for (const char ch : value) {
    if (ch == '\\') {
      out += "\\\\";
    } else if (ch == '"') {
      out += "\\\"";
    } else if (ch == '\n') {
      out += "\\n";
    } else {
      out += ch;
    }
  }
  return out;
}

std::string FormatMetricValue(double value) {
  if (std::isnan(value)) return "NaN";
  if (std::isinf(value)) return value > 0 ? "+Inf" : "-Inf";
  char b[40];
  if (value == std::floor(value) && std::fabs(value) < 9007199254740992.0) {
    std::snprintf(b, sizeof(b), "%.0f", value);
  } else {
    std::snprintf(b, sizeof(b), "%.17g", value);
  }
  return b;
}

Result<std::string> RenderPrometheusText(const std::vector<MetricFamily>& families) {
  std::string out;
  std::set<std::string> declared;
  for (const MetricFamily& f : families) {
    RETURN_IF_ERROR(CheckFamily(f));
    if (!declared.insert(f.name).second) {
      return InvalidArgumentError("metric " + f.name + ": declared twice");
    }
    out += "# HELP " + f.name + " " + EscapeHelp(f.help) + "\n";
    out += "# TYPE " + f.name + (f.type == MetricType::kCounter ? " counter\n" : " gauge\n");
    std::set<std::vector<std::pair<std::string, std::string>>> seen;
    for (const MetricSample& s : f.samples) {
      RETURN_IF_ERROR(CheckSample(f, s, seen));
      out += f.name;
      if (!s.labels.empty()) {
        out += '{';
        for (size_t i = 0; i < s.labels.size(); ++i) {
          if (i > 0) out += ',';
          out += s.labels[i].first + "=\"" + EscapeLabelValue(s.labels[i].second) + "\"";
        }
        out += '}';
      }
      out += " " + FormatMetricValue(s.value) + "\n";
    }
  }
  return out;
}

}  // namespace colon3r::service
