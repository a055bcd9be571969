// WriteReliabilityReport: <term>.png grids, pairs.png, frames.png, summary.json, index.html.
#include "colon3r/report/reliability_report.hpp"

#include <c10/core/GradMode.h>
#include <c10/util/Exception.h>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <limits>
#include <nlohmann/json.hpp>
#include <string>
#include <utility>
#include <vector>

#include "colon3r/core/file_util.hpp"
#include "colon3r/core/logging.hpp"
#include "report_render.hpp"

namespace colon3r::report {
namespace {

namespace fs = std::filesystem;
using Json = nlohmann::ordered_json;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr int kColormap = cv::COLORMAP_VIRIDIS;
const cv::Scalar kBackground(40, 40, 40);
const cv::Scalar kInk(235, 235, 235);
const cv::Scalar kPass(60, 180, 60);  // BGR green
const cv::Scalar kFail(50, 50, 230);  // BGR red
const cv::Scalar kDiagonal(90, 90, 90);

// Term grid geometry (TermGridLayout).
constexpr int kTitleHeight = 24, kHeaderHeight = 16, kRowHeaderWidth = 34, kGap = 2;
constexpr int kLegendMargin = 10, kLegendBar = 14, kLegendLabels = 40, kBottomMargin = 6;
// pairs.png
constexpr int kCell = 36, kPanelTitle = 20, kPanelHeader = 14, kPanelRowHeader = 24;
constexpr int kPanelGap = 16, kPanelColumns = 3;
// frames.png
constexpr int kFrameBorder = 3, kFrameGap = 8, kFrameCaptionLine = 14, kFrameCaptionLines = 5;

// The pair terms of summary.json / pairs.png, in display order; h_pair as 0/1.
struct PairTerm {
  const char* name;
  at::Tensor reliability::TeacherReliability::*member;
  bool unit;  // in [0,1]: drawn in pairs.png
};
constexpr PairTerm kPairTerms[] = {
    {"coverage", &reliability::TeacherReliability::coverage, true},
    {"rho_sup", &reliability::TeacherReliability::rho_sup, true},
    {"rho_mot", &reliability::TeacherReliability::rho_mot, true},
    {"rho_geo", &reliability::TeacherReliability::rho_geo, true},
    {"w_pair", &reliability::TeacherReliability::w_pair, true},
    {"h_pair", &reliability::TeacherReliability::h_pair, true},
    {"translation", &reliability::TeacherReliability::translation, false},
    {"rotation_deg", &reliability::TeacherReliability::rotation_deg, false},
};

using Matrix = std::vector<std::vector<double>>;  // S x S, NaN on the diagonal

// Everything the report draws, on the CPU in float64 (images float32).
struct Inputs {
  int64_t s = 0, h = 0, w = 0, p = 0;
  std::vector<int64_t> src, dst;
  at::Tensor images;                                      // [S,3,H,W]
  at::Tensor mask;                                        // [P,H,W] bool
  std::vector<std::pair<std::string, at::Tensor>> terms;  // [P,H,W]
  std::vector<std::pair<std::string, Matrix>> pair_terms;
  std::vector<std::pair<std::string, Matrix>> term_pair_means;
  std::vector<std::pair<std::string, double>> term_means;
};

std::string Shape(const at::Tensor& t) {
  if (!t.defined()) return "undefined";
  std::string s = "[";
  for (int64_t d = 0; d < t.dim(); ++d) s += (d ? "," : "") + std::to_string(t.size(d));
  return s + "]";
}

Json Value(double v) { return std::isfinite(v) ? Json(v) : Json(nullptr); }

Json MatrixJson(const Matrix& m) {
  Json rows = Json::array();
  for (const auto& row : m) {
    Json r = Json::array();
    for (double v : row) r.push_back(Value(v));
    rows.push_back(std::move(r));
  }
  return rows;
}

// [P] -> S x S by the pair index.
Matrix ToMatrix(const at::Tensor& per_pair, const Inputs& in) {
  Matrix m(static_cast<size_t>(in.s), std::vector<double>(static_cast<size_t>(in.s), kNaN));
  const at::Tensor v = per_pair.detach().to(at::kCPU, at::kDouble).contiguous();
  const double* vp = v.data_ptr<double>();
  for (int64_t k = 0; k < in.p; ++k) m[in.src[k]][in.dst[k]] = vp[k];
  return m;
}

Result<Inputs> Prepare(const data::WindowTensors& window, const reliability::Reliability& rel) {
  const reliability::TeacherReliability& t = rel.teacher;
  Inputs in;
  in.s = t.frames, in.h = t.height, in.w = t.width;
  in.p = in.s * (in.s - 1);
  const std::string where = "WriteReliabilityReport: ";
  if (in.s < 2 || in.h < 1 || in.w < 1) {
    return InvalidArgumentError(where + "reliability has " + std::to_string(in.s) + " frames of " +
                                std::to_string(in.w) + "x" + std::to_string(in.h) +
                                " pixels, expected the result of CombineWithStudent (S >= 2)");
  }
  const std::vector<int64_t> image_shape = {in.s, 3, in.h, in.w};
  if (!window.images.defined() || !window.images.sizes().equals(image_shape)) {
    return InvalidArgumentError(where + "window.images has shape " + Shape(window.images) +
                                ", expected [S,3,H,W] = " + Shape(at::empty(image_shape)) +
                                " (S, H, W of the reliability)");
  }
  const std::vector<int64_t> map_shape = {in.p, in.h, in.w};
  const std::vector<int64_t> pair_shape = {in.p};
  auto check = [&](const std::string& name, const at::Tensor& x,
                   const std::vector<int64_t>& shape) -> Status {
    if (!x.defined() || !x.sizes().equals(shape)) {
      return InvalidArgumentError(where + name + " has shape " + Shape(x) + ", expected " +
                                  Shape(at::empty(shape)) + " (P = S(S-1) pairs)");
    }
    return OkStatus();
  };
  RETURN_IF_ERROR(check("reliability weights", rel.weights, map_shape));
  RETURN_IF_ERROR(check("teacher mask", t.mask, map_shape));
  RETURN_IF_ERROR(check("teacher pairs.src", t.pairs.src, pair_shape));
  RETURN_IF_ERROR(check("teacher pairs.dst", t.pairs.dst, pair_shape));
  for (const PairTerm& term : kPairTerms) {
    RETURN_IF_ERROR(check(std::string("teacher ") + term.name, t.*term.member, pair_shape));
  }
  for (const auto& [name, x] : rel.NamedTerms()) {
    RETURN_IF_ERROR(check("term " + name, x, map_shape));
  }
  const std::vector<int64_t> frame_shape = {in.s};
  RETURN_IF_ERROR(check("teacher c_img", t.c_img, frame_shape));
  RETURN_IF_ERROR(check("teacher exposed_fraction", t.exposed_fraction, frame_shape));
  RETURN_IF_ERROR(check("teacher laplacian_variance", t.laplacian_variance, frame_shape));
  RETURN_IF_ERROR(check("teacher median_depth", t.median_depth, frame_shape));

  const at::Tensor src = t.pairs.src.to(at::kCPU, at::kLong).contiguous();
  const at::Tensor dst = t.pairs.dst.to(at::kCPU, at::kLong).contiguous();
  in.src.assign(src.data_ptr<int64_t>(), src.data_ptr<int64_t>() + in.p);
  in.dst.assign(dst.data_ptr<int64_t>(), dst.data_ptr<int64_t>() + in.p);
  for (int64_t k = 0; k < in.p; ++k) {
    if (in.src[k] < 0 || in.src[k] >= in.s || in.dst[k] < 0 || in.dst[k] >= in.s ||
        in.src[k] == in.dst[k]) {
      return InvalidArgumentError(where + "teacher pair " + std::to_string(k) + " is (" +
                                  std::to_string(in.src[k]) + ", " + std::to_string(in.dst[k]) +
                                  "), expected i != j in [0, " + std::to_string(in.s) + ")");
    }
  }
  in.images = window.images.detach().to(at::kCPU, at::kFloat).contiguous();
  in.mask = t.mask.detach().to(at::kCPU, at::kBool).contiguous();
  for (const auto& [name, x] : rel.NamedTerms()) {
    const at::Tensor v = x.detach().to(at::kCPU, at::kDouble).contiguous();
    in.terms.emplace_back(name, v);
    in.term_pair_means.emplace_back(name, ToMatrix(v.mean({1, 2}), in));
    in.term_means.emplace_back(name, v.mean().item<double>());
  }
  for (const PairTerm& term : kPairTerms) {
    in.pair_terms.emplace_back(term.name, ToMatrix((t.*term.member).to(at::kDouble), in));
  }
  return in;
}

// Width-fitted text scale for a label of `chars` characters in `pixels`.
double FitScale(int pixels, size_t chars, double max_scale) {
  return std::clamp(pixels / (11.0 * std::max<size_t>(chars, 1)), 0.28, max_scale);
}

void CenteredText(cv::Mat* image, const std::string& text, cv::Rect box, double scale,
                  const cv::Scalar& color) {
  int baseline = 0;
  const cv::Size size = cv::getTextSize(text, cv::FONT_HERSHEY_SIMPLEX, scale, 1, &baseline);
  Text(image, text,
       cv::Point(box.x + (box.width - size.width) / 2, box.y + (box.height + size.height) / 2),
       scale, color);
}

// The RGB of frame i scaled into `tile`.
void DrawFrame(const Inputs& in, int64_t i, cv::Mat tile) {
  const cv::Mat bgr = ImageToBgr(in.images[i]);
  cv::resize(bgr, tile, tile.size(), 0, 0,
             tile.cols < bgr.cols ? cv::INTER_AREA : cv::INTER_LINEAR);
}

cv::Mat TermGrid(const Inputs& in, const std::string& name, const at::Tensor& values,
                 const TermGridLayout& layout, const std::string& subtitle) {
  cv::Mat image(layout.height, layout.width, CV_8UC3, kBackground);
  Text(&image, name + "  " + subtitle, cv::Point(6, 17), 0.45, kInk);
  for (int64_t j = 0; j < in.s; ++j) {
    CenteredText(&image, "j=" + std::to_string(j),
                 cv::Rect(layout.TileX(j), kTitleHeight, layout.tile_width, kHeaderHeight), 0.35,
                 kInk);
  }
  for (int64_t i = 0; i < in.s; ++i) {
    CenteredText(&image, "i=" + std::to_string(i),
                 cv::Rect(0, layout.TileY(i), kRowHeaderWidth, layout.tile_height), 0.35, kInk);
  }
  const bool is_mask = name == "m";
  const at::Tensor pair_means = values.mean({1, 2}).contiguous();
  for (int64_t i = 0; i < in.s; ++i) {
    cv::Mat tile =
        image(cv::Rect(layout.TileX(i), layout.TileY(i), layout.tile_width, layout.tile_height));
    DrawFrame(in, i, tile);
    Label(&tile, "frame " + std::to_string(i));
  }
  for (int64_t k = 0; k < in.p; ++k) {
    const int64_t i = in.src[k], j = in.dst[k];
    cv::Mat tile =
        image(cv::Rect(layout.TileX(j), layout.TileY(i), layout.tile_width, layout.tile_height));
    // m itself is drawn everywhere (0 = dark); the other terms are 0 where m = 0 by definition,
    // so those pixels are black to tell "invalid" from "valid but unreliable".
    const cv::Mat map =
        ColorMap(values[k], is_mask ? at::Tensor() : in.mask[k], 0.0, 1.0, kColormap);
    cv::resize(map, tile, tile.size(), 0, 0, cv::INTER_NEAREST);
    Label(&tile, FormatNumber(pair_means[k].item<double>(), 3));
  }
  const int grid_height = layout.TileY(in.s - 1) + layout.tile_height - layout.top;
  const int legend_x = layout.TileX(in.s - 1) + layout.tile_width + kLegendMargin;
  const cv::Mat bar = ColorBar(grid_height, kLegendBar + kLegendLabels, kLegendBar, 0.0, 1.0,
                               kColormap, 3, kBackground);
  bar.copyTo(image(cv::Rect(legend_x, layout.top, bar.cols, bar.rows)));
  return image;
}

// S x S heat maps of the pair terms in [0,1], kPanelColumns per row, colour bar on the right.
cv::Mat PairPanels(const Inputs& in) {
  std::vector<const std::pair<std::string, Matrix>*> panels;
  for (size_t k = 0; k < in.pair_terms.size(); ++k) {
    if (kPairTerms[k].unit) panels.push_back(&in.pair_terms[k]);
  }
  const int s = static_cast<int>(in.s);
  const int panel_w = kPanelRowHeader + s * kCell, panel_h = kPanelTitle + kPanelHeader + s * kCell;
  const int columns = std::min<int>(kPanelColumns, static_cast<int>(panels.size()));
  const int rows = (static_cast<int>(panels.size()) + columns - 1) / columns;
  const int legend_w = kLegendMargin + kLegendBar + kLegendLabels;
  const int top = kTitleHeight;
  const int width = kPanelGap + columns * (panel_w + kPanelGap) + legend_w;
  const int height = top + rows * (panel_h + kPanelGap);
  cv::Mat image(height, width, CV_8UC3, kBackground);
  Text(&image, "pair terms (row = source i, column = target j)", cv::Point(6, 17), 0.45, kInk);
  const double value_scale = FitScale(kCell - 4, 4, 0.36);
  for (size_t k = 0; k < panels.size(); ++k) {
    const int x0 = kPanelGap + static_cast<int>(k % columns) * (panel_w + kPanelGap);
    const int y0 = top + static_cast<int>(k / columns) * (panel_h + kPanelGap);
    Text(&image, panels[k]->first, cv::Point(x0 + kPanelRowHeader, y0 + 14), 0.42, kInk);
    const Matrix& m = panels[k]->second;
    const int cy0 = y0 + kPanelTitle + kPanelHeader, cx0 = x0 + kPanelRowHeader;
    for (int j = 0; j < s; ++j) {
      CenteredText(&image, std::to_string(j),
                   cv::Rect(cx0 + j * kCell, y0 + kPanelTitle, kCell, kPanelHeader), 0.33, kInk);
    }
    for (int i = 0; i < s; ++i) {
      CenteredText(&image, std::to_string(i), cv::Rect(x0, cy0 + i * kCell, kPanelRowHeader, kCell),
                   0.33, kInk);
      for (int j = 0; j < s; ++j) {
        const cv::Rect cell(cx0 + j * kCell, cy0 + i * kCell, kCell, kCell);
        const double v = m[i][j];
        if (i == j) {
          cv::rectangle(image, cell, kDiagonal, cv::FILLED);
          continue;
        }
        cv::Mat one(
            1, 1, CV_8UC1,
            cv::Scalar(std::isfinite(v) ? std::lround(255.0 * std::clamp(v, 0.0, 1.0)) : 0));
        cv::Mat colored;
        cv::applyColorMap(one, colored, kColormap);
        const cv::Vec3b c = colored.at<cv::Vec3b>(0, 0);
        cv::rectangle(image, cell, std::isfinite(v) ? cv::Scalar(c[0], c[1], c[2]) : cv::Scalar(0),
                      cv::FILLED);
        cv::rectangle(image, cell, kBackground, 1);
        const cv::Scalar ink = std::isfinite(v) && v > 0.6 ? cv::Scalar(0, 0, 0) : kInk;
        CenteredText(&image, FormatNumber(v, 2), cell, value_scale, ink);
      }
    }
  }
  const cv::Mat bar = ColorBar(height - top - kPanelGap - kPanelTitle, kLegendBar + kLegendLabels,
                               kLegendBar, 0.0, 1.0, kColormap, 3, kBackground);
  bar.copyTo(
      image(cv::Rect(width - legend_w + kLegendMargin, top + kPanelTitle, bar.cols, bar.rows)));
  return image;
}

cv::Mat FramesStrip(const Inputs& in, const reliability::Reliability& rel,
                    const TermGridLayout& layout, int64_t first_frame) {
  const reliability::TeacherReliability& t = rel.teacher;
  const at::Tensor c_img = t.c_img.to(at::kCPU, at::kBool).contiguous();
  const at::Tensor exposed = t.exposed_fraction.to(at::kCPU, at::kDouble).contiguous();
  const at::Tensor variance = t.laplacian_variance.to(at::kCPU, at::kDouble).contiguous();
  const at::Tensor median = t.median_depth.to(at::kCPU, at::kDouble).contiguous();
  const int cell_w = layout.tile_width + 2 * kFrameBorder;
  const int cell_h = layout.tile_height + 2 * kFrameBorder;
  const int caption = kFrameCaptionLines * kFrameCaptionLine + 4;
  const int s = static_cast<int>(in.s);
  const int width = kFrameGap + s * (cell_w + kFrameGap);
  const int height = kTitleHeight + cell_h + caption;
  cv::Mat image(height, std::max(width, 360), CV_8UC3, kBackground);
  Text(&image,
       std::string("frames, C_img ") + (rel.c_img ? "pass" : "FAIL") + "  (w_seq " +
           (rel.w_seq ? "1" : "0") + ")",
       cv::Point(6, 17), 0.45, kInk);
  const double scale = FitScale(cell_w, 18, 0.4);
  for (int i = 0; i < s; ++i) {
    const bool pass = c_img[i].item<bool>();
    const int x0 = kFrameGap + i * (cell_w + kFrameGap);
    cv::rectangle(image, cv::Rect(x0, kTitleHeight, cell_w, cell_h), pass ? kPass : kFail,
                  cv::FILLED);
    DrawFrame(in, i,
              image(cv::Rect(x0 + kFrameBorder, kTitleHeight + kFrameBorder, layout.tile_width,
                             layout.tile_height)));
    const std::string lines[kFrameCaptionLines] = {
        "frame " + std::to_string(i) + " (#" + std::to_string(first_frame + i) + ")",
        std::string("C_img ") + (pass ? "pass" : "FAIL"),
        "exposed " + FormatNumber(100.0 * exposed[i].item<double>(), 1) + "%",
        "Laplacian var " + FormatNumber(variance[i].item<double>(), 5),
        "median depth " + FormatNumber(median[i].item<double>(), 2),
    };
    for (int l = 0; l < kFrameCaptionLines; ++l) {
      Text(&image, lines[l], cv::Point(x0, kTitleHeight + cell_h + (l + 1) * kFrameCaptionLine),
           scale, l == 1 ? (pass ? cv::Scalar(120, 230, 120) : cv::Scalar(110, 110, 255)) : kInk);
    }
  }
  return image;
}

Json Summary(const data::WindowTensors& window, const reliability::Reliability& rel,
             const Inputs& in, const ReliabilityReportOptions& options) {
  const reliability::TeacherReliability& t = rel.teacher;
  Json j;
  j["title"] = options.title;
  j["data"] = options.data;
  j["teacher"] = options.teacher;
  j["student"] = options.student;
  j["redacted"] = options.redact;
  j["sequence"] = window.sequence;
  j["start"] = window.start;
  j["frames"] = in.s;
  j["height"] = in.h;
  j["width"] = in.w;
  j["pairs"] = in.p;
  j["w_seq"] = rel.w_seq;
  j["reason"] = rel.reason;
  j["c_img"] = rel.c_img;
  j["c_geo"] = rel.c_geo;
  j["rho_n"] = Value(rel.rho_n);
  j["pair_pass_fraction"] = Value(rel.pair_pass_fraction);
  j["mean_weight"] = Value(rel.mean_weight);
  j["window_median_depth"] = Value(t.window_median_depth);
  j["teacher_valid"] = t.teacher_valid;
  j["teacher_invalid_reason"] = t.teacher_invalid_reason;
  Json means = Json::object();
  for (const auto& [name, mean] : in.term_means) means[name] = Value(mean);
  j["term_means"] = std::move(means);
  Json pair_means = Json::object();
  for (const auto& [name, m] : in.term_pair_means) pair_means[name] = MatrixJson(m);
  j["term_pair_means"] = std::move(pair_means);
  Json pair_terms = Json::object();
  for (const auto& [name, m] : in.pair_terms) pair_terms[name] = MatrixJson(m);
  j["pair_terms"] = std::move(pair_terms);
  const at::Tensor c_img = t.c_img.to(at::kCPU, at::kBool).contiguous();
  const at::Tensor exposed = t.exposed_fraction.to(at::kCPU, at::kDouble).contiguous();
  const at::Tensor variance = t.laplacian_variance.to(at::kCPU, at::kDouble).contiguous();
  const at::Tensor median = t.median_depth.to(at::kCPU, at::kDouble).contiguous();
  Json frames = Json::array();
  for (int64_t i = 0; i < in.s; ++i) {
    frames.push_back({{"frame", i},
                      {"c_img", c_img[i].item<bool>()},
                      {"exposed_fraction", Value(exposed[i].item<double>())},
                      {"laplacian_variance", Value(variance[i].item<double>())},
                      {"median_depth", Value(median[i].item<double>())}});
  }
  j["frame_terms"] = std::move(frames);
  return j;
}

std::string MatrixTable(const std::string& name, const Matrix& m, int precision) {
  std::string h =
      "<table class=\"matrix\">\n<caption>" + HtmlEscape(name) + "</caption>\n<tr><th>i \\ j</th>";
  for (size_t j = 0; j < m.size(); ++j) h += "<th>" + std::to_string(j) + "</th>";
  h += "</tr>\n";
  for (size_t i = 0; i < m.size(); ++i) {
    h += "<tr><th>" + std::to_string(i) + "</th>";
    for (size_t j = 0; j < m.size(); ++j) {
      h += i == j ? "<td class=\"diag\">&ndash;</td>"
                  : "<td>" + FormatNumber(m[i][j], precision) + "</td>";
    }
    h += "</tr>\n";
  }
  return h + "</table>\n";
}

std::string Html(const data::WindowTensors& window, const reliability::Reliability& rel,
                 const Inputs& in, const ReliabilityReportOptions& options, const Json& summary) {
  auto yes_no = [](bool v) {
    return std::string(v ? "<span class=\"ok\">yes</span>" : "<span class=\"bad\">no</span>");
  };
  std::string h;
  h += "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>" +
       HtmlEscape(options.title) +
       "</title>\n<style>\n"
       "body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:2em;"
       "color:#222;max-width:1600px}\n"
       "table{border-collapse:collapse;margin:0.5em 1.5em 1.5em 0}\n"
       "table.matrix{display:inline-table;vertical-align:top}\n"
       "caption{font-weight:bold;text-align:left}\n"
       "th,td{border:1px solid #ccc;padding:3px 8px;text-align:right;font-variant-numeric:"
       "tabular-nums}\nth{background:#f2f2f2}td.name,th.name{text-align:left}\n"
       "td.diag{background:#ddd;text-align:center}\n.ok{color:#080;font-weight:bold}\n"
       ".bad{color:#c00;font-weight:bold}\ncode{background:#f4f4f4;padding:1px 4px}\n"
       "figure{margin:0 0 1.5em 0}\nfigcaption{font-size:0.85em;color:#555}\n"
       "img{image-rendering:pixelated;border:1px solid #999;max-width:100%}\n"
       "</style>\n</head>\n<body>\n";
  h += "<h1>" + HtmlEscape(options.title) + "</h1>\n<p>";
  h += "window: <code>" + HtmlEscape(window.sequence) + "</code> from frame " +
       std::to_string(window.start) + ", " + std::to_string(in.s) + " frames of " +
       std::to_string(in.w) + "&times;" + std::to_string(in.h) + " px, " + std::to_string(in.p) +
       " directed pairs<br>\n";
  h += "data: <code>" + HtmlEscape(options.data.empty() ? "-" : options.data) + "</code><br>\n";
  h += "teacher: <code>" + HtmlEscape(options.teacher.empty() ? "-" : options.teacher) +
       "</code><br>\n";
  h += "student: <code>" + HtmlEscape(options.student.empty() ? "-" : options.student) +
       "</code></p>\n";
  h += "<p>w = w<sub>seq</sub> &middot; w<sub>pair</sub> &middot; w<sub>pix</sub> (METHOD.md "
       "&sect;5, Eqs. 8-11). Machine-readable: <a href=\"summary.json\">summary.json</a>.</p>\n";

  h += "<h2>Sequence gate</h2>\n<table>\n";
  h += "<tr><th class=\"name\">w_seq</th><td class=\"name\">" + yes_no(rel.w_seq) + "</td></tr>\n";
  h += "<tr><th class=\"name\">reason</th><td class=\"name\">" +
       HtmlEscape(rel.reason.empty() ? "-" : rel.reason) + "</td></tr>\n";
  h += "<tr><th class=\"name\">C_img</th><td class=\"name\">" + yes_no(rel.c_img) + "</td></tr>\n";
  h += "<tr><th class=\"name\">C_geo</th><td class=\"name\">" + yes_no(rel.c_geo) + "</td></tr>\n";
  h += "<tr><th class=\"name\">teacher valid</th><td class=\"name\">" +
       yes_no(rel.teacher.teacher_valid) +
       (rel.teacher.teacher_invalid_reason.empty()
            ? ""
            : " " + HtmlEscape(rel.teacher.teacher_invalid_reason)) +
       "</td></tr>\n";
  h += "<tr><th class=\"name\">rho_n = med(D<sup>stu</sup>) / med(D<sup>tea</sup>)</th><td>" +
       FormatNumber(rel.rho_n) + "</td></tr>\n";
  h += "<tr><th class=\"name\">pairs passing h_pair</th><td>" +
       FormatNumber(100.0 * rel.pair_pass_fraction, 1) + "%</td></tr>\n";
  h += "<tr><th class=\"name\">teacher median depth</th><td>" +
       FormatNumber(rel.teacher.window_median_depth) + "</td></tr>\n";
  h += "<tr><th class=\"name\">S<sub>k</sub> = mean w</th><td>" + FormatNumber(rel.mean_weight) +
       "</td></tr>\n</table>\n";

  h += "<h2>Term means</h2>\n<p>Over all pairs and pixels (0 where m = 0).</p>\n<table>\n<tr>";
  for (const auto& term : in.term_means) h += "<th>" + HtmlEscape(term.first) + "</th>";
  h += "</tr>\n<tr>";
  for (const auto& term : in.term_means) h += "<td>" + FormatNumber(term.second) + "</td>";
  h += "</tr>\n</table>\n";

  h += "<h2>Frames</h2>\n";
  h += options.redact ? std::string("<p>Pictures of the frames left out (redacted report).</p>\n")
                      : std::string("<figure><img src=\"frames.png\" alt=\"frames\"><figcaption>"
                                    "C_img per frame: green = pass, red = blank or blurred"
                                    "</figcaption></figure>\n");
  h += "<table>\n<tr><th>"
       "frame</th><th>C_img</th><th>exposed fraction</th><th>Laplacian variance</th><th>median "
       "depth</th></tr>\n";
  for (const Json& f : summary["frame_terms"]) {
    auto num = [](const Json& v, int precision) {
      return v.is_null() ? std::string("nan") : FormatNumber(v.get<double>(), precision);
    };
    h += "<tr><td>" + std::to_string(f["frame"].get<int64_t>()) + "</td><td>" +
         yes_no(f["c_img"].get<bool>()) + "</td><td>" + num(f["exposed_fraction"], 3) +
         "</td><td>" + num(f["laplacian_variance"], 6) + "</td><td>" + num(f["median_depth"], 3) +
         "</td></tr>\n";
  }
  h += "</table>\n";

  h += "<h2>Pair terms</h2>\n<figure><img src=\"pairs.png\" alt=\"pair terms\"><figcaption>row = "
       "source i, column = target j, VIRIDIS on [0, 1]</figcaption></figure>\n<div>\n";
  for (const auto& [name, m] : in.pair_terms) {
    h += MatrixTable(name, m, 3);
  }
  h += "</div>\n";

  h += "<h2>Pixel terms</h2>\n<p>One grid per term: row = source frame i, column = target frame "
       "j, each tile the term over the pixels of view i for the pair i &rarr; j (VIRIDIS on "
       "[0, 1], black where m = 0, the tile's mean in its corner); the diagonal shows frame "
       "i.</p>\n";
  for (const auto& [name, values] : in.terms) {
    if (options.redact) {
      h += "<p>" + HtmlEscape(name) + ": mean " + FormatNumber(values.mean().item<double>()) +
           " (grid left out: redacted report)</p>\n";
      continue;
    }
    h += "<figure><img src=\"" + HtmlEscape(name) + ".png\" alt=\"" + HtmlEscape(name) +
         "\"><figcaption>" + HtmlEscape(name) + ", mean " +
         FormatNumber(values.mean().item<double>()) + "</figcaption></figure>\n";
  }
  h += "</body>\n</html>\n";
  return h;
}

}  // namespace

Status ReliabilityReportOptions::Validate() const {
  if (tile_width < 16 || tile_width > 2048) {
    return InvalidArgumentError("ReliabilityReportOptions.tile_width = " +
                                std::to_string(tile_width) + ": must be in [16, 2048]");
  }
  return OkStatus();
}

TermGridLayout ComputeTermGridLayout(int64_t frames, int64_t height, int64_t width,
                                     const ReliabilityReportOptions& options) {
  TermGridLayout layout;
  layout.tile_width = std::max(1, options.tile_width);
  layout.tile_height =
      std::max(1, static_cast<int>(std::lround(static_cast<double>(height) * layout.tile_width /
                                               static_cast<double>(std::max<int64_t>(width, 1)))));
  layout.gap = kGap;
  layout.left = kRowHeaderWidth;
  layout.top = kTitleHeight + kHeaderHeight;
  const int s = static_cast<int>(std::max<int64_t>(frames, 1));
  layout.width =
      layout.TileX(s - 1) + layout.tile_width + kLegendMargin + kLegendBar + kLegendLabels;
  layout.height = layout.TileY(s - 1) + layout.tile_height + kBottomMargin;
  return layout;
}

Result<GroundTruthTeacher> GroundTruthAsTeacher(const data::WindowTensors& window) {
  if (!window.has_depth() || !window.has_poses() || !window.intrinsics.defined()) {
    return FailedPreconditionError("window '" + window.sequence + "' at frame " +
                                   std::to_string(window.start) + " has no " +
                                   (!window.has_depth()   ? "ground-truth depth"
                                    : !window.has_poses() ? "ground-truth poses"
                                                          : "pinhole camera (intrinsics)") +
                                   " to act as the teacher");
  }
  c10::NoGradGuard no_grad;
  const at::Tensor depth = window.depth.detach();
  at::Tensor ok = at::isfinite(depth) & (depth > 0);
  if (window.valid.defined()) ok = ok & window.valid.to(at::kBool);
  const at::Tensor largest =
      at::where(ok, depth, at::full_like(depth, -std::numeric_limits<double>::infinity()))
          .flatten(1)
          .amax(1)
          .to(at::kCPU, at::kDouble)
          .contiguous();
  for (int64_t i = 0; i < largest.size(0); ++i) {
    if (!(std::isfinite(largest[i].item<double>()))) {
      return FailedPreconditionError("window '" + window.sequence + "' at frame " +
                                     std::to_string(window.start) + ": ground-truth frame " +
                                     std::to_string(i) + " has no valid depth");
    }
  }
  GroundTruthTeacher out;
  out.filled_pixels = (~ok).sum().item<int64_t>();
  out.geometry.depth =
      at::where(ok, depth, largest.to(depth.options()).view({-1, 1, 1}).expand_as(depth));
  out.geometry.extrinsics = window.extrinsics;
  out.geometry.intrinsics = window.intrinsics;
  return out;
}

std::vector<std::pair<std::string, double>> TermMeans(const reliability::Reliability& rel) {
  std::vector<std::pair<std::string, double>> means;
  for (const auto& [name, values] : rel.NamedTerms()) {
    means.emplace_back(
        name, values.defined() ? values.detach().to(at::kDouble).mean().item<double>() : kNaN);
  }
  return means;
}

Status WriteReliabilityReport(const data::WindowTensors& window,
                              const reliability::Reliability& rel, const std::string& dir,
                              const ReliabilityReportOptions& options) {
  RETURN_IF_ERROR(options.Validate());
  auto log = GetLogger("reliability");
  c10::NoGradGuard no_grad;
  try {
    ASSIGN_OR_RETURN(const Inputs in, Prepare(window, rel));
    const fs::path root(dir);
    RETURN_IF_ERROR(MakeDirs(dir));
    const TermGridLayout layout = ComputeTermGridLayout(in.s, in.h, in.w, options);
    for (const auto& [name, values] : in.terms) {
      if (options.redact) break;
      const std::string subtitle = "(row i = source, column j = target)";
      RETURN_IF_ERROR(WritePng(TermGrid(in, name, values, layout, subtitle),
                               (root / (name + ".png")).string()));
    }
    RETURN_IF_ERROR(WritePng(PairPanels(in), (root / "pairs.png").string()));
    if (!options.redact) {
      RETURN_IF_ERROR(
          WritePng(FramesStrip(in, rel, layout, window.start), (root / "frames.png").string()));
    }
    const Json summary = Summary(window, rel, in, options);
    RETURN_IF_ERROR(WriteFileAtomically((root / "summary.json").string(), summary.dump(2) + "\n"));
    RETURN_IF_ERROR(WriteFileAtomically((root / "index.html").string(),
                                        Html(window, rel, in, options, summary)));
    log->info("reliability report dir={} w_seq={} S_k={:.4f} terms={}", dir, rel.w_seq,
              rel.mean_weight, in.terms.size());
  } catch (const c10::Error& e) {
    return InternalError(std::string("WriteReliabilityReport: LibTorch error: ") +
                         e.what_without_backtrace());
  } catch (const cv::Exception& e) {
    return InternalError(std::string("WriteReliabilityReport: OpenCV error: ") + e.what());
  }
  return OkStatus();
}

}  // namespace colon3r::report
