#include "colon3r/report/study_report.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <sstream>

#include "colon3r/core/file_util.hpp"
#include "colon3r/core/json_fields.hpp"
#include "report_render.hpp"

namespace colon3r::report {
namespace {

using pipeline::StudyArm;
using pipeline::StudyMetric;
using pipeline::StudySet;
using pipeline::StudySummary;

const char* MetricLabel(const std::string& m) {
  if (m == "abs_rel") return "AbsRel";
  if (m == "delta1") return "delta_1 (%)";
  if (m == "pointmap_l2") return "L2";
  if (m == "pointmap_p95") return "p95";
  if (m == "rpe_rot_deg") return "RPE-rot (deg)";
  if (m == "rpe_trans") return "RPE-trans";
  if (m == "cv") return "CV";
  return "?";
}

// delta_1 is shown in percent, as in the paper.
double Shown(const std::string& metric, double v) { return metric == "delta1" ? 100 * v : v; }
int Digits(const std::string& metric) { return metric == "delta1" ? 2 : 4; }

std::string MeanCi(const StudyMetric& m) {
  const int d = Digits(m.metric);
  std::string s = FormatNumber(Shown(m.metric, m.summary.mean), d);
  if (std::isfinite(m.summary.ci95)) s += " ± " + FormatNumber(Shown(m.metric, m.summary.ci95), d);
  return s;
}

std::string Paired(const StudyMetric& m) {
  if (!m.paired) return "—";
  const int d = Digits(m.metric);
  const auto& p = *m.paired;
  auto signed_num = [&](double v) {
    const std::string t = FormatNumber(Shown(m.metric, v), d);
    return (v >= 0 ? "+" : "") + t;
  };
  return signed_num(p.diff) + " [" + signed_num(p.ci95_lo) + ", " + signed_num(p.ci95_hi) + "]";
}

const StudyMetric* Find(const StudyArm& arm, const std::string& metric) {
  for (const auto& m : arm.metrics) {
    if (m.metric == metric) return &m;
  }
  return nullptr;
}

// The metrics a table shows for a set: AbsRel, delta_1, CV where present.
std::vector<std::string> TableMetrics(const StudySet& set) {
  std::vector<std::string> out;
  for (const char* m : {"abs_rel", "delta1", "cv"}) {
    if (!set.arms.empty() && Find(set.arms.front(), m)) out.push_back(m);
  }
  return out;
}

std::string ArmLabel(const std::string& arm) {
  if (arm == "pretrained") return "VGGT (zero-shot)";
  if (arm == "theta0") return "Theta_0 (stage 1)";
  if (arm == "source_only") return "source-only";
  if (arm == "colon3r") return "Colon3R";
  return arm;
}

std::string Header(const StudySummary& s) {
  std::ostringstream o;
  o << s.seeds.size() << " seeds (";
  for (size_t i = 0; i < s.seeds.size(); ++i) o << (i ? ", " : "") << s.seeds[i];
  o << "); mean ± half-width of the 95 % Student-t interval over seeds; paired differences "
       "against source-only over the same seeds and windows with their 95 % two-level bootstrap "
       "interval ("
    << s.resamples << " resamples); config " << s.config_path << ".\n";
  if (s.selection.used) {
    o << "Chosen on the validation split " << s.selection.split
      << " (lowest label-free CV / median depth, mode "
      << s.selection.mode << ", seed " << s.selection.seed << "): " << s.selection.field << " = "
      << s.selection.chosen << ".\n";
  } else {
    o << "No setting was chosen: every value is the configuration's.\n";
  }
  return o.str();
}

}  // namespace

std::string StudyTableOne(const StudySummary& s) {
  std::ostringstream o;
  o << "Table I. " << Header(s) << "\n";
  for (const StudySet& set : s.sets) {
    const auto metrics = TableMetrics(set);
    o << "**" << set.name << "** (" << set.role << ", " << set.windows << " windows, "
      << set.root << ")\n\n| method |";
    for (const auto& m : metrics) o << " " << MetricLabel(m) << " |";
    o << "\n|---|";
    for (size_t i = 0; i < metrics.size(); ++i) o << "---|";
    o << "\n";
    for (const StudyArm& arm : set.arms) {
      if (arm.arm != "pretrained" && arm.arm != "theta0" && arm.arm != "source_only" &&
          arm.arm != "colon3r") {
        continue;
      }
      o << "| " << ArmLabel(arm.arm) << " |";
      for (const auto& m : metrics) o << " " << MeanCi(*Find(arm, m)) << " |";
      o << "\n";
    }
    o << "\n";
  }
  return o.str();
}

std::string StudyTableTwo(const StudySummary& s) {
  std::ostringstream o;
  o << "Table II. " << Header(s)
    << "Delta = mode - source-only (negative is better except for delta_1); 'better' = seeds "
       "where the mode helps.\n\n";
  std::vector<const StudySet*> order;
  for (const auto& set : s.sets) {
    if (set.role == "target") order.push_back(&set);
  }
  for (const auto& set : s.sets) {
    if (set.role != "target") order.push_back(&set);
  }
  for (const StudySet* set : order) {
    const auto metrics = TableMetrics(*set);
    o << "**" << set->name << "** (" << set->role << ", " << set->windows << " windows)\n\n| mode |";
    for (const auto& m : metrics) {
      o << " " << MetricLabel(m) << " | Delta " << MetricLabel(m) << " [95 % CI] | better |";
    }
    o << "\n|---|";
    for (size_t i = 0; i < metrics.size(); ++i) o << "---|---|---|";
    o << "\n";
    for (const StudyArm& arm : set->arms) {
      if (arm.arm == "theta0" || arm.arm == "pretrained") continue;
      o << "| " << ArmLabel(arm.arm) << " |";
      for (const auto& m : metrics) {
        const StudyMetric& sm = *Find(arm, m);
        o << " " << MeanCi(sm) << " | " << Paired(sm) << " | "
          << (sm.paired ? std::to_string(sm.paired->seeds_better) + "/" +
                              std::to_string(sm.paired->seeds)
                        : "—")
          << " |";
      }
      o << "\n";
    }
    o << "\n";
  }
  return o.str();
}

namespace {

// A plot area of a chart: data coordinates -> pixels.
struct Axes {
  cv::Rect area;
  double x0, x1, y0, y1;
  cv::Point At(double x, double y) const {
    const double fx = (x - x0) / std::max(1e-12, x1 - x0);
    const double fy = (y - y0) / std::max(1e-12, y1 - y0);
    return {area.x + static_cast<int>(std::lround(fx * area.width)),
            area.y + area.height - static_cast<int>(std::lround(fy * area.height))};
  }
};

const cv::Scalar kBackground(30, 30, 30), kGrid(70, 70, 70), kInk(235, 235, 235);

void DrawYAxis(cv::Mat* img, const Axes& a, int ticks, int digits) {
  for (int i = 0; i <= ticks; ++i) {
    const double v = a.y0 + (a.y1 - a.y0) * i / ticks;
    const cv::Point p = a.At(a.x0, v);
    cv::line(*img, {a.area.x, p.y}, {a.area.x + a.area.width, p.y}, kGrid, 1);
    Text(img, FormatNumber(v, digits), {4, p.y + 4}, 0.38);
  }
}

// Finite range of `values` padded by 8 %, never empty.
std::pair<double, double> Range(const std::vector<double>& values) {
  double lo = std::numeric_limits<double>::infinity(), hi = -lo;
  for (double v : values) {
    if (!std::isfinite(v)) continue;
    lo = std::min(lo, v);
    hi = std::max(hi, v);
  }
  if (!std::isfinite(lo)) return {0, 1};
  const double pad = std::max(1e-9, (hi - lo) * 0.08 + 1e-6 * std::abs(hi));
  return {lo - pad, hi + pad};
}

cv::Mat MetricPlot(const StudySet& set, const std::string& metric) {
  const int w = 120 + 110 * static_cast<int>(set.arms.size()), h = 360;
  cv::Mat img(h, w, CV_8UC3, kBackground);
  std::vector<double> all;
  for (const auto& arm : set.arms) {
    const StudyMetric* m = Find(arm, metric);
    for (double v : m->per_seed) all.push_back(Shown(metric, v));
    all.push_back(Shown(metric, m->summary.mean + (std::isfinite(m->summary.ci95) ? m->summary.ci95 : 0)));
    all.push_back(Shown(metric, m->summary.mean - (std::isfinite(m->summary.ci95) ? m->summary.ci95 : 0)));
  }
  const auto [lo, hi] = Range(all);
  const Axes a{cv::Rect(80, 40, w - 100, h - 100), -0.5,
               static_cast<double>(set.arms.size()) - 0.5, lo, hi};
  DrawYAxis(&img, a, 5, Digits(metric));
  Text(&img, set.name + ": " + MetricLabel(metric) + " per seed (dots), mean and 95 % CI", {10, 22},
       0.5);
  for (size_t i = 0; i < set.arms.size(); ++i) {
    const StudyMetric* m = Find(set.arms[i], metric);
    const double x = static_cast<double>(i);
    const cv::Scalar colour = set.arms[i].arm == "colon3r" ? cv::Scalar(80, 200, 255)
                              : set.arms[i].arm == "source_only" ? cv::Scalar(200, 200, 200)
                                                                 : cv::Scalar(230, 160, 90);
    for (size_t k = 0; k < m->per_seed.size(); ++k) {
      if (!std::isfinite(m->per_seed[k])) continue;
      const double jitter = (static_cast<double>(k) - 0.5 * (m->per_seed.size() - 1)) * 0.05;
      cv::circle(img, a.At(x + jitter, Shown(metric, m->per_seed[k])), 4, colour, cv::FILLED,
                 cv::LINE_AA);
    }
    if (std::isfinite(m->summary.mean)) {
      const cv::Point c = a.At(x + 0.25, Shown(metric, m->summary.mean));
      if (std::isfinite(m->summary.ci95)) {
        cv::line(img, a.At(x + 0.25, Shown(metric, m->summary.mean - m->summary.ci95)),
                 a.At(x + 0.25, Shown(metric, m->summary.mean + m->summary.ci95)), kInk, 2);
      }
      cv::line(img, {c.x - 8, c.y}, {c.x + 8, c.y}, kInk, 2);
    }
    const std::string label = set.arms[i].arm == "theta0" ? "Theta_0" : ArmLabel(set.arms[i].arm);
    Text(&img, label.substr(0, 14), {a.At(x, lo).x - 45, h - 40}, 0.42);
  }
  return img;
}

struct GatePoint {
  double update, s_k, delta_scale;
  std::string action;
};

Result<std::vector<GatePoint>> ReadGateLog(const std::string& path) {
  std::ifstream in(path);
  if (!in) return IoError(path + ": cannot open the gate log");
  std::vector<GatePoint> out;
  for (std::string line; std::getline(in, line);) {
    // The plot shows what the log holds: a line that is not a gate record is skipped, a field of
    // another type plots as missing.
    const auto f = JsonFields::Parse(line, path, StatusCode::kDataLoss);
    if (!f.ok() || !f->Has("s_k")) continue;
    const auto number = [&](const char* key) {
      const Result<double> v = f->Number(key, NAN);
      return v.ok() ? *v : NAN;
    };
    const Result<std::string> action = f->String("action", "");
    out.push_back({number("update"), number("s_k"), number("delta_scale"),
                   action.ok() ? *action : ""});
  }
  return out;
}

cv::Mat GatePlot(const std::vector<GatePoint>& points, const StudySummary& s, uint64_t seed) {
  const int w = 760, h = 420;
  cv::Mat img(h, w, CV_8UC3, kBackground);
  std::vector<double> ys = {s.tau_sup, s.tau_scale, 0.0};
  double x1 = 1;
  for (const auto& p : points) {
    ys.push_back(p.s_k);
    ys.push_back(p.delta_scale);
    x1 = std::max(x1, p.update);
  }
  const auto [lo, hi] = Range(ys);
  const Axes a{cv::Rect(80, 40, w - 110, h - 100), 0, x1, lo, hi};
  DrawYAxis(&img, a, 5, 3);
  Text(&img, "seed " + std::to_string(seed) +
                 ": S_k (orange), Delta_scale (blue); dashed: tau_sup, tau_scale; ticks: "
                 "accepted (green) / rejected (red)",
       {10, 22}, 0.42);
  const cv::Point h0 = a.At(0, hi), h1 = a.At(static_cast<double>(s.hold_updates), lo);
  if (s.hold_updates > 0) {
    cv::Mat roi = img(cv::Rect(h0, h1) & cv::Rect(0, 0, w, h));
    roi += cv::Scalar(20, 20, 20);
    Text(&img, "hold K_h", {h0.x + 4, h1.y - 6}, 0.38);
  }
  auto dashed = [&](double y, const cv::Scalar& c) {
    for (double x = 0; x < x1; x += x1 / 60) {
      cv::line(img, a.At(x, y), a.At(std::min(x1, x + x1 / 120), y), c, 1);
    }
  };
  const cv::Scalar orange(60, 160, 255), blue(255, 160, 60);
  dashed(s.tau_sup, orange);
  dashed(s.tau_scale, blue);
  auto series = [&](auto get, const cv::Scalar& c) {
    std::optional<cv::Point> prev;
    for (const auto& p : points) {
      const double v = get(p);
      if (!std::isfinite(v)) {
        prev.reset();
        continue;
      }
      const cv::Point q = a.At(p.update, v);
      if (prev) cv::line(img, *prev, q, c, 2, cv::LINE_AA);
      prev = q;
    }
  };
  series([](const GatePoint& p) { return p.s_k; }, orange);
  series([](const GatePoint& p) { return p.delta_scale; }, blue);
  for (const auto& p : points) {
    const bool acc = p.action == "accept" || p.action == "sync";
    const bool rej = p.action == "reject";
    if (!acc && !rej) continue;
    const cv::Point b = a.At(p.update, lo);
    cv::line(img, {b.x, b.y}, {b.x, b.y - 10}, rej ? cv::Scalar(60, 60, 230) : cv::Scalar(90, 200, 90), 2);
  }
  for (int i = 0; i <= 5; ++i) {
    const double x = x1 * i / 5;
    Text(&img, std::to_string(static_cast<long long>(std::lround(x))), {a.At(x, lo).x - 8, h - 40}, 0.4);
  }
  Text(&img, "update k", {w / 2 - 30, h - 14}, 0.45);
  return img;
}

std::string MarkdownToHtmlTables(const std::string& md) {
  // The tables of table1.md / table2.md as HTML: '|' rows become <tr>, bold lines <h3>, the rest
  // paragraphs.
  std::ostringstream o;
  std::istringstream in(md);
  bool in_table = false;
  for (std::string line; std::getline(in, line);) {
    if (line.rfind("|", 0) == 0) {
      if (line.rfind("|---", 0) == 0) continue;
      if (!in_table) o << "<table>\n";
      const bool header = !in_table;
      in_table = true;
      o << "<tr>";
      std::stringstream cells(line.substr(1));
      for (std::string c; std::getline(cells, c, '|');) {
        o << (header ? "<th>" : "<td>") << HtmlEscape(c) << (header ? "</th>" : "</td>");
      }
      o << "</tr>\n";
      continue;
    }
    if (in_table) o << "</table>\n";
    in_table = false;
    if (line.empty()) continue;
    if (line.rfind("**", 0) == 0) {
      o << "<h3>" << HtmlEscape(line) << "</h3>\n";
    } else {
      o << "<p>" << HtmlEscape(line) << "</p>\n";
    }
  }
  if (in_table) o << "</table>\n";
  return o.str();
}

}  // namespace

Status WriteStudyReport(const StudySummary& s, const std::string& dir) {
  RETURN_IF_ERROR(MakeDirs(dir + "/plots"));
  RETURN_IF_ERROR(WriteFileAtomically(dir + "/study.json", pipeline::StudyToJson(s)));
  const std::string t1 = StudyTableOne(s), t2 = StudyTableTwo(s);
  RETURN_IF_ERROR(WriteFileAtomically(dir + "/table1.md", t1));
  RETURN_IF_ERROR(WriteFileAtomically(dir + "/table2.md", t2));
  std::vector<std::string> pictures;
  for (const StudySet& set : s.sets) {
    for (const auto& m : TableMetrics(set)) {
      const std::string name = "plots/" + set.name + "_" + m + ".png";
      RETURN_IF_ERROR(WritePng(MetricPlot(set, m), dir + "/" + name));
      pictures.push_back(name);
    }
  }
  for (const auto& [seed, log] : s.gate_logs) {
    auto points = ReadGateLog(log);
    if (!points.ok()) return points.status();
    const std::string name = "plots/gate_seed" + std::to_string(seed) + ".png";
    RETURN_IF_ERROR(WritePng(GatePlot(*points, s, seed), dir + "/" + name));
    pictures.push_back(name);
  }
  std::ostringstream html;
  html << "<!doctype html><html><head><meta charset=\"utf-8\"><title>Colon3R study</title>"
       << "<style>body{font-family:sans-serif;background:#1e1e1e;color:#ddd;margin:24px}"
       << "table{border-collapse:collapse;margin:8px 0 24px}td,th{border:1px solid #555;"
       << "padding:4px 8px;text-align:right}th{background:#333}img{margin:6px;max-width:100%}"
       << "</style></head><body><h1>Colon3R seed study</h1>\n<h2>Table I</h2>\n"
       << MarkdownToHtmlTables(t1) << "<h2>Table II</h2>\n" << MarkdownToHtmlTables(t2)
       << "<h2>Plots</h2>\n";
  for (const auto& p : pictures) html << "<img src=\"" << HtmlEscape(p) << "\" alt=\"" << HtmlEscape(p) << "\">\n";
  html << "<p>Study time " << FormatNumber(s.seconds, 0) << " s; data: study.json.</p></body></html>\n";
  return WriteFileAtomically(dir + "/study.html", html.str());
}

}  // namespace colon3r::report
