// `colon3r metrics` end to end: windows written with WriteSafetensorsFile, the real binary run
// through popen, its --json output compared with a straightforward loop-based computation of the
// METHOD.md §6 metrics written here (independent of colon3r::metrics).
#include <sys/wait.h>
#include <unistd.h>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <random>
#include <string>
#include <tuple>
#include <utility>
#include <vector>

#include "colon3r/core/file_util.hpp"
#include "colon3r/tensor/tensor_io.hpp"
#include "colon3r/testing/command.hpp"
#include "colon3r/testing/status_matchers.hpp"

namespace colon3r {
namespace {

using ::testing::HasSubstr;
using ::testing::Not;

constexpr int kS = 4, kH = 6, kW = 8;
constexpr double kPi = 3.14159265358979323846;

using Mat3 = std::array<std::array<double, 3>, 3>;
using Vec3 = std::array<double, 3>;

struct Pose {  // world-to-camera: X_cam = R X_world + t
  Mat3 r;
  Vec3 t;
};

Mat3 Multiply(const Mat3& a, const Mat3& b) {
  Mat3 c{};
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      for (int k = 0; k < 3; ++k) c[i][j] += a[i][k] * b[k][j];
  return c;
}

Mat3 Transpose(const Mat3& a) {
  Mat3 c{};
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) c[i][j] = a[j][i];
  return c;
}

Vec3 Apply(const Mat3& a, const Vec3& v) {
  Vec3 out{};
  for (int i = 0; i < 3; ++i)
    for (int k = 0; k < 3; ++k) out[i] += a[i][k] * v[k];
  return out;
}

// Rodrigues: rotation of `angle` radians about the unit `axis`.
Mat3 AxisAngle(Vec3 axis, double angle) {
  const double norm = std::sqrt(axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]);
  for (double& a : axis) a /= norm;
  const double c = std::cos(angle), s = std::sin(angle), v = 1 - c;
  const double x = axis[0], y = axis[1], z = axis[2];
  return {{{c + x * x * v, x * y * v - z * s, x * z * v + y * s},
           {y * x * v + z * s, c + y * y * v, y * z * v - x * s},
           {z * x * v - y * s, z * y * v + x * s, c + z * z * v}}};
}

// One window's tensors as flat row-major vectors.
struct Window {
  std::vector<double> depth;         // [S,H,W]
  std::vector<double> world_points;  // [S,H,W,3]
  std::vector<Pose> poses;           // S
  std::vector<uint8_t> valid;        // [S,H,W], GT only
};

// Random but fixed-seed ground truth and a noisy prediction with its own scale, including GT
// pixels with depth 0 (invalid), masked pixels with huge prediction errors and one valid pixel with
// a negative predicted depth.
std::pair<Window, Window> MakeWindows(uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  auto u = [&](double lo, double hi) { return lo + (hi - lo) * uniform(rng); };
  Window gt, pred;
  const int pixels = kS * kH * kW;
  for (int p = 0; p < pixels; ++p) {
    const bool masked = u(0, 1) < 0.15;
    const double d = u(0, 1) < 0.05 ? 0.0 : u(5, 20);
    gt.depth.push_back(d);
    gt.valid.push_back(masked ? 0 : 1);
    pred.depth.push_back(masked ? 1e6 : d * (1 + u(-0.35, 0.35)));
    const Vec3 x = {u(-5, 5), u(-5, 5), u(5, 20)};
    for (int c = 0; c < 3; ++c) {
      gt.world_points.push_back(x[c]);
      pred.world_points.push_back(masked ? -1e6 : 1.7 * x[c] + u(-0.8, 0.8));
    }
  }
  for (int p = 0; p < pixels; ++p) {  // one valid pixel with a non-positive prediction
    if (gt.valid[p] && gt.depth[p] > 0) {
      pred.depth[p] = -1.5;
      break;
    }
  }
  const Mat3 identity = {{{1, 0, 0}, {0, 1, 0}, {0, 0, 1}}};
  gt.poses.push_back({identity, {0, 0, 0}});
  pred.poses.push_back({identity, {0, 0, 0}});
  for (int s = 1; s < kS; ++s) {
    gt.poses.push_back(
        {AxisAngle({u(-1, 1), u(-1, 1), u(-1, 1)}, u(0.02, 0.3)), {u(-2, 2), u(-2, 2), u(-2, 2)}});
    const Mat3 noise = AxisAngle({u(-1, 1), u(-1, 1), u(-1, 1)}, u(0.01, 0.1));
    const Pose& g = gt.poses.back();
    pred.poses.push_back({Multiply(noise, g.r),
                          {g.t[0] + u(-0.5, 0.5), g.t[1] + u(-0.5, 0.5), g.t[2] + u(-0.5, 0.5)}});
  }
  return {gt, pred};
}

