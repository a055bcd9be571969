// `colon3r eval --checkpoint C --data DIR --format F [--protocol P] [--json] [--out REPORT_DIR]
//  [--max-windows N] [--image-size N] [--stride N] [--window-frames T] [--report-windows N]
//  [--intrinsics predicted|calibrated] [--device cpu|cuda]`: the METHOD.md §6 evaluation of a
// checkpoint on a dataset. Prints the Markdown table (per sequence and overall, then the
// descriptive statistics) or, with --json, the JSON of metrics.json and nothing else on stdout;
// logs go to stderr. --out writes the report folder (metrics.md, metrics.json, report.html with
// img/, ply/).
#include <cstdio>
#include <string>

#include "colon3r/core/logging.hpp"
#include "colon3r/data/window_dataset.hpp"
#include "colon3r/data/windows.hpp"
#include "colon3r/model/checkpoint.hpp"
#include "colon3r/pipeline/evaluation.hpp"
#include "colon3r/report/evaluation_report.hpp"
#include "commands.hpp"

namespace colon3r::cli {
namespace {

Status RunEval(const Flags& flags) {
  auto log = GetLogger("eval");
  auto format = data::ResolveDatasetFormat(flags.Get("format"), flags.Get("data"));
  if (!format.ok()) return format.status().WithContext("--format");
  ASSIGN_OR_RETURN(const int64_t max_windows, flags.GetIntAtLeast("max-windows", 0));
  ASSIGN_OR_RETURN(const int64_t stride, flags.GetIntAtLeast("stride", 0));
  ASSIGN_OR_RETURN(const int64_t window_frames, flags.GetIntAtLeast("window-frames", 2));
  ASSIGN_OR_RETURN(int64_t report_windows, flags.GetIntAtLeast("report-windows", 0));
  // --redact: no picture or point cloud of a window (they show the patient's frames); the
  // metrics files and report.html's tables are still written.
  if (flags.GetSwitch("redact")) report_windows = 0;
  pipeline::EvalOptions eval;
  eval.device = flags.Get("device");
  eval.max_windows = max_windows;
  const std::string intrinsics = flags.Get("intrinsics");
  if (intrinsics != "predicted" && intrinsics != "calibrated") {
    return InvalidArgumentError("--intrinsics '" + intrinsics +
                                "': expected predicted or calibrated");
  }
  eval.calibrated_intrinsics = intrinsics == "calibrated";
  if (auto valid = eval.Validate(); !valid.ok()) return valid.WithContext("--device");

  const std::string checkpoint = flags.Get("checkpoint");
  auto model = model::LoadVggt(checkpoint, at::kFloat);
  if (!model.ok()) return model.status().WithContext("--checkpoint " + checkpoint);
  const int64_t patch = (*model)->config().patch_size;
  int64_t image_size = (*model)->config().img_size;
  if (flags.Has("image-size")) {
    ASSIGN_OR_RETURN(image_size, flags.GetIntAtLeast("image-size", patch));
    if (image_size % patch != 0) {
      return InvalidArgumentError("--image-size " + std::to_string(image_size) +
                                  ": must be a multiple of the checkpoint's patch_size " +
                                  std::to_string(patch));
    }
  }

  data::DatasetSpec spec;
  spec.format = *format;
  spec.root = flags.Get("data");
  spec.protocol = flags.Get("protocol");
  spec.window_frames = window_frames;
  spec.stride = stride;
  spec.max_windows = max_windows;
  data::PrepareOptions prepare;
  prepare.image_size = static_cast<int>(image_size);
  prepare.patch_size = static_cast<int>(patch);
  auto windows = data::WindowDataset::Load(spec, prepare);
  if (!windows.ok()) {
    return windows.status().WithContext(
        "--data " + spec.root + (spec.protocol.empty() ? "" : " --protocol " + spec.protocol));
  }

  const bool write_report = flags.Has("out");
  if (write_report) eval.keep_predictions = report_windows;
  ASSIGN_OR_RETURN(const pipeline::EvaluationResult result,
                   pipeline::Evaluate(**model, *windows, eval));
  log->info(
      "eval checkpoint={} data={} format={} windows={} size={}x{} ground_truth={} time_s={:.1f}",
      checkpoint, spec.root, data::DatasetFormatName(spec.format), result.windows.size(),
      result.image_width, result.image_height, result.has_ground_truth, result.seconds);

  if (write_report) {
    report::ReportOptions options;
    options.checkpoint = checkpoint;
    options.data = spec.root + " (" + data::DatasetFormatName(spec.format) +
                   (spec.protocol.empty() ? "" : ", protocol " + spec.protocol) + ")";
    options.image_windows = report_windows;
    const std::string out = flags.Get("out");
    Status written = report::WriteEvaluationReport(result, out, options);
    if (!written.ok()) return written.WithContext("--out " + out);
  }
  if (flags.GetSwitch("json")) {
    std::printf("%s\n", pipeline::EvaluationToJson(result).c_str());
  } else {
    std::printf("%s", pipeline::EvaluationToMarkdown(result).c_str());
  }
  std::fflush(stdout);
  return OkStatus();
}

}  // namespace

Command EvalCommand() {
  return {
      "eval",
      "evaluate a checkpoint on a dataset (METHOD.md §6: AbsRel, delta_1, pointmap L2/p95, RPE, "
      "CV) and optionally write an HTML/Markdown/JSON report",
      "colon3r eval --checkpoint C --data DIR [--format c3vd|simcol3d|video] [--protocol P] "
      "[--json] [--out REPORT_DIR] [--max-windows N] [--image-size N] [--stride N] "
      "[--window-frames T] [--report-windows N] [--intrinsics predicted|calibrated] "
      "[--device cpu|cuda]",
      {
          {"checkpoint", "VGGT weights (official model.safetensors or a Colon3R checkpoint)", false,
           true, ""},
          {"data", "dataset root: a sequence or a folder of sequences", false, true, ""},
          {"format", "dataset layout: c3vd, simcol3d or video (default: detected)", false, false, ""},
          {"protocol", "protocol file (configs/protocols/*.txt) listing the windows", false, false,
           ""},
          {"json", "print the JSON of metrics.json instead of the Markdown table", true, false, ""},
          {"out", "write the report (metrics.md, metrics.json, report.html, img/, ply/) here",
           false, false, ""},
          {"max-windows", "evaluate only the first N windows (0 = all)", false, false, "0"},
          {"image-size", "model input width in pixels (default: the checkpoint's img_size)", false,
           false, ""},
          {"stride", "frames between window starts without --protocol (0 = window frames)", false,
           false, "0"},
          {"window-frames", "frames per window T without --protocol", false, false, "8"},
          {"report-windows", "windows drawn in report.html", false, false, "8"},
          {"redact",
           "leave the windows' pictures and point clouds out of the report (--report-windows 0)",
           true, false, ""},
          {"intrinsics",
           "camera of the CV residual: predicted (from the predicted field of view) or calibrated "
           "(the dataset's pinhole camera where it has one)",
           false, false, "predicted"},
          {"device", "cpu or cuda", false, false, "cpu"},
      },
      &RunEval};
}

}  // namespace colon3r::cli
