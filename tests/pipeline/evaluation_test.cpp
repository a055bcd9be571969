// Specifications of the METHOD.md §6 evaluation: Evaluate on simulator windows read back through
// WindowDataset::Load (with and without ground truth), the oracle (ground truth as prediction),
// metric depth without scale alignment, descriptive statistics of a known trajectory, and the
// report folder (files, images referenced by the HTML, PLY vertex count).
#include "colon3r/pipeline/evaluation.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <regex>
#include <set>
#include <sstream>
#include <string>

#include "colon3r/core/file_util.hpp"
#include "colon3r/data/simulator.hpp"
#include "colon3r/data/video.hpp"
#include "colon3r/data/windows.hpp"
#include "colon3r/model/vggt.hpp"
#include "colon3r/testing/paths.hpp"
#include "colon3r/testing/status_matchers.hpp"

namespace colon3r::pipeline {
namespace {

namespace fs = std::filesystem;
using ::colon3r::testing::StatusIs;
using ::colon3r::testing::TempDir;
using ::testing::AllOf;
using ::testing::HasSubstr;

constexpr int kWidth = 112, kHeight = 84, kFrames = 8, kWindowFrames = 4;
constexpr double kPi = 3.14159265358979323846;

// 8 frames of the synthetic (pinhole) simulator domain written as <root>/seq_a in the video
// layout with ground truth (gt/), i.e. 2 non-overlapping windows of 4 frames.
void WriteSimulatedVideo(const std::string& root) {
  auto options = data::LoadSimulatorPreset("synthetic");
  ASSERT_OK(options);
  ASSERT_OK_AND_ASSIGN(const data::ColonSimulator sim, data::ColonSimulator::Create(*options, 3));
  ASSERT_OK_AND_ASSIGN(data::Sequence seq, sim.Render(kFrames, kWidth, kHeight));
  seq.name = "seq_a";
  ASSERT_OK(data::WriteDataset(data::DatasetFormat::kVideo, seq, root + "/seq_a"));
}

Result<WindowDataset> LoadWindows(const std::string& root) {
  DatasetSpec spec;
  spec.format = data::DatasetFormat::kVideo;
  spec.root = root;
  spec.window_frames = kWindowFrames;
  data::PrepareOptions prepare;
  prepare.image_size = kWidth;
  return WindowDataset::Load(spec, prepare);
}

std::shared_ptr<model::Vggt> TinyModel() {
  model::VggtConfig config = model::VggtConfig::Small();
  config.img_size = kWidth;
  auto model = model::CreateVggt(config, 11);
  EXPECT_OK(model);
  return model.ok() ? *model : nullptr;
}

bool Finite(const std::optional<double>& v) { return v.has_value() && std::isfinite(*v); }

PredictionTensors GroundTruthAsPrediction(const data::WindowTensors& w) {
  PredictionTensors p;
  p.depth = w.depth.clone();
  p.world_points = w.world_points.clone();
  p.extrinsics = w.extrinsics.clone();
  p.intrinsics = w.intrinsics.clone();
  return p;
}

class EvaluationTest : public ::testing::Test {
 protected:
  void SetUp() override {
    WriteSimulatedVideo(dir_.path());
    if (HasFatalFailure()) return;
    model_ = TinyModel();
  }

