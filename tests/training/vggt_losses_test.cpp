#include "colon3r/training/vggt_losses.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <string>
#include <vector>

#include "colon3r/tensor/tensor_io.hpp"
#include "colon3r/testing/paths.hpp"
#include "colon3r/testing/status_matchers.hpp"
#include "colon3r/training/vggt_normalization.hpp"

namespace colon3r::training {
namespace {

using ::colon3r::testing::IsOk;
using ::colon3r::testing::StatusIs;
using ::testing::AllOf;
using ::testing::HasSubstr;

// The keys the official MultitaskLoss returns that the fixture stores (`<dtype>.loss.<key>`).
const std::vector<std::string> kFixtureKeys = {
    "loss_camera",     "loss_T",          "loss_R",          "loss_FL",
    "loss_conf_depth", "loss_reg_depth",  "loss_grad_depth", "loss_conf_point",
    "loss_reg_point",  "loss_grad_point", "objective"};

// The options the fixture's official losses were computed with: camera weight 5, l1, gamma 0.6;
// depth weight 1, grad, valid_range 0.98; point weight 1, normal, valid_range 0.98 — which are
// the defaults.
VggtLossOptions FixtureOptions() { return VggtLossOptions{}; }

struct FixtureCase {
  VggtPredictions predictions;
  VggtBatch batch;
  std::map<std::string, double> expected;
};

std::string CasePath(const std::string& name) {
  return colon3r::testing::FixturesDir() + "/vggt-tiny/tiny_case_" + name + ".safetensors";
}

// Predictions and the official losses of `dtype` ("f64" / "f32"); the ground truth as stored
// (float64, uint8 mask).
Result<FixtureCase> LoadCase(const std::string& name, const std::string& dtype) {
  ASSIGN_OR_RETURN(auto tensors, ReadSafetensorsFile(CasePath(name)));
  auto get = [&tensors](const std::string& key) -> Result<at::Tensor> {
    auto it = tensors.find(key);
    if (it == tensors.end()) return NotFoundError("fixture has no tensor " + key);
    return it->second;
  };
  FixtureCase c;
  for (int k = 0; k < 4; ++k) {
    ASSIGN_OR_RETURN(at::Tensor p, get(dtype + ".pose_enc_list." + std::to_string(k)));
    c.predictions.pose_enc_list.push_back(p);
  }
  ASSIGN_OR_RETURN(c.predictions.depth, get(dtype + ".depth"));
  ASSIGN_OR_RETURN(c.predictions.depth_conf, get(dtype + ".depth_conf"));
  ASSIGN_OR_RETURN(c.predictions.world_points, get(dtype + ".world_points"));
  ASSIGN_OR_RETURN(c.predictions.world_points_conf, get(dtype + ".world_points_conf"));
  ASSIGN_OR_RETURN(c.batch.extrinsics, get("gt.extrinsics"));
  ASSIGN_OR_RETURN(c.batch.intrinsics, get("gt.intrinsics"));
  ASSIGN_OR_RETURN(c.batch.depths, get("gt.depths"));
  ASSIGN_OR_RETURN(c.batch.world_points, get("gt.world_points"));
  ASSIGN_OR_RETURN(c.batch.point_masks, get("gt.point_masks"));
  ASSIGN_OR_RETURN(c.batch.images, get("gt.images"));
  for (const std::string& key : kFixtureKeys) {
    ASSIGN_OR_RETURN(at::Tensor v, get(dtype + ".loss." + key));
    c.expected[key] = v.to(at::kDouble).item<double>();
  }
  return c;
}

double RelativeError(double got, double want) {
  return std::abs(got - want) / std::max(std::abs(want), 1e-300);
}

double Value(const std::map<std::string, at::Tensor>& losses, const std::string& key) {
  return losses.at(key).to(at::kDouble).item<double>();
}

VggtBatch CastGroundTruth(VggtBatch batch, at::ScalarType type) {
  batch.extrinsics = batch.extrinsics.to(type);
  batch.intrinsics = batch.intrinsics.to(type);
  batch.depths = batch.depths.to(type);
  batch.world_points = batch.world_points.to(type);
  batch.images = batch.images.to(type);
  return batch;
}

struct ParityParam {
  const char* case_name;
  const char* dtype;
  double tolerance;  // max relative error per key
};

class VggtLossParityTest : public ::testing::TestWithParam<ParityParam> {};

// Every key of the official loss dictionary, from the fixture's stored predictions against its
// stored (unnormalised) ground truth.
TEST_P(VggtLossParityTest, MatchesOfficialLossesForEveryKey) {
  const ParityParam& param = GetParam();
  ASSERT_OK_AND_ASSIGN(FixtureCase c, LoadCase(param.case_name, param.dtype));
  // float32: the official run fed the model and the loss float32 tensors.
  const VggtBatch batch =
      std::string(param.dtype) == "f32" ? CastGroundTruth(c.batch, at::kFloat) : c.batch;
  ASSERT_OK_AND_ASSIGN(auto losses, ComputeVggtLosses(c.predictions, batch, FixtureOptions()));
  double worst = 0;
  for (const std::string& key : kFixtureKeys) {
    ASSERT_EQ(losses.count(key), 1u) << key;
    EXPECT_EQ(losses.at(key).dim(), 0) << key;
    const double rel = RelativeError(Value(losses, key), c.expected.at(key));
    worst = std::max(worst, rel);
    EXPECT_LE(rel, param.tolerance)
        << param.case_name << " " << param.dtype << " " << key << ": got " << Value(losses, key)
        << ", official " << c.expected.at(key);
    std::printf("  %s %s %-16s rel %.3e\n", param.case_name, param.dtype, key.c_str(), rel);
  }
  std::printf("  %s %s max rel %.3e\n", param.case_name, param.dtype, worst);
}

INSTANTIATE_TEST_SUITE_P(Fixture, VggtLossParityTest,
                         ::testing::Values(ParityParam{"square", "f64", 1e-10},
                                           ParityParam{"rect", "f64", 1e-10},
                                           ParityParam{"square", "f32", 1e-5},
                                           ParityParam{"rect", "f32", 1e-5}),
                         [](const ::testing::TestParamInfo<ParityParam>& info) {
                           return std::string(info.param.case_name) + "_" + info.param.dtype;
                         });

// The fixture's losses were computed on the stored ground truth as is: running the §11.3
// normalisation first moves every loss but the rotation term far from the official numbers.
TEST(VggtLossFixture, OfficialLossesUseUnnormalisedGroundTruth) {
  ASSERT_OK_AND_ASSIGN(FixtureCase c, LoadCase("square", "f64"));
  ASSERT_OK_AND_ASSIGN(VggtNormalizedBatch normalized, NormalizeVggtBatch(c.batch));
  const double s = normalized.scale.item<double>();
  EXPECT_GT(std::abs(s - 1), 1e-3) << "normalisation would be a no-op on this fixture";
  ASSERT_OK_AND_ASSIGN(auto raw, ComputeVggtLosses(c.predictions, c.batch, FixtureOptions()));
  ASSERT_OK_AND_ASSIGN(auto norm,
                       ComputeVggtLosses(c.predictions, normalized.batch, FixtureOptions()));
  for (const char* key : {"loss_T", "loss_reg_depth", "loss_reg_point", "objective"}) {
    EXPECT_LE(RelativeError(Value(raw, key), c.expected.at(key)), 1e-10) << key;
    EXPECT_GT(RelativeError(Value(norm, key), c.expected.at(key)), 1e-4) << key;
  }
}

// Upstream's extri_intri_to_pose_encoding ends with .float(): the official float64 camera losses
// carry float32 rounding of the target, and only reproducing it gives 1e-10 parity.
TEST(VggtLossFixture, OfficialCameraTargetIsRoundedToFloat32) {
  ASSERT_OK_AND_ASSIGN(FixtureCase c, LoadCase("rect", "f64"));
  VggtLossOptions options;
  options.camera.round_gt_encoding_to_float32 = false;
  ASSERT_OK_AND_ASSIGN(auto losses, ComputeVggtLosses(c.predictions, c.batch, options));
  for (const char* key : {"loss_T", "loss_R", "loss_FL"}) {
    const double rel = RelativeError(Value(losses, key), c.expected.at(key));
    EXPECT_GT(rel, 1e-10) << key;
    EXPECT_LT(rel, 1e-6) << key;
  }
  EXPECT_EQ(Value(losses, "loss_reg_depth"), c.expected.at("loss_reg_depth"));
}

VggtPredictions RequiringGrad(const VggtPredictions& p) {
  VggtPredictions out;
  for (const at::Tensor& t : p.pose_enc_list) {
    out.pose_enc_list.push_back(t.detach().clone().set_requires_grad(true));
  }
  out.depth = p.depth.detach().clone().set_requires_grad(true);
  out.depth_conf = p.depth_conf.detach().clone().set_requires_grad(true);
  out.world_points = p.world_points.detach().clone().set_requires_grad(true);
  out.world_points_conf = p.world_points_conf.detach().clone().set_requires_grad(true);
  return out;
}

void ExpectFiniteNonZeroGrad(const at::Tensor& t, const std::string& name) {
  ASSERT_TRUE(t.grad().defined()) << name << " received no gradient";
  EXPECT_TRUE(at::isfinite(t.grad()).all().item<bool>()) << name;
  EXPECT_GT(t.grad().abs().max().item<double>(), 0) << name;
}

TEST(VggtLosses, GradientsFlowToDepthPointAndPosePredictions) {
  ASSERT_OK_AND_ASSIGN(FixtureCase c, LoadCase("rect", "f64"));
  const VggtPredictions p = RequiringGrad(c.predictions);
  ASSERT_OK_AND_ASSIGN(auto losses, ComputeVggtLosses(p, c.batch, FixtureOptions()));
  for (const auto& [key, value] : losses) EXPECT_TRUE(value.requires_grad()) << key;
  losses.at("objective").backward();
  for (size_t k = 0; k < p.pose_enc_list.size(); ++k) {
    ExpectFiniteNonZeroGrad(p.pose_enc_list[k], "pose_enc_list[" + std::to_string(k) + "]");
  }
  ExpectFiniteNonZeroGrad(p.depth, "depth");
  ExpectFiniteNonZeroGrad(p.depth_conf, "depth_conf");
  ExpectFiniteNonZeroGrad(p.world_points, "world_points");
  ExpectFiniteNonZeroGrad(p.world_points_conf, "world_points_conf");
  // Later camera iterations weigh more (gamma^(n-1-k) with gamma 0.6): the L1 gradient of the
  // last iteration is 1/0.6^3 that of the first, element by element.
  const at::Tensor ratio =
      p.pose_enc_list[3].grad().abs().sum() / p.pose_enc_list[0].grad().abs().sum();
  EXPECT_NEAR(ratio.item<double>(), 1 / std::pow(0.6, 3), 1e-9);
}

// Predictions with NaN and Inf at valid pixels and in two cameras.
VggtPredictions Broken(const VggtPredictions& good) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  VggtPredictions broken = good;
  broken.depth = good.depth.clone();
  broken.depth[0][0][60][60][0] = nan;
  broken.depth[0][1][10][20][0] = inf;
  broken.depth_conf = good.depth_conf.clone();
  broken.depth_conf[0][2][30][30] = inf;
  broken.world_points = good.world_points.clone();
  broken.world_points[0][1][50][50][2] = nan;
  broken.world_points[0][2][40][40][0] = -inf;
  for (at::Tensor& p : broken.pose_enc_list) p = p.clone();
  broken.pose_enc_list[3][0][1][0] = nan;
  broken.pose_enc_list[2][0][2][4] = inf;
  return broken;
}

// Number of non-finite gradient entries.
int64_t NonFiniteGrads(const at::Tensor& t) {
  return (~at::isfinite(t.grad())).sum().item<int64_t>();
}

// Every non-finite entry of t.grad() [1,S,H,W(,C)] lies within Chebyshev distance `radius` of
// one of the (frame, row, column) pixels of `broken`.
void ExpectNonFiniteGradsNear(const at::Tensor& t, const std::vector<std::vector<int64_t>>& broken,
                              int64_t radius) {
  const at::Tensor bad = at::nonzero(~at::isfinite(t.grad()));
  for (int64_t i = 0; i < bad.size(0); ++i) {
    const int64_t f = bad[i][1].item<int64_t>(), y = bad[i][2].item<int64_t>();
    const int64_t x = bad[i][3].item<int64_t>();
    bool near = false;
    for (const auto& pixel : broken) {
      near = near || (f == pixel[0] && std::abs(y - pixel[1]) <= radius &&
                      std::abs(x - pixel[2]) <= radius);
    }
    EXPECT_TRUE(near) << "non-finite gradient at frame " << f << " (" << y << ", " << x << ")";
  }
}

// The official sanitiser zeroes NaN/Inf element errors and clamps the rest at 100, so broken
// prediction pixels and cameras leave every loss finite and close to the clean one. As upstream,
// the gradient is non-finite only at and next to the broken entries (0 * Inf in the backward
// pass of the sanitised terms); clean cameras and far pixels get finite gradients.
TEST(VggtLosses, NanAndInfPredictionsKeepLossesFinite) {
  ASSERT_OK_AND_ASSIGN(FixtureCase c, LoadCase("square", "f64"));
  const VggtPredictions p = RequiringGrad(Broken(c.predictions));
  ASSERT_OK_AND_ASSIGN(auto losses, ComputeVggtLosses(p, c.batch, FixtureOptions()));
  for (const std::string& key : kFixtureKeys) {
    EXPECT_TRUE(std::isfinite(Value(losses, key))) << key << " = " << Value(losses, key);
    // A few broken entries among ~42k pixels (and 1 of 9 numbers of 2 of 12 cameras) move the
    // means only slightly.
    EXPECT_LE(RelativeError(Value(losses, key), c.expected.at(key)), 0.1) << key;
  }
  losses.at("objective").backward();
  // Depth: the NaN and Inf pixels and the pixel of the infinite confidence (Inf * 0).
  ExpectNonFiniteGradsNear(p.depth, {{0, 60, 60}, {1, 10, 20}, {2, 30, 30}}, 0);
  ExpectNonFiniteGradsNear(p.depth_conf, {{0, 60, 60}, {1, 10, 20}, {2, 30, 30}}, 0);
  // Points: the normals of the 3 scales (strides 1, 2, 4) reach 4 pixels around a broken one.
  ExpectNonFiniteGradsNear(p.world_points, {{1, 50, 50}, {2, 40, 40}}, 4);
  EXPECT_LE(NonFiniteGrads(p.pose_enc_list[3]), 1);
  EXPECT_LE(NonFiniteGrads(p.pose_enc_list[2]), 1);
  EXPECT_EQ(NonFiniteGrads(p.pose_enc_list[1]), 0);
  EXPECT_EQ(NonFiniteGrads(p.pose_enc_list[0]), 0);
}

// Upstream leaves the "grad" finite differences unsanitised: with sanitize_spatial_term off, a
// NaN depth makes L_grad NaN exactly as the official code does; an Inf one clamps to 100.
TEST(VggtLosses, UnsanitisedSpatialTermReproducesUpstreamNan) {
  ASSERT_OK_AND_ASSIGN(FixtureCase c, LoadCase("square", "f64"));
  VggtLossOptions options;
  options.depth.sanitize_spatial_term = false;
  VggtPredictions p = c.predictions;
  p.depth = c.predictions.depth.clone();
  p.depth[0][0][60][60][0] = std::numeric_limits<double>::quiet_NaN();
  ASSERT_OK_AND_ASSIGN(auto losses, ComputeVggtLosses(p, c.batch, options));
  EXPECT_TRUE(std::isnan(Value(losses, "loss_grad_depth")));
  EXPECT_TRUE(std::isfinite(Value(losses, "loss_reg_depth")));
  EXPECT_TRUE(std::isfinite(Value(losses, "loss_conf_depth")));

  p.depth[0][0][60][60][0] = std::numeric_limits<double>::infinity();
  ASSERT_OK_AND_ASSIGN(auto inf_losses, ComputeVggtLosses(p, c.batch, options));
  EXPECT_TRUE(std::isfinite(Value(inf_losses, "loss_grad_depth")));
  options.depth.sanitize_spatial_term = true;
  ASSERT_OK_AND_ASSIGN(auto inf_sanitised, ComputeVggtLosses(p, c.batch, options));
  EXPECT_EQ(Value(inf_losses, "loss_grad_depth"), Value(inf_sanitised, "loss_grad_depth"));
}

TEST(VggtLosses, ShapeMismatchErrorNamesTheTensorAndExpectedShape) {
  ASSERT_OK_AND_ASSIGN(FixtureCase c, LoadCase("square", "f64"));
  VggtPredictions p = c.predictions;
  p.depth = c.predictions.depth.squeeze(-1);  // [B,S,H,W] instead of [B,S,H,W,1]
  EXPECT_THAT(ComputeVggtLosses(p, c.batch, FixtureOptions()).status(),
              StatusIs(StatusCode::kInvalidArgument,
                       AllOf(HasSubstr("predictions.depth"), HasSubstr("[B,S,H,W,1]"),
                             HasSubstr("[1,3,126,126,1]"), HasSubstr("got [1,3,126,126]"))));

  VggtBatch b = c.batch;
  b.extrinsics = c.batch.extrinsics.narrow(2, 0, 2);
  EXPECT_THAT(ComputeVggtLosses(c.predictions, b, FixtureOptions()).status(),
              StatusIs(StatusCode::kInvalidArgument,
                       AllOf(HasSubstr("batch.extrinsics"), HasSubstr("[B,S,3,4]"))));

  VggtPredictions missing = c.predictions;
  missing.world_points_conf = at::Tensor();
  EXPECT_THAT(ComputeVggtLosses(missing, c.batch, FixtureOptions()).status(),
              StatusIs(StatusCode::kInvalidArgument,
                       AllOf(HasSubstr("predictions.world_points_conf"), HasSubstr("undefined"))));

  VggtPredictions short_pose = c.predictions;
  short_pose.pose_enc_list[2] = c.predictions.pose_enc_list[2].narrow(1, 0, 2);
  EXPECT_THAT(ComputeVggtLosses(short_pose, c.batch, FixtureOptions()).status(),
              StatusIs(StatusCode::kInvalidArgument,
                       AllOf(HasSubstr("predictions.pose_enc_list[2]"), HasSubstr("[B,S,9]"))));
}

TEST(VggtLosses, DisabledPointLossDropsItsKeysAndTerm) {
  ASSERT_OK_AND_ASSIGN(FixtureCase c, LoadCase("square", "f64"));
  VggtLossOptions options;
  options.point.enabled = false;
  VggtPredictions p = c.predictions;
  p.world_points = at::Tensor();  // not read when disabled
  p.world_points_conf = at::Tensor();
  ASSERT_OK_AND_ASSIGN(auto losses, ComputeVggtLosses(p, c.batch, options));
  EXPECT_EQ(losses.count("loss_reg_point"), 0u);
  const double want = 5 * c.expected.at("loss_camera") + c.expected.at("loss_conf_depth") +
                      c.expected.at("loss_reg_depth") + c.expected.at("loss_grad_depth");
  EXPECT_LE(RelativeError(Value(losses, "objective"), want), 1e-12);
  EXPECT_LE(RelativeError(Value(losses, "loss_depth"), c.expected.at("loss_conf_depth") +
                                                           c.expected.at("loss_reg_depth") +
                                                           c.expected.at("loss_grad_depth")),
            1e-12);
}

// With the prediction equal to the ground truth, the camera, regression and spatial terms vanish
// and only the -alpha log(c) confidence prior remains.
TEST(VggtLosses, PerfectPredictionLeavesOnlyTheConfidencePrior) {
  ASSERT_OK_AND_ASSIGN(FixtureCase c, LoadCase("square", "f64"));
  VggtLossOptions options;
  options.camera.round_gt_encoding_to_float32 = false;
  VggtPredictions p;
  // A rotation-only GT encoding: t, quaternion (identity for camera 0) and the FoV.
  const double fov = 2 * std::atan(63.0 / 100.8);
  at::Tensor encoding = at::zeros({1, 3, 9}, at::kDouble);
  encoding.narrow(-1, 0, 3).copy_(c.batch.extrinsics.select(-1, 3));
  encoding.narrow(-1, 7, 2).fill_(fov);
  // Quaternion (x, y, z, w) of a rotation by a about y: (0, sin(a/2), 0, cos(a/2)).
  const at::Tensor r = c.batch.extrinsics.narrow(-1, 0, 3);
  const at::Tensor half =
      at::atan2(r.select(-1, 2).select(-1, 0), r.select(-1, 0).select(-1, 0)) / 2;
  encoding.select(-1, 4).copy_(at::sin(half));
  encoding.select(-1, 6).copy_(at::cos(half));
  p.pose_enc_list.assign(4, encoding);
  p.depth = c.batch.depths.unsqueeze(-1);
  p.depth_conf = at::full_like(c.batch.depths, 2.0);
  p.world_points = c.batch.world_points;
  p.world_points_conf = at::full_like(c.batch.depths, 2.0);
  ASSERT_OK_AND_ASSIGN(auto losses, ComputeVggtLosses(p, c.batch, options));
  EXPECT_NEAR(Value(losses, "loss_camera"), 0, 1e-12);
  EXPECT_NEAR(Value(losses, "loss_reg_depth"), 0, 1e-12);
  EXPECT_NEAR(Value(losses, "loss_grad_depth"), 0, 1e-12);
  EXPECT_NEAR(Value(losses, "loss_reg_point"), 0, 1e-12);
  EXPECT_NEAR(Value(losses, "loss_grad_point"), 0, 1e-7);  // 1 - (1 - 1e-8) clamp floor
  EXPECT_NEAR(Value(losses, "loss_conf_depth"), -0.2 * std::log(2.0), 1e-12);
  EXPECT_NEAR(Value(losses, "loss_conf_point"), -0.2 * std::log(2.0), 1e-12);
}

constexpr double kPi = 3.14159265358979323846;

// Rotation by `angle` about the unit axis (x, y, z) (Rodrigues), [3,3] float64.
at::Tensor AxisAngle(double x, double y, double z, double angle) {
  const double n = std::sqrt(x * x + y * y + z * z);
  x /= n, y /= n, z /= n;
  const at::Tensor k =
      at::tensor({0.0, -z, y, z, 0.0, -x, -y, x, 0.0}, at::kDouble).reshape({3, 3});
  return at::eye(3, at::kDouble) + std::sin(angle) * k + (1 - std::cos(angle)) * at::matmul(k, k);
}

// The GT quaternion is PyTorch3D's best-conditioned candidate with w >= 0: near 180 degrees
// (where the trace candidate is ill-conditioned) and for 180 degrees exactly the camera loss of
// the analytic quaternion is zero.
TEST(VggtLosses, CameraTargetQuaternionIsStandardisedNear180Degrees) {
  ASSERT_OK_AND_ASSIGN(FixtureCase c, LoadCase("square", "f64"));
  VggtLossOptions options;
  options.depth.enabled = options.point.enabled = false;
  options.camera.round_gt_encoding_to_float32 = false;
  struct Case {
    std::array<double, 3> axis;
    double angle;
  };
  for (const Case& rc : {Case{{1, 1, 0.2}, 3.0}, Case{{1, 1, 0.2}, -3.0},
                         Case{{0.3, -1, 0.5}, 3.14159}, Case{{1, 0, 0}, kPi}}) {
    VggtBatch b = c.batch;
    b.extrinsics = c.batch.extrinsics.clone();
    const at::Tensor r = AxisAngle(rc.axis[0], rc.axis[1], rc.axis[2], rc.angle);
    b.extrinsics[0][2].narrow(1, 0, 3).copy_(r);
    const double n =
        std::sqrt(rc.axis[0] * rc.axis[0] + rc.axis[1] * rc.axis[1] + rc.axis[2] * rc.axis[2]);
    double sign = std::cos(rc.angle / 2) < 0 ? -1.0 : 1.0;
    // At exactly 180 degrees w = 0 and the sign is the candidate's: x > 0 for axis +x.
    if (rc.angle == kPi) sign = 1.0;
    std::array<double, 4> q;
    for (int i = 0; i < 3; ++i) q[i] = sign * rc.axis[i] / n * std::sin(rc.angle / 2);
    q[3] = sign * std::cos(rc.angle / 2);
    ASSERT_GE(q[3], 0.0);
    // The prediction: the exact encoding of every camera (frames 0, 1 from the stored GT).
    at::Tensor encoding = at::zeros({1, 3, 9}, at::kDouble);
    encoding.narrow(-1, 0, 3).copy_(b.extrinsics.select(-1, 3));
    encoding.narrow(-1, 7, 2).fill_(2 * std::atan(63.0 / 100.8));
    encoding[0][0][6] = 1.0;
    const double half = std::atan2(0.04997916927067833, 0.9987502603949663) / 2;
    encoding[0][1][4] = std::sin(half);
    encoding[0][1][6] = std::cos(half);
    for (int i = 0; i < 4; ++i) encoding[0][2][3 + i] = q[i];
    VggtPredictions p;
    p.pose_enc_list.assign(4, encoding);
    ASSERT_OK_AND_ASSIGN(auto losses, ComputeVggtLosses(p, b, options));
    EXPECT_NEAR(Value(losses, "loss_R"), 0, 1e-12) << "angle " << rc.angle;
    EXPECT_NEAR(Value(losses, "loss_camera"), 0, 1e-12) << "angle " << rc.angle;
  }
}

// Fewer than 100 valid pixels: depth and point losses are graph-connected zeros; a first frame
// with <= 100 valid pixels drops its sequence from the camera loss.
TEST(VggtLosses, TooFewValidPixelsGiveZeroLossesWithZeroGradient) {
  ASSERT_OK_AND_ASSIGN(FixtureCase c, LoadCase("square", "f64"));
  VggtBatch b = c.batch;
  b.point_masks = at::zeros_like(c.batch.point_masks);
  b.point_masks[0][1].narrow(0, 0, 9).narrow(1, 0, 9).fill_(1);  // 81 pixels in frame 1
  const VggtPredictions p = RequiringGrad(c.predictions);
  ASSERT_OK_AND_ASSIGN(auto losses, ComputeVggtLosses(p, b, FixtureOptions()));
  for (const auto& [key, value] : losses) EXPECT_EQ(Value(losses, key), 0.0) << key;
  losses.at("objective").backward();
  ASSERT_TRUE(p.depth.grad().defined());
  EXPECT_EQ(p.depth.grad().abs().max().item<double>(), 0.0);
  EXPECT_EQ(p.pose_enc_list[0].grad().abs().max().item<double>(), 0.0);
}

TEST(VggtLossOptions, DefaultsAreTheOfficialConfigAndValidate) {
  const VggtLossOptions o;
  EXPECT_THAT(o.Validate(), IsOk());
  EXPECT_EQ(o.camera.weight, 5.0);
  EXPECT_EQ(o.camera.loss_type, CameraLossType::kL1);
  EXPECT_EQ(o.camera.gamma, 0.6);
  EXPECT_EQ(o.camera.weight_trans, 1.0);
  EXPECT_EQ(o.camera.weight_rot, 1.0);
  EXPECT_EQ(o.camera.weight_focal, 0.5);
  EXPECT_EQ(o.depth.weight, 1.0);
  EXPECT_EQ(o.depth.gradient_loss, GradientLossType::kGrad);
  EXPECT_EQ(o.depth.valid_range, 0.98);
  EXPECT_EQ(o.depth.alpha, 0.2);
  EXPECT_EQ(o.depth.gamma, 1.0);
  EXPECT_EQ(o.point.weight, 1.0);
  EXPECT_EQ(o.point.gradient_loss, GradientLossType::kNormal);
  EXPECT_EQ(o.point.valid_range, 0.98);
  EXPECT_STREQ(GradientLossTypeName(o.point.gradient_loss), "normal");
  EXPECT_STREQ(CameraLossTypeName(o.camera.loss_type), "l1");
}

TEST(VggtLossOptions, ValidateNamesTheViolatedField) {
  VggtLossOptions o;
  o.camera.gamma = 0;
  EXPECT_THAT(o.Validate(), StatusIs(StatusCode::kInvalidArgument, HasSubstr("camera.gamma")));
  o = VggtLossOptions{};
  o.depth.valid_range = 1.5;
  EXPECT_THAT(o.Validate(), StatusIs(StatusCode::kInvalidArgument, HasSubstr("depth.valid_range")));
  o = VggtLossOptions{};
  o.point.weight = -1;
  EXPECT_THAT(o.Validate(), StatusIs(StatusCode::kInvalidArgument, HasSubstr("point.weight")));
  o = VggtLossOptions{};
  o.camera.weight_focal = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THAT(o.Validate(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("camera.weight_focal")));
  o = VggtLossOptions{};
  o.camera.enabled = o.depth.enabled = o.point.enabled = false;
  EXPECT_THAT(o.Validate(), StatusIs(StatusCode::kInvalidArgument, HasSubstr("enabled")));
}

}  // namespace
}  // namespace colon3r::training

