// WriteEvaluationReport: metrics.md, metrics.json, report.html with its img/*.png, ply/*.ply.
#include "colon3r/report/evaluation_report.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "colon3r/core/file_util.hpp"
#include "colon3r/core/logging.hpp"
#include "report_render.hpp"

namespace colon3r::report {
namespace {

namespace fs = std::filesystem;
using pipeline::DescriptiveRow;
using pipeline::DescriptiveStats;
using pipeline::EvaluationResult;
using pipeline::PredictionTensors;
using pipeline::WindowEvaluation;

struct Column {
  const char* label;
  std::optional<double> metrics::MetricValues::*member;
};

// Display order and labels of the report's metric columns (those of MetricsTable::ToMarkdown).
constexpr Column kColumns[] = {
    {"AbsRel", &metrics::MetricValues::abs_rel},
    {"&delta;<sub>1</sub>", &metrics::MetricValues::delta1},
    {"L2", &metrics::MetricValues::pointmap_l2},
    {"p95", &metrics::MetricValues::pointmap_p95},
    {"RPE-rot (deg)", &metrics::MetricValues::rpe_rot_deg},
    {"RPE-trans (cm)", &metrics::MetricValues::rpe_trans},
    {"CV", &metrics::MetricValues::cv},
};

std::string FileStem(const std::string& sequence, const std::string& window_id) {
  std::string stem = sequence + "_" + window_id;
  for (char& c : stem) {
    const bool keep = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                      c == '.' || c == '_' || c == '-';
    if (!keep) c = '_';
  }
  return stem;
}

std::vector<const Column*> PresentColumns(const metrics::MetricsTable& table) {
  std::vector<const Column*> columns;
  if (table.empty()) return columns;
  const metrics::MetricValues& first = table.windows().front().values;
  for (const Column& column : kColumns) {
    if ((first.*column.member).has_value()) columns.push_back(&column);
  }
  return columns;
}

std::string MetricCells(const metrics::MetricValues& values,
                        const std::vector<const Column*>& columns) {
  std::string cells;
  for (const Column* column : columns) {
    const auto& v = values.*column->member;
    cells += "<td>" + (v ? FormatNumber(*v) : std::string("&ndash;")) + "</td>";
  }
  return cells;
}

std::string StatCells(const DescriptiveStats& s) {
  return "<td>" + FormatNumber(s.depth_median) + "</td><td>" + FormatNumber(s.depth_p05) +
         "</td><td>" + FormatNumber(s.depth_p95) + "</td><td>" + FormatNumber(s.point_spread) +
         "</td><td>" + FormatNumber(s.path_length) + "</td><td>" + FormatNumber(s.rotation_deg) +
         "</td>";
}

constexpr const char kStatHeader[] =
    "<th>depth median</th><th>depth p05</th><th>depth p95</th><th>point spread</th>"
    "<th>path length</th><th>rotation (deg)</th>";

// [S,H,W,3] uint8 RGB of the window's images.
at::Tensor ColorsOf(const data::WindowTensors& window) {
  return (window.images.detach().to(at::kFloat).clamp(0, 1) * 255.0)
      .round()
      .to(at::kByte)
      .permute({0, 2, 3, 1})
      .contiguous();
}

// Camera centres C = -R^T t [S,3] of world-to-camera extrinsics [S,3,4].
at::Tensor CameraCentres(const at::Tensor& extrinsics) {
  const at::Tensor e = extrinsics.to(at::kDouble);
  return -at::matmul(e.narrow(2, 0, 3).transpose(1, 2), e.narrow(2, 3, 1)).squeeze(-1);
}

at::Tensor GroundTruthMask(const data::WindowTensors& window) {
  at::Tensor mask = at::isfinite(window.depth) & (window.depth > 0);
  if (window.valid.defined()) mask = mask & (window.valid != 0);
  return mask;
}

// One row per frame: RGB | predicted depth | GT depth | |error| (or RGB | predicted depth |
// confidence without ground truth).
cv::Mat DepthStrip(const WindowEvaluation& e, int tile_width) {
  const data::WindowTensors& w = e.window;
  const PredictionTensors& pred = e.prediction;
  const int64_t frames = w.frames();
  const bool gt = w.has_depth();
  const bool conf = !gt && pred.depth_conf.defined();
  const at::Tensor pred_mask = at::isfinite(pred.depth) & (pred.depth > 0);
  at::Tensor gt_mask, error, error_mask;
  double lo = MaskedPercentile(pred.depth, pred_mask, 1);
  double hi = MaskedPercentile(pred.depth, pred_mask, 99);
  double error_hi = 0, conf_lo = 0, conf_hi = 0;
  if (gt) {
    gt_mask = GroundTruthMask(w);
    lo = std::fmin(lo, MaskedPercentile(w.depth, gt_mask, 1));
    hi = std::fmax(hi, MaskedPercentile(w.depth, gt_mask, 99));
    error = (pred.depth.to(at::kFloat) - w.depth.to(at::kFloat)).abs();
    error_mask = gt_mask & at::isfinite(error);
    error_hi = MaskedPercentile(error, error_mask, 99);
    if (!(error_hi > 0)) error_hi = 1e-6;
  }
  if (conf) {
    conf_lo = MaskedPercentile(pred.depth_conf, at::Tensor(), 1);
    conf_hi = MaskedPercentile(pred.depth_conf, at::Tensor(), 99);
  }
  if (!std::isfinite(lo) || !std::isfinite(hi)) lo = 0, hi = 1;

  const int width = static_cast<int>(w.width()), height = static_cast<int>(w.height());
  const double scale = std::min(1.0, static_cast<double>(tile_width) / width);
  const cv::Size tile(std::max(1, static_cast<int>(std::lround(width * scale))),
                      std::max(1, static_cast<int>(std::lround(height * scale))));
  const int columns = gt ? 4 : (conf ? 3 : 2);
  cv::Mat sheet(static_cast<int>(frames) * tile.height, columns * tile.width, CV_8UC3,
                cv::Scalar(0, 0, 0));
  for (int64_t s = 0; s < frames; ++s) {
    std::vector<cv::Mat> tiles;
    std::vector<std::string> labels;
    tiles.push_back(ImageToBgr(w.images[s]));
    labels.push_back("#" + std::to_string(w.start + s));
    tiles.push_back(ColorMap(pred.depth[s], pred_mask[s], lo, hi, cv::COLORMAP_TURBO));
    labels.push_back(s == 0 ? "pred " + FormatNumber(lo, 1) + "-" + FormatNumber(hi, 1) + " cm"
                            : "pred");
    if (gt) {
      tiles.push_back(ColorMap(w.depth[s], gt_mask[s], lo, hi, cv::COLORMAP_TURBO));
      labels.push_back("GT");
      tiles.push_back(ColorMap(error[s], error_mask[s], 0, error_hi, cv::COLORMAP_TURBO));
      labels.push_back(s == 0 ? "|err| 0-" + FormatNumber(error_hi, 2) + " cm" : "|err|");
    } else if (conf) {
      tiles.push_back(
          ColorMap(pred.depth_conf[s], at::Tensor(), conf_lo, conf_hi, cv::COLORMAP_VIRIDIS));
      labels.push_back(s == 0 ? "conf " + FormatNumber(conf_lo, 1) + "-" + FormatNumber(conf_hi, 1)
                              : "conf");
    }
    for (size_t c = 0; c < tiles.size(); ++c) {
      cv::Mat target = sheet(cv::Rect(static_cast<int>(c) * tile.width,
                                      static_cast<int>(s) * tile.height, tile.width, tile.height));
      cv::resize(tiles[c], target, tile, 0, 0, c == 0 ? cv::INTER_AREA : cv::INTER_NEAREST);
      Label(&target, labels[c]);
    }
  }
  return sheet;
}

// The predicted cloud (and the GT cloud beside it), each framed on its own extent.
cv::Mat CloudSnapshot(const WindowEvaluation& e, int width, int height) {
  const data::WindowTensors& w = e.window;
  const at::Tensor colors = ColorsOf(w);
  cv::Mat pred = RenderPointCloud(e.prediction.world_points, colors, width, height,
                                  CameraCentres(e.prediction.extrinsics));
  Label(&pred, "predicted");
  if (!w.world_points.defined() || !w.has_depth()) return pred;
  const at::Tensor index = at::nonzero(GroundTruthMask(w).reshape({-1})).squeeze(1);
  const at::Tensor gt_points = w.world_points.reshape({-1, 3}).index_select(0, index);
  const at::Tensor gt_colors = colors.reshape({-1, 3}).index_select(0, index);
  cv::Mat gt = RenderPointCloud(gt_points, gt_colors, width, height,
                                w.has_poses() ? CameraCentres(w.extrinsics) : at::Tensor());
  Label(&gt, "ground truth");
  cv::Mat both;
  cv::hconcat(pred, gt, both);
  cv::line(both, cv::Point(width, 0), cv::Point(width, height - 1), cv::Scalar(90, 90, 90), 1);
  return both;
}

Status MakeDir(const fs::path& path) {
  std::error_code ec;
  fs::create_directories(path, ec);
  if (ec) return IoError("cannot create report folder '" + path.string() + "': " + ec.message());
  return OkStatus();
}

struct DrawnWindow {
  const WindowEvaluation* window;
  std::string depth_png, cloud_png;  // relative to the report folder
};

std::string Html(const EvaluationResult& result, const ReportOptions& options,
                 const std::vector<DrawnWindow>& drawn, const std::string& ply) {
  const std::vector<const Column*> columns = PresentColumns(result.table);
  std::string metric_header;
  for (const Column* column : columns)
    metric_header += std::string("<th>") + column->label + "</th>";

  std::string h;
  h += "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>" +
       HtmlEscape(options.title) +
       "</title>\n<style>\n"
       "body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:2em;"
       "color:#222;max-width:1400px}\n"
       "table{border-collapse:collapse;margin:0.5em 0 1.5em}\n"
       "th,td{border:1px solid #ccc;padding:3px 8px;text-align:right;font-variant-numeric:"
       "tabular-nums}\n"
       "th{background:#f2f2f2}td.name,th.name{text-align:left}\ntr.all td{font-weight:bold}\n"
       "code{background:#f4f4f4;padding:1px 4px}\nfigure{display:inline-block;margin:0 1em 1em 0;"
       "vertical-align:top}\nfigcaption{font-size:0.85em;color:#555}\n"
       "img{image-rendering:pixelated;border:1px solid #999}\n"
       "section{border-top:1px solid #ddd;padding-top:0.5em}\n"
       "</style>\n</head>\n<body>\n";
  h += "<h1>" + HtmlEscape(options.title) + "</h1>\n<p>";
  h += "checkpoint: <code>" + HtmlEscape(options.checkpoint.empty() ? "-" : options.checkpoint) +
       "</code><br>\n";
  h += "data: <code>" + HtmlEscape(options.data.empty() ? "-" : options.data) + "</code><br>\n";
  h += "windows: " + std::to_string(result.windows.size()) + ", input " +
       std::to_string(result.image_width) + "&times;" + std::to_string(result.image_height) +
       " px, ground truth: " + (result.has_ground_truth ? "yes" : "no") + ", time " +
       FormatNumber(result.seconds, 1) + " s</p>\n";
  h += "<p>Depth and RPE-trans in cm without scale alignment; pointmaps normalised by their mean "
       "distance to the first camera; CV = unweighted cross-view depth residual (METHOD.md "
       "&sect;6). Metrics are means over windows.</p>\n";

  h += "<h2>Metrics</h2>\n<table>\n<tr><th class=\"name\">sequence</th><th>windows</th>" +
       metric_header + "</tr>\n";
  for (const metrics::SequenceRow& row : result.table.PerSequence()) {
    h += "<tr><td class=\"name\">" + HtmlEscape(row.sequence) + "</td><td>" +
         std::to_string(row.windows) + "</td>" + MetricCells(row.mean, columns) + "</tr>\n";
  }
  if (auto average = result.table.Average(); average.ok()) {
    h += "<tr class=\"all\"><td class=\"name\">all</td><td>" + std::to_string(result.table.size()) +
         "</td>" + MetricCells(*average, columns) + "</tr>\n";
  }
  h += "</table>\n";

  h += "<h2>Descriptive statistics</h2>\n<p>Of the prediction only (no ground truth needed): "
       "depth percentiles over all pixels, mean distance of the points to their centroid, "
       "camera path length and total rotation over the window.</p>\n<table>\n<tr><th "
       "class=\"name\">sequence</th><th>windows</th>" +
       std::string(kStatHeader) + "</tr>\n";
  for (const DescriptiveRow& row : pipeline::DescriptiveTable(result)) {
    h += std::string(row.sequence == "all" ? "<tr class=\"all\">" : "<tr>") +
         "<td class=\"name\">" + HtmlEscape(row.sequence) + "</td><td>" +
         std::to_string(row.windows) + "</td>" + StatCells(row.mean) + "</tr>\n";
  }
  h += "</table>\n";

  h += "<h2>Windows</h2>\n<table>\n<tr><th class=\"name\">sequence</th><th "
       "class=\"name\">window</th>" +
       metric_header + kStatHeader + "</tr>\n";
  for (const WindowEvaluation& w : result.windows) {
    h += "<tr><td class=\"name\">" + HtmlEscape(w.metrics.sequence) + "</td><td class=\"name\">" +
         HtmlEscape(w.metrics.window_id) + "</td>" + MetricCells(w.metrics.values, columns) +
         StatCells(w.stats) + "</tr>\n";
  }
  h += "</table>\n";

  if (!drawn.empty()) {
    h += "<h2>Window details</h2>\n";
    if (!ply.empty()) {
      h += "<p>Point cloud of the first window: <a href=\"" + HtmlEscape(ply) + "\">" +
           HtmlEscape(ply) + "</a> (PLY, first-camera frame, RGB).</p>\n";
    }
  }
  for (const DrawnWindow& d : drawn) {
    const WindowEvaluation& w = *d.window;
    h += "<section>\n<h3>" + HtmlEscape(w.metrics.sequence) + " / " +
         HtmlEscape(w.metrics.window_id) + "</h3>\n<table>\n<tr>" + metric_header + "</tr>\n<tr>" +
         MetricCells(w.metrics.values, columns) + "</tr>\n</table>\n";
    h += "<figure><img src=\"" + HtmlEscape(d.depth_png) + "\" alt=\"depth strip\"><figcaption>" +
         (w.window.has_depth()
              ? "RGB | predicted depth | GT depth | |error| (TURBO, depth range shared)"
              : "RGB | predicted depth (TURBO) | depth confidence") +
         "</figcaption></figure>\n";
    h += "<figure><img src=\"" + HtmlEscape(d.cloud_png) + "\" alt=\"point cloud\"><figcaption>" +
         std::string(w.window.has_depth() && w.window.world_points.defined()
                         ? "predicted | ground-truth point cloud"
                         : "predicted point cloud") +
         ", oblique view, red = camera path</figcaption></figure>\n</section>\n";
  }
  h += "</body>\n</html>\n";
  return h;
}

}  // namespace

Status WriteEvaluationReport(const EvaluationResult& result, const std::string& dir,
                             const ReportOptions& options) {
  if (options.image_windows < 0) {
    return InvalidArgumentError("ReportOptions.image_windows = " +
                                std::to_string(options.image_windows) + ": must be >= 0");
  }
  if (options.tile_width < 1 || options.snapshot_width < 1 || options.snapshot_height < 1) {
    return InvalidArgumentError(
        "ReportOptions.tile_width / snapshot_width / snapshot_height must be >= 1");
  }
  auto log = GetLogger("eval");
  const fs::path root(dir);
  RETURN_IF_ERROR(MakeDir(root));
  RETURN_IF_ERROR(WriteFileAtomically((root / "metrics.md").string(),
                                      "# " + options.title + "\n\ncheckpoint: `" +
                                          options.checkpoint + "`  \ndata: `" + options.data +
                                          "`\n\n" + pipeline::EvaluationToMarkdown(result)));
  RETURN_IF_ERROR(WriteFileAtomically((root / "metrics.json").string(),
                                      pipeline::EvaluationToJson(result) + "\n"));

  std::vector<DrawnWindow> drawn;
  std::string ply;
  std::set<std::string> stems;
  try {
    for (const WindowEvaluation& w : result.windows) {
      if (static_cast<int64_t>(drawn.size()) >= options.image_windows) break;
      if (!w.prediction.depth.defined() || !w.window.images.defined()) continue;
      if (drawn.empty()) {
        RETURN_IF_ERROR(MakeDir(root / "img"));
        RETURN_IF_ERROR(MakeDir(root / "ply"));
      }
      std::string stem = FileStem(w.metrics.sequence, w.metrics.window_id);
      for (int k = 2; !stems.insert(stem).second; ++k) {
        stem = FileStem(w.metrics.sequence, w.metrics.window_id) + "_" + std::to_string(k);
      }
      DrawnWindow d{&w, "img/" + stem + "_depth.png", "img/" + stem + "_cloud.png"};
      RETURN_IF_ERROR(WritePng(DepthStrip(w, options.tile_width), (root / d.depth_png).string()));
      RETURN_IF_ERROR(WritePng(CloudSnapshot(w, options.snapshot_width, options.snapshot_height),
                               (root / d.cloud_png).string()));
      if (ply.empty()) {
        ply = "ply/" + stem + "_pred.ply";
        ASSIGN_OR_RETURN(
            const int64_t vertices,
            WritePly(w.prediction.world_points, ColorsOf(w.window), (root / ply).string(),
                     at::Tensor(), "Colon3R predicted pointmap (first camera frame, OpenCV axes)"));
        log->info("report ply={} vertices={}", ply, vertices);
      }
      drawn.push_back(std::move(d));
    }
  } catch (const c10::Error& e) {
    return InternalError(std::string("WriteEvaluationReport: LibTorch error: ") +
                         e.what_without_backtrace());
  } catch (const cv::Exception& e) {
    return InternalError(std::string("WriteEvaluationReport: OpenCV error: ") + e.what());
  }
  RETURN_IF_ERROR(
      WriteFileAtomically((root / "report.html").string(), Html(result, options, drawn, ply)));
  log->info("report dir={} windows={} drawn={}", dir, result.windows.size(), drawn.size());
  return OkStatus();
}

}  // namespace colon3r::report