// Numpy's default percentile.
double NumpyPercentile(std::vector<double> v, double q) {
  std::sort(v.begin(), v.end());
  const double pos = q / 100.0 * static_cast<double>(v.size() - 1);
  const size_t lo = static_cast<size_t>(pos);
  const size_t hi = std::min(lo + 1, v.size() - 1);
  return v[lo] + (v[hi] - v[lo]) * (pos - static_cast<double>(lo));
}

struct Expected {
  double abs_rel, delta1, pointmap_l2, pointmap_p95, rpe_rot_deg, rpe_trans;
};

// METHOD.md §6 by hand: pooled over all valid pixels (valid AND d* finite and > 0; the pointmap
// also needs a finite GT point); each pointmap divided by its mean norm; RPE over consecutive
// pairs with X_rel = X_{i+1} X_i^{-1}.
Expected Reference(const Window& gt, const Window& pred) {
  Expected e{};
  double abs_rel_sum = 0, gt_norm_sum = 0, pred_norm_sum = 0;
  int64_t n = 0, accurate = 0;
  std::vector<int> pixels;
  for (int p = 0; p < kS * kH * kW; ++p) {
    const double g = gt.depth[p], d = pred.depth[p];
    if (!gt.valid[p] || !std::isfinite(g) || g <= 0) continue;
    ++n;
    abs_rel_sum += std::fabs(d - g) / g;
    if (std::isfinite(d) && d > 0 && std::max(d / g, g / d) < 1.25) ++accurate;
    pixels.push_back(p);
    double gn = 0, pn = 0;
    for (int c = 0; c < 3; ++c) {
      gn += gt.world_points[3 * p + c] * gt.world_points[3 * p + c];
      pn += pred.world_points[3 * p + c] * pred.world_points[3 * p + c];
    }
    gt_norm_sum += std::sqrt(gn);
    pred_norm_sum += std::sqrt(pn);
  }
  e.abs_rel = abs_rel_sum / n;
  e.delta1 = static_cast<double>(accurate) / n;
  const double gt_scale = gt_norm_sum / n, pred_scale = pred_norm_sum / n;
  std::vector<double> distances;
  double distance_sum = 0;
  for (int p : pixels) {
    double sq = 0;
    for (int c = 0; c < 3; ++c) {
      const double diff =
          pred.world_points[3 * p + c] / pred_scale - gt.world_points[3 * p + c] / gt_scale;
      sq += diff * diff;
    }
    distances.push_back(std::sqrt(sq));
    distance_sum += distances.back();
  }
  e.pointmap_l2 = distance_sum / n;
  e.pointmap_p95 = NumpyPercentile(distances, 95);
  auto relative = [](const Pose& a, const Pose& b) {  // b a^{-1}
    Pose rel;
    rel.r = Multiply(b.r, Transpose(a.r));
    const Vec3 rt = Apply(rel.r, a.t);
    for (int i = 0; i < 3; ++i) rel.t[i] = b.t[i] - rt[i];
    return rel;
  };
  for (int i = 0; i + 1 < kS; ++i) {
    const Pose g = relative(gt.poses[i], gt.poses[i + 1]);
    const Pose p = relative(pred.poses[i], pred.poses[i + 1]);
    const Mat3 err = Multiply(Transpose(g.r), p.r);
    const double cos_angle = std::clamp((err[0][0] + err[1][1] + err[2][2] - 1) / 2, -1.0, 1.0);
    e.rpe_rot_deg += std::acos(cos_angle) * 180 / kPi / (kS - 1);
    double sq = 0;
    for (int k = 0; k < 3; ++k) sq += (p.t[k] - g.t[k]) * (p.t[k] - g.t[k]);
    e.rpe_trans += std::sqrt(sq) / (kS - 1);
  }
  return e;
}