namespace colon3r::training {
namespace {

// Five batch items from the square case, one per branch of the official code: the fixture's
// own; perturbed predictions; 1,010 valid pixels (above the quantile filter's 1,000, but fewer
// than 1,001 below the quantile: its fallback to all values); 600 (no filter); 50 (fewer than
// 100: zero depth and point losses; first frame below 100: no camera term).
struct PerItemCase {
  VggtPredictions predictions;
  VggtBatch batch;
};

PerItemCase FiveItems(const FixtureCase& c) {
  const int64_t items = 5;
  auto repeat = [&](const at::Tensor& t) {
    std::vector<int64_t> times(t.dim(), 1);
    times[0] = items;
    return t.repeat(times);
  };
  PerItemCase out;
  for (const at::Tensor& p : c.predictions.pose_enc_list) {
    at::Tensor r = repeat(p);
    r[1] += 0.05 * at::arange(9, r.options());
    out.predictions.pose_enc_list.push_back(r);
  }
  out.predictions.depth = repeat(c.predictions.depth);
  out.predictions.depth[1] *= 1.3;
  out.predictions.depth_conf = repeat(c.predictions.depth_conf);
  out.predictions.depth_conf[1] += 0.5;
  out.predictions.world_points = repeat(c.predictions.world_points);
  out.predictions.world_points[1] += 0.1;
  out.predictions.world_points_conf = repeat(c.predictions.world_points_conf);
  out.batch.extrinsics = repeat(c.batch.extrinsics);
  out.batch.intrinsics = repeat(c.batch.intrinsics);
  out.batch.depths = repeat(c.batch.depths);
  out.batch.world_points = repeat(c.batch.world_points);
  out.batch.images = repeat(c.batch.images);
  at::Tensor mask = repeat(c.batch.point_masks).to(at::kBool);
  // Items 2-4 keep only their first `valid` mask pixels in raster order (frames 0, 1, 2).
  const int64_t counts[] = {1010, 600, 50};
  for (int64_t i = 0; i < 3; ++i) {
    at::Tensor item = mask[2 + i].reshape({-1});
    const at::Tensor rank = item.to(at::kLong).cumsum(0);
    item.logical_and_(rank <= counts[i]);
  }
  out.batch.point_masks = mask;
  return out;
}

std::vector<at::Tensor> Leaves(const VggtPredictions& p) {
  std::vector<at::Tensor> out = p.pose_enc_list;
  out.insert(out.end(), {p.depth, p.depth_conf, p.world_points, p.world_points_conf});
  return out;
}

// Each item's dictionary of the per-item path equals the official losses of that item alone,
// key by key (float64: 1e-12 relative, the summation order), for the default options and for
// every other spatial term, camera norm and the filter off; so do the gradients of the summed
// objectives (1e-10 of each tensor's largest entry).
TEST(VggtLossesPerItem, EveryItemEqualsTheOfficialLossesOfThatItemAlone) {
  ASSERT_OK_AND_ASSIGN(FixtureCase fixture, LoadCase("square", "f64"));
  const PerItemCase c = FiveItems(fixture);
  std::vector<VggtLossOptions> option_sets(5);
  option_sets[1].depth.gradient_loss = GradientLossType::kGradConf;
  option_sets[1].point.gradient_loss = GradientLossType::kNormalConf;
  option_sets[1].camera.loss_type = CameraLossType::kL2;
  option_sets[2].depth.gradient_loss = GradientLossType::kNone;
  option_sets[2].depth.valid_range = 0;
  option_sets[2].point.gradient_loss = GradientLossType::kGrad;
  option_sets[3].point.enabled = false;
  option_sets[3].depth.sanitize_spatial_term = false;
  option_sets[4].camera.enabled = false;
  option_sets[4].depth.valid_range = 0.5;
  for (size_t o = 0; o < option_sets.size(); ++o) {
    SCOPED_TRACE("option set " + std::to_string(o));
    const VggtLossOptions& options = option_sets[o];
    const VggtPredictions batched = RequiringGrad(c.predictions);
    ASSERT_OK_AND_ASSIGN(const auto per_item, ComputeVggtLossesPerItem(batched, c.batch, options));
    ASSERT_EQ(per_item.size(), 5u);
    at::Tensor total;
    std::vector<at::Tensor> reference_grads;
    for (int64_t i = 0; i < 5; ++i) {
      SCOPED_TRACE("item " + std::to_string(i));
      const VggtBatch batch = ItemOf(c.batch, i);
      const VggtPredictions alone = RequiringGrad(ItemOf(c.predictions, i));
      ASSERT_OK_AND_ASSIGN(const auto official, ComputeVggtLosses(alone, batch, options));
      ASSERT_EQ(per_item[i].size(), official.size());
      for (const auto& [key, want] : official) {
        ASSERT_TRUE(per_item[i].count(key)) << key;
        const at::Tensor& got = per_item[i].at(key);
        EXPECT_EQ(got.dim(), 0) << key;
        EXPECT_TRUE(got.requires_grad()) << key;
        EXPECT_LE(RelativeError(Value(per_item[i], key), Value(official, key)), 1e-12)
            << key << ": " << Value(per_item[i], key) << " vs " << Value(official, key);
      }
      official.at("objective").backward();
      std::vector<at::Tensor> grads;
      for (const at::Tensor& t : Leaves(alone)) {
        grads.push_back(t.grad().defined() ? t.grad() : at::zeros_like(t));
      }
      if (reference_grads.empty()) {
        reference_grads = grads;
      } else {
        for (size_t g = 0; g < grads.size(); ++g) {
          reference_grads[g] = at::cat({reference_grads[g], grads[g]});
        }
      }
      total = i == 0 ? per_item[i].at("objective") : total + per_item[i].at("objective");
    }
    total.backward();
    const std::vector<at::Tensor> leaves = Leaves(batched);
    for (size_t g = 0; g < leaves.size(); ++g) {
      const at::Tensor got = leaves[g].grad().defined() ? leaves[g].grad()
                                                        : at::zeros_like(leaves[g]);
      const double scale = reference_grads[g].abs().max().item<double>() + 1e-300;
      EXPECT_LE((got - reference_grads[g]).abs().max().item<double>() / scale, 1e-10)
          << "gradient of leaf " << g;
    }
  }
}

// The branches the five items are meant to reach are reached: the filter drops values of item
// 0, falls back for item 2 (1,010 valid, fewer than 1,001 below its quantile), is off for item 3;
// item 4 has zero depth and point losses and no camera term.
TEST(VggtLossesPerItem, TheFiveItemsReachEveryBranch) {
  ASSERT_OK_AND_ASSIGN(FixtureCase fixture, LoadCase("square", "f64"));
  const PerItemCase c = FiveItems(fixture);
  ASSERT_OK_AND_ASSIGN(const auto per_item, ComputeVggtLossesPerItem(c.predictions, c.batch));
  EXPECT_EQ(Value(per_item[4], "loss_depth"), 0.0);
  EXPECT_EQ(Value(per_item[4], "loss_point"), 0.0);
  EXPECT_EQ(Value(per_item[4], "loss_camera"), 0.0);
  EXPECT_GT(Value(per_item[3], "loss_depth"), 0.0);
  EXPECT_GT(Value(per_item[3], "loss_camera"), 0.0);
  // Item 2: 1,010 values, the nearest-rank 0.98 quantile is the 990th: at most 989 below.
  const at::Tensor m = c.batch.point_masks[2];
  EXPECT_EQ(m.sum().item<int64_t>(), 1010);
  // The mean over all valid regression errors of item 2 (the fallback) is its loss_reg_depth.
  const at::Tensor err =
      (c.predictions.depth[2].squeeze(-1) - c.batch.depths[2]).abs().masked_select(m);
  EXPECT_NEAR(Value(per_item[2], "loss_reg_depth"), err.mean().item<double>(), 1e-12);
  // Item 0: filtered, below the mean of all its values.
  const at::Tensor all0 =
      (c.predictions.depth[0].squeeze(-1) - c.batch.depths[0])
          .abs()
          .masked_select(c.batch.point_masks[0].to(at::kBool));
  EXPECT_LT(Value(per_item[0], "loss_reg_depth"), all0.mean().item<double>() - 1e-9);
}

}  // namespace
}  // namespace colon3r::training