  TempDir dir_;
  std::shared_ptr<model::Vggt> model_;
};

TEST_F(EvaluationTest, WithGroundTruthGivesTheSixMetricsAndCvForEveryWindow) {
  ASSERT_OK_AND_ASSIGN(const WindowDataset windows, LoadWindows(dir_.path()));
  ASSERT_EQ(windows.size(), 2);
  ASSERT_TRUE(windows.has_ground_truth());
  model_->train();
  // A random model's field of view can be degenerate (fx = inf): CV on the calibrated camera.
  EvalOptions options;
  options.calibrated_intrinsics = true;
  ASSERT_OK_AND_ASSIGN(const EvaluationResult result, Evaluate(*model_, windows, options));
  EXPECT_TRUE(model_->is_training()) << "Evaluate must restore the training flag";
  EXPECT_TRUE(result.has_ground_truth);
  ASSERT_EQ(result.table.size(), 2);
  ASSERT_EQ(result.windows.size(), 2u);
  EXPECT_EQ(result.image_width, kWidth);
  EXPECT_EQ(result.image_height, kHeight);
  const char* ids[] = {"0000", "0004"};
  for (int i = 0; i < 2; ++i) {
    const metrics::WindowMetrics& row = result.table.windows()[i];
    EXPECT_EQ(row.window_id, ids[i]);
    EXPECT_EQ(row.sequence, "seq_a");
    const metrics::MetricValues& v = row.values;
    EXPECT_TRUE(Finite(v.abs_rel) && Finite(v.pointmap_l2) && Finite(v.pointmap_p95) &&
                Finite(v.rpe_rot_deg) && Finite(v.rpe_trans) && Finite(v.cv))
        << metrics::ToJson(v);
    ASSERT_TRUE(Finite(v.delta1));
    EXPECT_GE(*v.delta1, 0.0);
    EXPECT_LE(*v.delta1, 1.0);
    EXPECT_GE(*v.pointmap_p95, 0.0);
    EXPECT_GT(*v.cv, 0.0);
    const DescriptiveStats& s = result.windows[i].stats;
    EXPECT_TRUE(std::isfinite(s.depth_median) && std::isfinite(s.point_spread) &&
                std::isfinite(s.path_length) && std::isfinite(s.rotation_deg));
    EXPECT_LE(s.depth_p05, s.depth_median);
    EXPECT_LE(s.depth_median, s.depth_p95);
    EXPECT_GT(s.depth_p05, 0.0);  // VGGT depth is exp-activated
    // Predictions are kept only on request.
    EXPECT_FALSE(result.windows[i].prediction.depth.defined());
  }
  ASSERT_OK_AND_ASSIGN(const metrics::MetricValues average, result.table.Average());
  EXPECT_NEAR(
      *average.abs_rel,
      (*result.table.windows()[0].values.abs_rel + *result.table.windows()[1].values.abs_rel) / 2,
      1e-12);
}

TEST_F(EvaluationTest, MaxWindowsLimitsTheWindowsEvaluated) {
  ASSERT_OK_AND_ASSIGN(const WindowDataset windows, LoadWindows(dir_.path()));
  EvalOptions options;
  options.max_windows = 1;
  options.cross_view = false;
  ASSERT_OK_AND_ASSIGN(const EvaluationResult result, Evaluate(*model_, windows, options));
  ASSERT_EQ(result.table.size(), 1);
  EXPECT_FALSE(result.table.windows()[0].values.cv.has_value());
  EXPECT_TRUE(Finite(result.table.windows()[0].values.abs_rel));
}

TEST_F(EvaluationTest, WithoutGroundTruthGivesOnlyCvAndDescriptiveStatistics) {
  ASSERT_OK(RemoveTree((fs::path(dir_.path()) / "seq_a" / data::kVideoGroundTruthDir).string()));
  ASSERT_OK_AND_ASSIGN(const WindowDataset windows, LoadWindows(dir_.path()));
  ASSERT_EQ(windows.size(), 2);
  ASSERT_FALSE(windows.has_ground_truth());
  EvalOptions options;
  options.cross_view = false;            // ignored without ground truth: CV is the only metric
  options.calibrated_intrinsics = true;  // camera_intrinsics.txt beside the video
  ASSERT_OK_AND_ASSIGN(const EvaluationResult result, Evaluate(*model_, windows, options));
  EXPECT_FALSE(result.has_ground_truth);
  ASSERT_EQ(result.table.size(), 2);
  for (const metrics::WindowMetrics& row : result.table.windows()) {
    const metrics::MetricValues& v = row.values;
    EXPECT_FALSE(v.abs_rel || v.delta1 || v.pointmap_l2 || v.pointmap_p95 || v.rpe_rot_deg ||
                 v.rpe_trans);
    EXPECT_TRUE(Finite(v.cv)) << metrics::ToJson(v);
  }
  for (const WindowEvaluation& w : result.windows) {
    EXPECT_GT(w.stats.depth_median, 0.0);
    EXPECT_GT(w.stats.point_spread, 0.0);
  }
  const nlohmann::json json = nlohmann::json::parse(EvaluationToJson(result));
  EXPECT_TRUE(json.contains("cv"));
  EXPECT_FALSE(json.contains("abs_rel"));
  EXPECT_EQ(json["windows"], 2);
  EXPECT_TRUE(json["descriptive"].contains("depth_median"));
  EXPECT_TRUE(json["per_window"][1]["descriptive"].contains("rotation_deg"));
}

TEST_F(EvaluationTest, GroundTruthAsPredictionIsPerfect) {
  ASSERT_OK_AND_ASSIGN(const WindowDataset windows, LoadWindows(dir_.path()));
  const data::WindowTensors& w = windows.window(1);
  ASSERT_TRUE(w.intrinsics.defined());
  ASSERT_OK_AND_ASSIGN(const metrics::WindowMetrics m,
                       EvaluateWindowPrediction(w, GroundTruthAsPrediction(w)));
  EXPECT_EQ(m.window_id, "0004");
  const metrics::MetricValues& v = m.values;
  ASSERT_TRUE(v.abs_rel && v.delta1 && v.pointmap_l2 && v.pointmap_p95 && v.rpe_rot_deg &&
              v.rpe_trans && v.cv);
  EXPECT_EQ(*v.abs_rel, 0.0);
  EXPECT_EQ(*v.delta1, 1.0);
  EXPECT_NEAR(*v.pointmap_l2, 0.0, 1e-12);
  EXPECT_NEAR(*v.pointmap_p95, 0.0, 1e-12);
  // float32 rotations: trace(R^T R) = 3 - O(1e-7), and acos(1 - e) ~ sqrt(2 e) ~ 3e-3 degrees.
  EXPECT_NEAR(*v.rpe_rot_deg, 0.0, 1e-2);
  EXPECT_NEAR(*v.rpe_trans, 0.0, 1e-9);
  // Exact depth transferred through exact poses: only bilinear sampling at depth edges is left.
  ASSERT_OK_AND_ASSIGN(const DescriptiveStats stats,
                       ComputeDescriptiveStats(GroundTruthAsPrediction(w)));
  EXPECT_LT(*v.cv, 0.02 * stats.depth_median);
}

TEST_F(EvaluationTest, DepthIsScoredWithoutScaleAlignmentAndPointmapsScaleFree) {
  ASSERT_OK_AND_ASSIGN(const WindowDataset windows, LoadWindows(dir_.path()));
  const data::WindowTensors& w = windows.window(0);
  PredictionTensors twice = GroundTruthAsPrediction(w);
  twice.depth = twice.depth * 2;
  twice.world_points = twice.world_points * 2;
  WindowEvalOptions no_cv;
  no_cv.cross_view = false;
  ASSERT_OK_AND_ASSIGN(const metrics::WindowMetrics m, EvaluateWindowPrediction(w, twice, no_cv));
  EXPECT_NEAR(*m.values.abs_rel, 1.0, 1e-6);      // |2d - d| / d
  EXPECT_EQ(*m.values.delta1, 0.0);               // ratio 2 > 1.25 everywhere
  EXPECT_NEAR(*m.values.pointmap_l2, 0.0, 1e-6);  // each pointmap normalised by its own scale
  EXPECT_FALSE(m.values.cv.has_value());
}

TEST_F(EvaluationTest, DegeneratePredictedCameraGivesNanCvRatherThanAnError) {
  ASSERT_OK_AND_ASSIGN(const WindowDataset windows, LoadWindows(dir_.path()));
  const data::WindowTensors& w = windows.window(0);
  PredictionTensors p = GroundTruthAsPrediction(w);
  p.intrinsics.select(1, 0).select(1, 0).fill_(std::numeric_limits<float>::infinity());  // fx
  ASSERT_OK_AND_ASSIGN(const metrics::WindowMetrics predicted, EvaluateWindowPrediction(w, p));
  ASSERT_TRUE(predicted.values.cv.has_value());
  EXPECT_TRUE(std::isnan(*predicted.values.cv));
  EXPECT_EQ(*predicted.values.abs_rel, 0.0);  // the other metrics are unaffected
  // The calibrated camera of the window replaces the predicted one on request.
  WindowEvalOptions calibrated;
  calibrated.calibrated_intrinsics = true;
  ASSERT_OK_AND_ASSIGN(const metrics::WindowMetrics m, EvaluateWindowPrediction(w, p, calibrated));
  EXPECT_TRUE(std::isfinite(*m.values.cv));
}

TEST_F(EvaluationTest, MismatchedPredictionShapeNamesTheTensor) {
  ASSERT_OK_AND_ASSIGN(const WindowDataset windows, LoadWindows(dir_.path()));
  const data::WindowTensors& w = windows.window(0);
  PredictionTensors p = GroundTruthAsPrediction(w);
  p.world_points = p.world_points.narrow(1, 0, kHeight - 14);
  EXPECT_THAT(EvaluateWindowPrediction(w, p).status(),
              StatusIs(StatusCode::kInvalidArgument,
                       AllOf(HasSubstr("window seq_a/0000"), HasSubstr("'world_points'"),
                             HasSubstr("[4,84,112,3]"))));
}

TEST(EvalOptions, ValidateNamesTheField) {
  EvalOptions options;
  options.device = "tpu";
  EXPECT_THAT(options.Validate(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("EvalOptions.device")));
  options = {};
  options.max_windows = -1;
  EXPECT_THAT(options.Validate(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("EvalOptions.max_windows")));
  EXPECT_OK(EvalOptions().Validate());
}

// Camera i at centre (0, 0, i) cm turned by 10 i degrees about y: 3 steps of 1 cm and 10 degrees;
// points at x = -2 and x = +2 (spread 2); depths 1 .. 16.
TEST(DescriptiveStats, PathLengthRotationAndSpreadOfAKnownWindow) {
  constexpr int64_t s = 4, h = 2, w = 2;
  PredictionTensors p;
  p.depth = at::arange(1, s * h * w + 1, at::kFloat).view({s, h, w});
  p.world_points = at::zeros({s, h, w, 3}, at::kFloat);
  p.world_points.select(-1, 0).select(2, 0).fill_(-2.0f);
  p.world_points.select(-1, 0).select(2, 1).fill_(2.0f);
  p.world_points.select(-1, 2).fill_(5.0f);
  std::vector<at::Tensor> poses;
  for (int64_t i = 0; i < s; ++i) {
    const double a = 10.0 * static_cast<double>(i) * kPi / 180.0;
    const at::Tensor r =
        at::tensor({std::cos(a), 0.0, std::sin(a), 0.0, 1.0, 0.0, -std::sin(a), 0.0, std::cos(a)},
                   at::kDouble)
            .view({3, 3});
    const at::Tensor centre = at::tensor({0.0, 0.0, static_cast<double>(i)}, at::kDouble);
    poses.push_back(at::cat({r, -at::matmul(r, centre).view({3, 1})}, 1));  // t = -R C
  }
  p.extrinsics = at::stack(poses).to(at::kFloat);
  ASSERT_OK_AND_ASSIGN(const DescriptiveStats stats, ComputeDescriptiveStats(p));
  EXPECT_NEAR(stats.depth_median, 8.5, 1e-9);
  EXPECT_NEAR(stats.depth_p05, 1 + 0.05 * 15, 1e-9);  // numpy's linear rule over 1 .. 16
  EXPECT_NEAR(stats.depth_p95, 1 + 0.95 * 15, 1e-9);
  EXPECT_NEAR(stats.point_spread, 2.0, 1e-6);
  EXPECT_NEAR(stats.path_length, 3.0, 1e-5);
  EXPECT_NEAR(stats.rotation_deg, 30.0, 1e-3);
}

TEST(DescriptiveStats, RejectsADepthWithoutFiniteValues) {
  PredictionTensors p;
  p.depth = at::full({2, 2, 2}, std::numeric_limits<float>::quiet_NaN());
  p.world_points = at::zeros({2, 2, 2, 3});
  p.extrinsics = at::zeros({2, 3, 4});
  EXPECT_THAT(ComputeDescriptiveStats(p).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("no finite value")));
}

// The PLY's declared vertex count and its binary payload (15 bytes a vertex).
int64_t PlyVertices(const std::string& path, int64_t* payload_vertices) {
  auto bytes = ReadFileToString(path);
  EXPECT_OK(bytes);
  if (!bytes.ok()) return -1;
  const size_t end = bytes->find("end_header\n");
  EXPECT_NE(end, std::string::npos);
  const std::string header = bytes->substr(0, end);
  EXPECT_THAT(header, HasSubstr("format binary_little_endian 1.0"));
  EXPECT_THAT(header, HasSubstr("property uchar red"));
  const std::smatch match = [&] {
    std::smatch m;
    std::regex_search(header, m, std::regex("element vertex (\\d+)"));
    return m;
  }();
  EXPECT_EQ(match.size(), 2u);
  const size_t payload = bytes->size() - end - std::string("end_header\n").size();
  EXPECT_EQ(payload % 15, 0u);
  *payload_vertices = static_cast<int64_t>(payload / 15);
  return match.size() == 2 ? std::stoll(match[1].str()) : -1;
}

TEST_F(EvaluationTest, ReportWritesTablesImagesAndAPointCloud) {
  ASSERT_OK_AND_ASSIGN(const WindowDataset windows, LoadWindows(dir_.path()));
  EvalOptions options;
  options.keep_predictions = 1;
  ASSERT_OK_AND_ASSIGN(const EvaluationResult result, Evaluate(*model_, windows, options));
  ASSERT_TRUE(result.windows[0].prediction.depth.defined());
  ASSERT_FALSE(result.windows[1].prediction.depth.defined());
  const fs::path out = fs::path(dir_.path()) / "report";
  ReportOptions report;
  report.checkpoint = "tiny<random>.safetensors";
  report.data = dir_.path();
  ASSERT_OK(WriteEvaluationReport(result, out.string(), report));

  for (const char* name : {"metrics.md", "metrics.json", "report.html"}) {
    EXPECT_TRUE(fs::is_regular_file(out / name)) << name;
  }
  ASSERT_OK_AND_ASSIGN(const std::string markdown, ReadFileToString((out / "metrics.md").string()));
  EXPECT_THAT(markdown, HasSubstr("| seq_a | 2 |"));
  EXPECT_THAT(markdown, HasSubstr("depth median"));
  ASSERT_OK_AND_ASSIGN(const std::string json_text,
                       ReadFileToString((out / "metrics.json").string()));
  const nlohmann::json json = nlohmann::json::parse(json_text);
  for (const char* key : {"abs_rel", "delta1", "pointmap_l2", "pointmap_p95", "rpe_rot_deg",
                          "rpe_trans", "cv", "windows", "sequences", "per_window", "descriptive"}) {
    EXPECT_TRUE(json.contains(key)) << key;
  }
  EXPECT_DOUBLE_EQ(json["abs_rel"].get<double>(), *result.table.Average()->abs_rel);

  ASSERT_OK_AND_ASSIGN(const std::string html, ReadFileToString((out / "report.html").string()));
  EXPECT_THAT(html, HasSubstr("tiny&lt;random&gt;.safetensors"));  // escaped
  EXPECT_THAT(html, HasSubstr("<td class=\"name\">seq_a</td>"));
  std::set<std::string> images;
  const std::regex src("src=\"([^\"]+)\"");
  for (auto it = std::sregex_iterator(html.begin(), html.end(), src); it != std::sregex_iterator();
       ++it) {
    images.insert((*it)[1].str());
  }
  // Only the window that kept its prediction is drawn: its depth strip and its cloud snapshot.
  EXPECT_EQ(images,
            (std::set<std::string>{"img/seq_a_0000_depth.png", "img/seq_a_0000_cloud.png"}));
  for (const std::string& image : images) {
    ASSERT_TRUE(fs::is_regular_file(out / image)) << image;
    ASSERT_OK_AND_ASSIGN(const std::string png, ReadFileToString((out / image).string()));
    EXPECT_EQ(png.substr(1, 3), "PNG") << image;
  }

  const fs::path ply = out / "ply" / "seq_a_0000_pred.ply";
  ASSERT_TRUE(fs::is_regular_file(ply));
  EXPECT_THAT(html, HasSubstr("href=\"ply/seq_a_0000_pred.ply\""));
  int64_t payload = 0;
  const int64_t declared = PlyVertices(ply.string(), &payload);
  const at::Tensor points = result.windows[0].prediction.world_points.reshape({-1, 3});
  const int64_t finite = at::isfinite(points).all(1).sum().item<int64_t>();
  EXPECT_EQ(declared, finite);
  EXPECT_EQ(payload, declared);
  EXPECT_EQ(declared, int64_t{kWindowFrames} * kWidth * kHeight);  // a random model is finite

  // No temporary files are left behind by the atomic writes.
  for (const auto& entry : fs::recursive_directory_iterator(out)) {
    EXPECT_THAT(entry.path().filename().string(), ::testing::Not(HasSubstr(".tmp")));
  }
}

}  // namespace
}  // namespace colon3r::pipeline