at::Tensor ToTensor(const std::vector<double>& v, std::vector<int64_t> shape, bool batch) {
  if (batch) shape.insert(shape.begin(), 1);
  return at::tensor(v, at::kDouble).view(shape).clone();
}

at::Tensor Extrinsics(const std::vector<Pose>& poses, bool batch) {
  std::vector<double> flat;
  for (const Pose& pose : poses)
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) flat.push_back(pose.r[i][j]);
      flat.push_back(pose.t[i]);
    }
  return ToTensor(flat, {kS, 3, 4}, batch);
}

struct WriteOptions {
  at::ScalarType valid_dtype = at::kByte;
  bool batch = false;
  std::string drop_gt;       // tensor left out of G
  std::string drop_pred;     // tensor left out of P
  bool short_valid = false;  // valid with S-1 frames
};

std::vector<std::pair<std::string, at::Tensor>> Tensors(const Window& w, bool batch) {
  return {{"depth", ToTensor(w.depth, {kS, kH, kW}, batch)},
          {"world_points", ToTensor(w.world_points, {kS, kH, kW, 3}, batch)},
          {"extrinsics", Extrinsics(w.poses, batch)}};
}

struct RunResult {
  int exit_code = -1;
  std::string output;
};

class CliMetricsTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() /
           ("colon3r_cli_metrics_" + std::to_string(::getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    std::filesystem::create_directories(dir_);
    std::tie(gt_, pred_) = MakeWindows(20261212);
  }
  void TearDown() override { (void)::colon3r::RemoveTree(dir_.string()); }

  std::string Path(const std::string& name) const { return (dir_ / name).string(); }

  // Writes P.safetensors and G.safetensors under the temp dir.
  void Write(const WriteOptions& options) {
    auto pred = Tensors(pred_, options.batch);
    auto gt = Tensors(gt_, options.batch);
    at::Tensor valid = ToTensor(std::vector<double>(gt_.valid.begin(), gt_.valid.end()),
                                {kS, kH, kW}, options.batch)
                           .to(options.valid_dtype);
    if (options.short_valid) valid = valid.narrow(options.batch ? 1 : 0, 0, kS - 1);
    gt.push_back({"valid", valid});
    auto drop = [](auto* tensors, const std::string& name) {
      tensors->erase(std::remove_if(tensors->begin(), tensors->end(),
                                    [&](const auto& t) { return t.first == name; }),
                     tensors->end());
    };
    drop(&gt, options.drop_gt);
    drop(&pred, options.drop_pred);
    ASSERT_OK(WriteSafetensorsFile(Path("P.safetensors"), pred));
    ASSERT_OK(WriteSafetensorsFile(Path("G.safetensors"), gt));
  }

  // Runs `colon3r metrics` on the two files; stdout only, or stdout and stderr merged.
  RunResult Run(const std::string& extra, bool merge_stderr) const {
    const colon3r::testing::CommandResult r = colon3r::testing::RunCommand(
        "COLON3R_LOG_LEVEL=info '" + std::string(COLON3R_CLI) + "' metrics --pred '" +
            Path("P.safetensors") + "' --gt '" + Path("G.safetensors") + "' " + extra,
        merge_stderr);
    RunResult result;
    result.exit_code = r.exit_code;
    result.output = r.output;
    return result;
  }

  // Runs with --json and parses stdout as exactly one JSON value.
  nlohmann::json RunJson() const {
    const RunResult r = Run("--json", /*merge_stderr=*/false);
    EXPECT_EQ(r.exit_code, 0) << r.output;
    return nlohmann::json::parse(r.output);  // throws on anything but one JSON value
  }

  std::filesystem::path dir_;
  Window gt_, pred_;
};

