// `colon3r reliability --data DIR --format F [--start N] [--window-frames T] [--teacher W]
//  [--student W] [--config FILE] [--image-size N] [--intrinsics predicted|calibrated] --out DIR`:
// the METHOD.md §5 reliability of one window rendered for inspection
// (report::WriteReliabilityReport: one PNG grid per pixel term, pairs.png, frames.png,
// summary.json, index.html). The teacher is a checkpoint's prediction (depth, depth confidence,
// extrinsics, intrinsics) or, without --teacher, the window's ground truth
// (report::GroundTruthAsTeacher: depth with unlabelled pixels set to their frame's largest depth,
// relative extrinsics, calibrated pinhole K, no confidence); the student depth is --student's
// prediction or the teacher depth. --device runs the models and the reliability there (cpu, cuda,
// cuda:N); --repeat N also times N more runs of the reliability alone (after two warm-up runs,
// synchronised with the device) and prints their median and p90 in milliseconds, optionally as
// JSON (--json): the benchmark of the GPU issue's reliability row. Prints a short summary on
// stdout; logs go to stderr.
#include <c10/core/GradMode.h>
#include <nlohmann/json.hpp>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>

#include "colon3r/adaptation/run.hpp"
#include "colon3r/core/config.hpp"
#include "colon3r/core/file_util.hpp"
#include "colon3r/core/logging.hpp"
#include "colon3r/data/window_dataset.hpp"
#include "colon3r/data/windows.hpp"
#include "colon3r/idl/colon3r_config.pb.h"
#include "colon3r/model/checkpoint.hpp"
#include "colon3r/pipeline/evaluation.hpp"
#include "colon3r/reliability/options.hpp"
#include "colon3r/reliability/reliability.hpp"
#include "colon3r/report/reliability_report.hpp"
#include "colon3r/tensor/op_census.hpp"
#include "colon3r/tensor/torch_compat.hpp"
#include "bench_util.hpp"
#include "commands.hpp"