void ExpectMatchesReference(const nlohmann::json& json, const Expected& e) {
  ASSERT_TRUE(json.is_object()) << json.dump();
  std::vector<std::string> keys;
  for (const auto& item : json.items()) keys.push_back(item.key());
  std::sort(keys.begin(), keys.end());
  EXPECT_THAT(keys, ::testing::ElementsAre("abs_rel", "delta1", "pointmap_l2", "pointmap_p95",
                                           "rpe_rot_deg", "rpe_trans"));
  const std::pair<const char*, double> expected[] = {
      {"abs_rel", e.abs_rel},         {"delta1", e.delta1},
      {"pointmap_l2", e.pointmap_l2}, {"pointmap_p95", e.pointmap_p95},
      {"rpe_rot_deg", e.rpe_rot_deg}, {"rpe_trans", e.rpe_trans}};
  for (const auto& [key, value] : expected) {
    SCOPED_TRACE(key);
    ASSERT_TRUE(json.at(key).is_number());
    EXPECT_NEAR(json.at(key).get<double>(), value, 1e-9 * std::fabs(value));
  }
}

TEST_F(CliMetricsTest, JsonMatchesAnIndependentLoopComputation) {
  Write({});
  const Expected e = Reference(gt_, pred_);
  // The data exercise every branch: some but not all pixels pass delta_1, errors are non-zero.
  ASSERT_GT(e.delta1, 0.2);
  ASSERT_LT(e.delta1, 0.95);
  ASSERT_GT(e.rpe_rot_deg, 0.5);
  ASSERT_GT(e.pointmap_l2, 0.01);
  ExpectMatchesReference(RunJson(), e);
}

TEST_F(CliMetricsTest, BoolAndU8ValidMasksGiveTheSameNumbers) {
  WriteOptions options;
  options.valid_dtype = at::kByte;
  Write(options);
  const nlohmann::json u8 = RunJson();
  options.valid_dtype = at::kBool;
  Write(options);
  const nlohmann::json boolean = RunJson();
  ExpectMatchesReference(boolean, Reference(gt_, pred_));
  EXPECT_EQ(u8, boolean);
}

TEST_F(CliMetricsTest, AcceptsALeadingBatchDimensionOfOne) {
  WriteOptions options;
  options.batch = true;
  Write(options);
  ExpectMatchesReference(RunJson(), Reference(gt_, pred_));
}

TEST_F(CliMetricsTest, PrintsAMarkdownTableWithoutJson) {
  Write({});
  const RunResult r = Run("", /*merge_stderr=*/false);
  ASSERT_EQ(r.exit_code, 0);
  EXPECT_THAT(r.output, HasSubstr("| AbsRel | delta_1 | L2 | p95 | RPE-rot (deg) | RPE-trans |\n"
                                  "|---|---|---|---|---|---|\n| "));
  char abs_rel[32];
  std::snprintf(abs_rel, sizeof(abs_rel), "| %.4f |", Reference(gt_, pred_).abs_rel);
  EXPECT_THAT(r.output, HasSubstr(abs_rel));
}

TEST_F(CliMetricsTest, MissingTensorFailsNamingTheTensorAndTheFile) {
  WriteOptions options;
  options.drop_gt = "valid";
  Write(options);
  RunResult r = Run("--json", /*merge_stderr=*/true);
  EXPECT_NE(r.exit_code, 0);
  EXPECT_THAT(r.output, HasSubstr("G.safetensors: no tensor 'valid'"));

  options = {};
  options.drop_pred = "world_points";
  Write(options);
  r = Run("--json", /*merge_stderr=*/true);
  EXPECT_NE(r.exit_code, 0);
  EXPECT_THAT(r.output, HasSubstr("P.safetensors: no tensor 'world_points'"));
}

TEST_F(CliMetricsTest, ShapeMismatchNamesTheFileTheTensorAndTheExpectedShape) {
  WriteOptions options;
  options.short_valid = true;
  Write(options);
  const RunResult r = Run("--json", /*merge_stderr=*/true);
  EXPECT_NE(r.exit_code, 0);
  EXPECT_THAT(r.output,
              HasSubstr("G.safetensors: tensor 'valid' has shape [3,6,8], expected [4,6,8] like "
                        "'depth'"));
  EXPECT_THAT(r.output, Not(HasSubstr("{")));  // no JSON on failure
}

TEST_F(CliMetricsTest, FloatValidMaskIsRejected) {
  WriteOptions options;
  options.valid_dtype = at::kFloat;
  Write(options);
  const RunResult r = Run("--json", /*merge_stderr=*/true);
  EXPECT_NE(r.exit_code, 0);
  EXPECT_THAT(r.output, HasSubstr("tensor 'valid' has dtype Float, expected U8 or BOOL"));
}

}  // namespace
}  // namespace colon3r