namespace colon3r::cli {
namespace {

namespace fs = std::filesystem;

Result<std::shared_ptr<model::Vggt>> LoadModel(const Flags& flags, const std::string& flag,
                                               const at::Device& device) {
  const std::string path = flags.Get(flag);
  auto vggt = model::LoadVggt(path, at::kFloat);
  if (!vggt.ok()) return vggt.status().WithContext("--" + flag + " " + path);
  (*vggt)->eval();
  (*vggt)->to(device);
  return *vggt;
}

Result<pipeline::PredictionTensors> Predict(model::Vggt& vggt, const data::WindowTensors& window,
                                            const at::Device& device, const std::string& flag) {
  c10::NoGradGuard no_grad;
  auto output = vggt.Forward(window.images.to(device).unsqueeze(0));
  if (!output.ok()) return output.status().WithContext("--" + flag + " prediction");
  return pipeline::PredictionTensors::FromModelOutput(*output);
}

// The window at --start of the first sequence under --data, or the first window of the dataset.
Result<data::WindowTensors> LoadTheWindow(const Flags& flags, data::DatasetFormat format,
                                          int64_t window_frames,
                                          const data::PrepareOptions& prepare) {
  const std::string root = flags.Get("data");
  if (!flags.Has("start")) {
    data::DatasetSpec spec;
    spec.format = format;
    spec.root = root;
    spec.window_frames = window_frames;
    spec.max_windows = 1;
    auto set = data::WindowDataset::Load(spec, prepare);
    if (!set.ok()) return set.status().WithContext("--data " + root);
    return set->window(0);
  }
  ASSIGN_OR_RETURN(const int64_t start, flags.GetIntAtLeast("start", 0));
  auto sequences = data::DiscoverSequences(format, root);
  if (!sequences.ok()) return sequences.status().WithContext("--data " + root);
  const std::string& path = sequences->front();
  auto seq = data::ReadDataset(format, path, {start, window_frames});
  if (!seq.ok()) {
    return seq.status().WithContext("--data " + path + " --start " + std::to_string(start));
  }
  if (static_cast<int64_t>(seq->size()) != window_frames) {
    return OutOfRangeError("--start " + std::to_string(start) + ": sequence '" + path + "' has " +
                           std::to_string(seq->size()) + " frames from there, " +
                           std::to_string(window_frames) + " needed (--window-frames)");
  }
  std::error_code ec;
  const fs::path relative = fs::relative(path, root, ec);
  seq->name = ec || relative.empty() || relative == "." ? fs::path(path).filename().string()
                                                        : relative.string();
  auto window = data::PrepareWindow(*seq, prepare, start);
  if (!window.ok()) return window.status().WithContext("--data " + path);
  return *window;
}

reliability::WindowGeometry OnDevice(reliability::WindowGeometry g, const at::Device& device) {
  for (at::Tensor* t : {&g.depth, &g.depth_conf, &g.extrinsics, &g.intrinsics}) {
    if (t->defined()) *t = t->to(device);
  }
  return g;
}

void Synchronize(const at::Device& device) {
  if (device.is_cuda()) CudaSynchronize();
}

// Milliseconds of `repeat` runs of `compute` after two warm-up runs, each synchronised.
template <typename Compute>
Result<std::vector<double>> TimeRuns(const Compute& compute, int64_t repeat,
                                     const at::Device& device) {
  std::vector<double> ms;
  for (int64_t i = -2; i < repeat; ++i) {
    Synchronize(device);
    const auto t0 = std::chrono::steady_clock::now();
    auto r = compute();
    if (!r.ok()) return r.status();
    Synchronize(device);
    const double dt =
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    if (i >= 0) ms.push_back(dt);
  }
  return ms;
}

Status ReportTimes(const Flags& flags, const data::WindowTensors& window, const at::Device& device,
                   const std::vector<double>& ms, const OpCounts& census) {
  const double median = Percentile(ms, 0.5), p90 = Percentile(ms, 0.9);
  const int64_t pairs = window.frames() * (window.frames() - 1);
  // The pixel terms' implementation (the window's camera is a pinhole one): one pass per
  // (pair, pixel), or the tensor operators (COLON3R_FUSED_RELIABILITY=off).
  const char* pixel_terms = reliability::FusedPairPixelsEnabled() ? "one pass" : "operators";
  std::printf("| device | pixel terms | frames | size | pairs | runs | median ms | p90 ms |\n");
  std::printf("|---|---|---|---|---|---|---|---|\n");
  std::printf("| %s | %s | %lld | %lldx%lld | %lld | %zu | %.2f | %.2f |\n",
              device.str().c_str(), pixel_terms, static_cast<long long>(window.frames()),
              static_cast<long long>(window.width()), static_cast<long long>(window.height()),
              static_cast<long long>(pairs), ms.size(), median, p90);
  // The operators of one more run: eager LibTorch pays a host cost per operator, and the device
  // reads at least the inputs' bytes (the floors of the two sides).
  const double op_us = device.is_cuda() ? EagerOpHostMicros() : -1.0;
  char cost[32] = "n/a", floor[32] = "-";
  if (op_us > 0) {
    std::snprintf(cost, sizeof(cost), "%.1f", op_us);
    std::snprintf(floor, sizeof(floor), "%.1f", census.top_level * op_us / 1000.0);
  }
  std::printf("\n| census | ATen ops | host syncs | input MB | host floor ms (%s us / op) |\n",
              cost);
  std::printf("|---|---|---|---|---|\n| %s | %lld | %lld | %.1f | %s |\n", device.str().c_str(),
              static_cast<long long>(census.top_level), static_cast<long long>(census.syncs),
              census.input_bytes / 1e6, floor);
  std::printf("most frequent:");
  for (const auto& [name, count] : census.Top(8)) {
    std::printf(" %s %lld,", name.c_str(), static_cast<long long>(count));
  }
  std::printf("\n");
  if (!flags.Has("json")) return OkStatus();
  nlohmann::json j = {{"device", device.str()}, {"pixel_terms", pixel_terms},
                      {"frames", window.frames()},
                      {"width", window.width()}, {"height", window.height()},
                      {"pairs", pairs},         {"runs_ms", ms},
                      {"median_ms", median},     {"p90_ms", p90}};
  j["census"] = {{"ops", census.top_level}, {"host_syncs", census.syncs},
                 {"input_mb", census.input_bytes / 1e6}, {"eager_op_host_us", op_us}};
  for (const auto& [name, count] : census.Top(12)) j["census"]["top"][name] = count;
  return WriteFileAtomically(flags.Get("json"), j.dump(2) + "\n").WithContext("--json");
}

// The `reliability` section of --config, or the defaults.
Result<reliability::ReliabilityOptions> OptionsOf(const Flags& flags) {
  reliability::ReliabilityOptions options;
  if (flags.Has("config")) {
    config::Colon3rConfig config;
    Status loaded = LoadConfig(flags.Get("config"), &config);
    if (!loaded.ok()) return loaded.WithContext("--config");
    options = reliability::ReliabilityOptions::FromConfig(config.reliability());
  }
  if (Status valid = options.Validate(); !valid.ok()) return valid.WithContext("--config");
  return options;
}

// Input size and patch: --image-size, else the first model's, else VGGT's defaults; a multiple
// of every given model's patch size.
Result<data::PrepareOptions> PrepareOf(const Flags& flags, const model::Vggt* teacher,
                                       const model::Vggt* student) {
  const model::Vggt* first = teacher ? teacher : student;
  int64_t image_size = first ? first->config().img_size : data::PrepareOptions().image_size;
  if (flags.Has("image-size")) {
    ASSIGN_OR_RETURN(image_size, flags.GetIntAtLeast("image-size", 14));
  }
  const int64_t patch = first ? first->config().patch_size : data::PrepareOptions().patch_size;
  for (const auto& [flag, m] : {std::pair{"teacher", teacher}, std::pair{"student", student}}) {
    if (m != nullptr && image_size % m->config().patch_size != 0) {
      return InvalidArgumentError("--image-size " + std::to_string(image_size) +
                                  ": must be a multiple of the --" + flag + " patch_size " +
                                  std::to_string(m->config().patch_size));
    }
  }
  if (image_size % patch != 0) {
    return InvalidArgumentError("--image-size " + std::to_string(image_size) +
                                ": must be a multiple of the patch size " + std::to_string(patch));
  }
  data::PrepareOptions prepare;
  prepare.image_size = static_cast<int>(image_size);
  prepare.patch_size = static_cast<int>(patch);
  return prepare;
}

struct TeacherSide {
  reliability::WindowGeometry geometry;
  std::string name;  // what the teacher is, for the report
};

// The teacher's geometry: the model's prediction, or the window's ground truth; with
// --intrinsics calibrated, the dataset's pinhole K.
Result<TeacherSide> TeacherOf(const Flags& flags, const data::WindowTensors& window,
                              model::Vggt* teacher_model, const at::Device& device) {
  TeacherSide t{{}, "ground truth"};
  if (teacher_model) {
    ASSIGN_OR_RETURN(const pipeline::PredictionTensors p,
                     Predict(*teacher_model, window, device, "teacher"));
    t.geometry.depth = p.depth;
    t.geometry.depth_conf = p.depth_conf;
    t.geometry.extrinsics = p.extrinsics;
    t.geometry.intrinsics = p.intrinsics;
    t.name = flags.Get("teacher");
  } else {
    auto gt = report::GroundTruthAsTeacher(window);
    if (!gt.ok()) {
      return gt.status().WithContext("--data " + flags.Get("data") +
                                     " (without --teacher the ground truth is the teacher)");
    }
    t.geometry = gt->geometry;
    if (gt->filled_pixels > 0) {
      t.name += " (" + std::to_string(gt->filled_pixels) +
                " unlabelled depth pixels set to their frame's largest depth)";
    }
  }
  if (flags.Get("intrinsics") == "calibrated") {
    if (!window.intrinsics.defined()) {
      return FailedPreconditionError("--intrinsics calibrated: the window of --data " +
                                     flags.Get("data") + " has no pinhole camera");
    }
    t.geometry.intrinsics = window.intrinsics;
    t.name += " (calibrated K)";
  }
  return t;
}

void PrintSummary(const data::WindowTensors& window, const reliability::Reliability& rel,
                  const std::string& teacher_name, const std::string& student_name,
                  const std::string& out) {
  std::printf("window: %s from frame %lld, %lld frames of %lldx%lld px, %lld pairs\n",
              window.sequence.c_str(), static_cast<long long>(window.start),
              static_cast<long long>(window.frames()), static_cast<long long>(window.width()),
              static_cast<long long>(window.height()),
              static_cast<long long>(window.frames() * (window.frames() - 1)));
  std::printf("teacher: %s\nstudent: %s\n", teacher_name.c_str(), student_name.c_str());
  std::printf("w_seq: %d (c_img %d, c_geo %d, rho_n %.4f, h_pair pass %.1f%%)\n", rel.w_seq ? 1 : 0,
              rel.c_img ? 1 : 0, rel.c_geo ? 1 : 0, rel.rho_n, 100.0 * rel.pair_pass_fraction);
  std::printf("reason: %s\n", rel.reason.empty() ? "-" : rel.reason.c_str());
  std::printf("S_k: %.6f\n", rel.mean_weight);
  std::printf("means:");
  for (const auto& [name, mean] : report::TermMeans(rel)) {
    std::printf(" %s %.4f", name.c_str(), mean);
  }
  std::printf("\nreport: %s\n", (fs::path(out) / "index.html").string().c_str());
  std::fflush(stdout);
}

Status RunReliability(const Flags& flags) {
  auto log = GetLogger("reliability");
  auto format = data::ResolveDatasetFormat(flags.Get("format"), flags.Get("data"));
  if (!format.ok()) return format.status().WithContext("--format");
  ASSIGN_OR_RETURN(const int64_t window_frames, flags.GetIntAtLeast("window-frames", 2));
  const std::string intrinsics = flags.Get("intrinsics");
  if (intrinsics != "predicted" && intrinsics != "calibrated") {
    return InvalidArgumentError("--intrinsics '" + intrinsics +
                                "': expected predicted or calibrated");
  }
  ASSIGN_OR_RETURN(const reliability::ReliabilityOptions options, OptionsOf(flags));
  ASSIGN_OR_RETURN(const at::Device device, adaptation::ParseDevice(flags.Get("device"), "--device"));
  ASSIGN_OR_RETURN(const int64_t repeat, flags.GetIntAtLeast("repeat", 0));
  std::shared_ptr<model::Vggt> teacher_model, student_model;
  if (flags.Has("teacher")) {
    ASSIGN_OR_RETURN(teacher_model, LoadModel(flags, "teacher", device));
  }
  if (flags.Has("student")) {
    ASSIGN_OR_RETURN(student_model, LoadModel(flags, "student", device));
  }
  ASSIGN_OR_RETURN(const data::PrepareOptions prepare,
                   PrepareOf(flags, teacher_model.get(), student_model.get()));
  ASSIGN_OR_RETURN(const data::WindowTensors window,
                   LoadTheWindow(flags, *format, window_frames, prepare));
  ASSIGN_OR_RETURN(TeacherSide teacher, TeacherOf(flags, window, teacher_model.get(), device));
  at::Tensor student_depth = teacher.geometry.depth;
  std::string student_name = "teacher depth";
  if (student_model) {
    ASSIGN_OR_RETURN(const pipeline::PredictionTensors p,
                     Predict(*student_model, window, device, "student"));
    student_depth = p.depth;
    student_name = flags.Get("student");
  }

  const reliability::WindowGeometry geometry = OnDevice(teacher.geometry, device);
  const at::Tensor images = window.images.to(device);
  student_depth = student_depth.to(device);
  auto compute = [&]() -> Result<reliability::Reliability> {
    auto t = reliability::ComputeTeacherReliability(images, geometry, options);
    if (!t.ok()) return t.status().WithContext(teacher_model ? "--teacher" : "ground-truth teacher");
    return reliability::CombineWithStudent(*t, student_depth, options);
  };
  ASSIGN_OR_RETURN(const reliability::Reliability rel, compute());
  if (repeat > 0) {
    ASSIGN_OR_RETURN(const std::vector<double> ms, TimeRuns(compute, repeat, device));
    OpCounts census;
    {
      OpCensus counting;  // one more run, untimed: the callbacks cost time
      auto counted = compute();
      if (!counted.ok()) return counted.status();
      census = counting.counts();
    }
    RETURN_IF_ERROR(ReportTimes(flags, window, device, ms, census));
  }

  report::ReliabilityReportOptions report_options;
  report_options.data = flags.Get("data") + " (" + data::DatasetFormatName(*format) + ")";
  report_options.teacher = teacher.name;
  report_options.student = student_name;
  report_options.redact = flags.GetSwitch("redact");
  const std::string out = flags.Get("out");
  if (Status written = report::WriteReliabilityReport(window, rel, out, report_options);
      !written.ok()) {
    return written.WithContext("--out " + out);
  }
  PrintSummary(window, rel, teacher.name, student_name, out);
  log->info("reliability data={} window={}@{} w_seq={} S_k={:.6f} out={}", flags.Get("data"),
            window.sequence, window.start, rel.w_seq, rel.mean_weight, out);
  return OkStatus();
}

}  // namespace

Command ReliabilityCommand() {
  return {
      "reliability",
      "render every reliability term of one window (METHOD.md §5: w_seq, w_pair, w_pix and its "
      "factors) as PNGs with a JSON summary and an HTML page",
      "colon3r reliability --data DIR [--format c3vd|simcol3d|video] --out DIR [--start N] "
      "[--window-frames T] [--teacher W.safetensors] [--student W.safetensors] [--config FILE] "
      "[--image-size N] [--intrinsics predicted|calibrated] [--device cpu|cuda[:N]] [--repeat N "
      "[--json FILE]] [--redact]",
      {
          {"data", "dataset root: a sequence or a folder of sequences", false, true, ""},
          {"format", "dataset layout: c3vd, simcol3d or video (default: detected)", false, false, ""},
          {"out", "report folder (<term>.png, pairs.png, frames.png, summary.json, index.html)",
           false, true, ""},
          {"start",
           "first frame of the window in the first sequence under --data (default: the first "
           "window of the dataset)",
           false, false, ""},
          {"window-frames", "frames per window S", false, false, "8"},
          {"teacher",
           "VGGT weights whose prediction is the teacher (default: the window's ground truth)",
           false, false, ""},
          {"student", "VGGT weights whose depth is the student's (default: the teacher depth)",
           false, false, ""},
          {"config", "Colon3R config file whose `reliability` section sets the options", false,
           false, ""},
          {"image-size",
           "input width in pixels (default: the teacher's or student's img_size, else 518)", false,
           false, ""},
          {"intrinsics",
           "teacher camera: predicted (the teacher's K, or the ground truth's) or calibrated (the "
           "dataset's pinhole camera)",
           false, false, "predicted"},
          {"device", "where the models and the reliability run: cpu, cuda or cuda:N", false, false,
           "cpu"},
          {"repeat",
           "also time this many runs of the reliability alone (after two warm-up runs) and print "
           "their median and p90",
           false, false, "0"},
          {"json", "with --repeat: also write the times as JSON to this file", false, false, ""},
          {"redact",
           "leave out the pictures that show the frames (frames.png, the pixel-term grids)", true,
           false, ""},
      },
      &RunReliability};
}

}  // namespace colon3r::cli
