#include "colon3r/training/target_losses.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <vector>

#include "colon3r/geometry/camera_models.hpp"
#include "colon3r/geometry/cross_view.hpp"
#include "colon3r/tensor/torch_compat.hpp"
#include "colon3r/testing/status_matchers.hpp"

namespace colon3r::training {
namespace {

using ::colon3r::testing::IsOk;
using ::colon3r::testing::StatusIs;
using ::testing::HasSubstr;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr int64_t kW = 48, kH = 40;
constexpr double kFocal = 40.0;
constexpr double kPlaneZ = 10.0;  // the plane z = 10 (world units, e.g. cm)

geometry::PinholeCameras MakePinhole(int64_t frames) {
  const at::Tensor k =
      at::tensor({kFocal, 0.0, (kW - 1) / 2.0, 0.0, kFocal, (kH - 1) / 2.0, 0.0, 0.0, 1.0},
                 at::kDouble)
          .reshape({1, 3, 3})
          .repeat({frames, 1, 1});
  return geometry::PinholeCameras::Create(k, kW, kH).value();
}

// Cameras without rotation at `centres` [S,3]: world-to-camera [I | -c].
at::Tensor TranslatedExtrinsics(const at::Tensor& centres) {
  const int64_t s = centres.size(0);
  return at::cat({at::eye(3, at::kDouble).expand({s, 3, 3}), -centres.unsqueeze(-1)}, -1);
}

// A window looking at the fronto-parallel plane z = kPlaneZ: the true depth of view i is the
// constant kPlaneZ - c_i,z, so bilinear sampling of it is exact and an exact student gives L_cv = 0
// up to rounding.
struct PlaneScene {
  at::Tensor centres;     // [S,3]
  at::Tensor extrinsics;  // [S,3,4]
  at::Tensor depth;       // [S,H,W] true depth
  geometry::CrossViewTransfer transfer;
};

PlaneScene MakePlaneScene(const at::Tensor& centres) {
  PlaneScene scene;
  scene.centres = centres;
  scene.extrinsics = TranslatedExtrinsics(centres);
  const int64_t s = centres.size(0);
  scene.depth = (kPlaneZ - centres.select(1, 2)).reshape({s, 1, 1}).expand({s, kH, kW}).clone();
  scene.transfer =
      geometry::TransferAllPairs(scene.depth, scene.extrinsics, MakePinhole(s)).value();
  return scene;
}

at::Tensor ThreeCentres() {
  return at::tensor({0.0, 0.0, 0.0, 0.4, 0.1, 0.0, -0.3, 0.2, 1.0}, at::kDouble).reshape({3, 3});
}

// ---- L_cv -----------------------------------------------------------------------------------

TEST(CrossViewLoss, IsZeroWhenTheStudentEqualsTheTransferredTeacherDepth) {
  const PlaneScene scene = MakePlaneScene(ThreeCentres());
  const at::Tensor weights = scene.transfer.valid.to(at::kDouble);
  ASSERT_GT(weights.sum().item<double>(), 0.5 * 6 * kH * kW);  // most pixels transfer
  const at::Tensor student = scene.depth.clone().requires_grad_(true);
  ASSERT_OK_AND_ASSIGN(const CrossViewLoss cv,
                       ComputeCrossViewLoss(student, scene.transfer, weights));
  EXPECT_EQ(cv.pairs, 6);
  EXPECT_EQ(cv.loss.dim(), 0);
  EXPECT_EQ(cv.loss.scalar_type(), at::kDouble);
  EXPECT_LT(std::abs(cv.loss.item<double>()), 1e-10);
  EXPECT_TRUE(cv.loss.requires_grad());
}

TEST(CrossViewLoss, MeasuresTheScaleErrorOfAScaledStudent) {
  const PlaneScene scene = MakePlaneScene(ThreeCentres());
  const at::Tensor weights = scene.transfer.valid.to(at::kDouble);
  ASSERT_OK_AND_ASSIGN(const CrossViewLoss cv,
                       ComputeCrossViewLoss(1.1 * scene.depth, scene.transfer, weights));
  // |1.1 D_j - D_j| = 0.1 (kPlaneZ - c_j,z) at every transferred pixel of pair (i, j).
  const at::Tensor dst_depth =
      (kPlaneZ - scene.centres.select(1, 2)).index_select(0, scene.transfer.pairs.dst);
  const at::Tensor per_pair = weights.sum({1, 2});
  const double expected =
      0.1 * (per_pair * dst_depth).sum().item<double>() / per_pair.sum().item<double>();
  EXPECT_GT(cv.loss.item<double>(), 0.0);
  EXPECT_NEAR(cv.loss.item<double>(), expected, 1e-12 * expected);
  EXPECT_NEAR(cv.weight_sum.item<double>(), weights.sum().item<double>(), 0.0);
  EXPECT_NEAR(cv.loss.item<double>(),
              cv.weighted_abs_sum.item<double>() / cv.weight_sum.item<double>(), 1e-15);
}

TEST(CrossViewLoss, SamplesTheStudentOfTheTargetViewAtTheTransferredPixel) {
  // Pure x/y translations: u' = u - f (c_j - c_i)_xy / kPlaneZ. The student of view 1 only gets a
  // ramp in u (bilinear sampling reproduces ramps exactly), so r = ramp(u') on pairs (i, 1) and
  // 0 on the others: checks the choice of view (pairs.dst) and the sampling position.
  const at::Tensor centres =
      at::tensor({0.0, 0.0, 0.0, 0.5, 0.25, 0.0, -0.3, 0.1, 0.0}, at::kDouble).reshape({3, 3});
  const PlaneScene scene = MakePlaneScene(centres);
  const at::Tensor weights = scene.transfer.valid.to(at::kDouble);
  const double slope = 0.01, offset = 3.0;
  const at::Tensor u = at::arange(kW, at::kDouble).reshape({1, kW}).expand({kH, kW});
  at::Tensor student = scene.depth.clone();
  student[1] += slope * (u + offset);  // not symmetric in u, so that i <-> j swaps show

  double expected_sum = 0.0, weight_sum = 0.0;
  const auto src = scene.transfer.pairs.src, dst = scene.transfer.pairs.dst;
  for (int64_t p = 0; p < 6; ++p) {
    const int64_t i = src[p].item<int64_t>(), j = dst[p].item<int64_t>();
    const double shift_u =
        -kFocal * (centres[j][0].item<double>() - centres[i][0].item<double>()) / kPlaneZ;
    const double shift_v =
        -kFocal * (centres[j][1].item<double>() - centres[i][1].item<double>()) / kPlaneZ;
    for (int64_t y = 0; y < kH; ++y) {
      for (int64_t x = 0; x < kW; ++x) {
        const double up = x + shift_u, vp = y + shift_v;
        const bool in_view = up >= 1 && up <= kW - 2 && vp >= 1 && vp <= kH - 2;
        // The transfer agrees with this independent geometry (within rounding of the edges).
        if (std::abs(up - 1) > 1e-9 && std::abs(up - (kW - 2)) > 1e-9 && std::abs(vp - 1) > 1e-9 &&
            std::abs(vp - (kH - 2)) > 1e-9) {
          ASSERT_EQ(scene.transfer.valid[p][y][x].item<bool>(), in_view)
              << p << " " << x << " " << y;
        }
        if (!scene.transfer.valid[p][y][x].item<bool>()) continue;
        weight_sum += 1.0;
        if (j == 1) expected_sum += std::abs(slope * (up + offset));
      }
    }
  }
  ASSERT_OK_AND_ASSIGN(const CrossViewLoss cv,
                       ComputeCrossViewLoss(student, scene.transfer, weights));
  EXPECT_NEAR(cv.weight_sum.item<double>(), weight_sum, 0.0);
  EXPECT_NEAR(cv.weighted_abs_sum.item<double>(), expected_sum, 1e-9 * expected_sum);
  EXPECT_GT(expected_sum, 1.0);
}

TEST(CrossViewLoss, GradientReachesOnlyTheStudentDepth) {
  const PlaneScene scene = MakePlaneScene(ThreeCentres());
  // A teacher whose depth and poses require grad, as if not detached by the caller.
  const at::Tensor teacher_depth = scene.depth.clone().requires_grad_(true);
  const at::Tensor teacher_poses = scene.extrinsics.clone().requires_grad_(true);
  ASSERT_OK_AND_ASSIGN(const geometry::CrossViewTransfer transfer,
                       geometry::TransferAllPairs(teacher_depth, teacher_poses, MakePinhole(3)));
  ASSERT_TRUE(transfer.depth.requires_grad());
  const at::Tensor weights = transfer.valid.to(at::kDouble).requires_grad_(true);
  const at::Tensor student = (1.1 * scene.depth).requires_grad_(true);
  ASSERT_OK_AND_ASSIGN(const CrossViewLoss cv, ComputeCrossViewLoss(student, transfer, weights));
  cv.loss.backward();
  ASSERT_TRUE(student.grad().defined());
  EXPECT_GT(student.grad().abs().sum().item<double>(), 0.0);
  EXPECT_TRUE(at::isfinite(student.grad()).all().item<bool>());
  EXPECT_FALSE(teacher_depth.grad().defined());
  EXPECT_FALSE(teacher_poses.grad().defined());
  EXPECT_FALSE(weights.grad().defined());
  EXPECT_FALSE(cv.weight_sum.requires_grad());
}

TEST(CrossViewLoss, ZeroWeightsGiveZeroLossAndAFiniteZeroGradient) {
  const PlaneScene scene = MakePlaneScene(ThreeCentres());
  const at::Tensor student = (1.1 * scene.depth).requires_grad_(true);
  ASSERT_OK_AND_ASSIGN(
      const CrossViewLoss cv,
      ComputeCrossViewLoss(student, scene.transfer, at::zeros({6, kH, kW}, at::kDouble)));
  EXPECT_EQ(cv.loss.item<double>(), 0.0);
  EXPECT_EQ(cv.weight_sum.item<double>(), 0.0);
  ASSERT_TRUE(cv.loss.requires_grad());
  cv.loss.backward();
  ASSERT_TRUE(student.grad().defined());
  EXPECT_EQ(student.grad().abs().max().item<double>(), 0.0);
}

TEST(CrossViewLoss, NonFiniteTransfersAtZeroWeightPixelsLeaveLossAndGradientFinite) {
  const PlaneScene scene = MakePlaneScene(ThreeCentres());
  geometry::CrossViewTransfer transfer = scene.transfer;
  transfer.valid = at::Tensor();  // weights alone decide
  // Half of the pixels get w = 0 and a NaN / Inf transfer.
  const at::Tensor keep = scene.transfer.valid & (at::arange(kW).reshape({1, 1, kW}) % 2 == 0);
  transfer.depth = at::where(keep, scene.transfer.depth,
                             at::where(at::arange(kW).reshape({1, 1, kW}) % 4 == 1,
                                       at::full_like(scene.transfer.depth, kNaN),
                                       at::full_like(scene.transfer.depth, kInf)));
  transfer.pixels = at::where(keep.unsqueeze(-1), scene.transfer.pixels,
                              at::full_like(scene.transfer.pixels, kNaN));
  const at::Tensor weights = keep.to(at::kDouble) * 0.7;
  const at::Tensor student = (1.1 * scene.depth).requires_grad_(true);
  ASSERT_OK_AND_ASSIGN(const CrossViewLoss cv, ComputeCrossViewLoss(student, transfer, weights));
  EXPECT_TRUE(std::isfinite(cv.loss.item<double>()));
  EXPECT_GT(cv.loss.item<double>(), 0.0);
  cv.loss.backward();
  EXPECT_TRUE(at::isfinite(student.grad()).all().item<bool>());
  // Same value as the clean transfer with the same weights.
  ASSERT_OK_AND_ASSIGN(const CrossViewLoss clean,
                       ComputeCrossViewLoss(1.1 * scene.depth, scene.transfer, weights));
  EXPECT_NEAR(cv.loss.item<double>(), clean.loss.item<double>(), 1e-15);
}

TEST(CrossViewLoss, RefusesInvalidWeightsAndShapes) {
  const PlaneScene scene = MakePlaneScene(ThreeCentres());
  const at::Tensor weights = scene.transfer.valid.to(at::kDouble);
  EXPECT_THAT(ComputeCrossViewLoss(scene.depth, scene.transfer, -weights).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("negative or non-finite")));
  EXPECT_THAT(ComputeCrossViewLoss(scene.depth, scene.transfer, at::ones_like(weights)).status(),
              StatusIs(StatusCode::kInvalidArgument,
                       HasSubstr("w > 0 where teacher_transfer.valid is false")));
  geometry::CrossViewTransfer nan_depth = scene.transfer;
  nan_depth.depth = at::where(scene.transfer.valid, at::full_like(scene.transfer.depth, kNaN),
                              scene.transfer.depth);
  EXPECT_THAT(ComputeCrossViewLoss(scene.depth, nan_depth, weights).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("not finite")));
  EXPECT_THAT(ComputeCrossViewLoss(scene.depth, scene.transfer, weights.narrow(0, 0, 5)).status(),
              StatusIs(StatusCode::kInvalidArgument,
                       HasSubstr("weights: expected shape [P,H,W] = [6,40,48], got [5,40,48]")));
  EXPECT_THAT(ComputeCrossViewLoss(scene.depth.narrow(2, 0, 47), scene.transfer, weights).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("teacher_transfer.pixels")));
  EXPECT_THAT(ComputeCrossViewLoss(scene.depth.narrow(0, 0, 2), scene.transfer, weights).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("outside [0, 2)")));
  EXPECT_THAT(
      ComputeCrossViewLoss(scene.depth.to(at::kLong), scene.transfer, weights).status(),
      StatusIs(StatusCode::kInvalidArgument, HasSubstr("student_depth: expected a floating")));
}

TEST(CrossViewLoss, WorksInFloat32) {
  const PlaneScene scene = MakePlaneScene(ThreeCentres());
  const at::Tensor student = scene.depth.to(at::kFloat).requires_grad_(true);
  ASSERT_OK_AND_ASSIGN(const CrossViewLoss cv,
                       ComputeCrossViewLoss(student, scene.transfer, scene.transfer.valid));
  EXPECT_EQ(cv.loss.scalar_type(), at::kFloat);
  EXPECT_LT(cv.loss.item<double>(), 1e-5);
  cv.loss.backward();
  EXPECT_TRUE(at::isfinite(student.grad()).all().item<bool>());
}

// ---- Medians, L_anc and Delta_scale ---------------------------------------------------------

// Positive random depths [S,H,W] in [1, 5] with a few invalid pixels (NaN, 0, -1, Inf).
at::Tensor RandomDepth(int64_t s, uint64_t seed) {
  ManualSeedCpu(seed);
  at::Tensor d = 1.0 + 4.0 * at::rand({s, 6, 7}, at::kDouble);
  d[0][0][0] = kNaN;
  d[0][1][1] = 0.0;
  d[s - 1][2][3] = -1.0;
  d[s - 1][5][6] = kInf;
  return d;
}

TEST(FrameMedians, TakesTheLowerMiddleOfTheValidPixelsAndNaNForEmptyFrames) {
  at::Tensor depth = at::full({3, 2, 3}, kNaN, at::kDouble);
  depth[0] = at::tensor({4.0, 1.0, 3.0, 2.0, 0.0, kInf}, at::kDouble).reshape({2, 3});
  depth[1] = at::tensor({5.0, 9.0, 7.0, 1.0, 2.0, 3.0}, at::kDouble).reshape({2, 3});
  at::Tensor valid = at::ones({3, 2, 3}, at::kBool);
  valid[1][1] = false;  // frame 1: {5, 9, 7}
  const at::Tensor medians = FrameMedians(depth, valid);
  ASSERT_EQ(medians.size(0), 3);
  EXPECT_EQ(medians[0].item<double>(), 2.0);  // {4, 1, 3, 2}: lower middle
  EXPECT_EQ(medians[1].item<double>(), 7.0);
  EXPECT_TRUE(std::isnan(medians[2].item<double>()));
  EXPECT_EQ(FrameMedians(depth, at::Tensor())[1].item<double>(), 3.0);  // {1,2,3,5,7,9}
}

TEST(AnchorLoss, IsLogTwoForAStudentAtTwiceTheReference) {
  const at::Tensor reference = RandomDepth(3, 1);
  const at::Tensor student = (2.0 * reference).requires_grad_(true);
  ASSERT_OK_AND_ASSIGN(const at::Tensor loss, ComputeAnchorLoss(student, reference, at::Tensor()));
  EXPECT_EQ(loss.dim(), 0);
  EXPECT_NEAR(loss.item<double>(), std::log(2.0), 1e-15);
  // d L / d med_i = 1 / (S med_i), all of it on frame i's median pixel.
  loss.backward();
  const at::Tensor medians = FrameMedians(student.detach(), at::Tensor());
  for (int64_t i = 0; i < 3; ++i) {
    const at::Tensor g = student.grad()[i];
    EXPECT_EQ((g != 0).sum().item<int64_t>(), 1) << i;
    EXPECT_NEAR(g.sum().item<double>(), 1.0 / (3.0 * medians[i].item<double>()), 1e-15) << i;
  }
}

TEST(AnchorLoss, IsZeroForEqualDepthsAndDoesNotDifferentiateTheReference) {
  const at::Tensor reference = RandomDepth(4, 2).requires_grad_(true);
  const at::Tensor student = reference.detach().clone().requires_grad_(true);
  ASSERT_OK_AND_ASSIGN(const at::Tensor loss, ComputeAnchorLoss(student, reference, at::Tensor()));
  EXPECT_EQ(loss.item<double>(), 0.0);
  loss.backward();
  EXPECT_TRUE(at::isfinite(student.grad()).all().item<bool>());
  EXPECT_FALSE(reference.grad().defined());
}

TEST(AnchorLoss, UsesOnlyValidPixelsAndSkipsEmptyFrames) {
  const at::Tensor reference = RandomDepth(3, 3);
  at::Tensor student = 2.0 * reference;
  at::Tensor valid = at::ones({3, 6, 7}, at::kBool);
  // Columns 0-2 of every frame are excluded, and there the student is at 10x.
  valid.narrow(2, 0, 3).fill_(false);
  student.narrow(2, 0, 3).mul_(5.0);
  valid[2].fill_(false);  // frame 2 has no valid pixel: left out
  student[2].fill_(kNaN);
  const at::Tensor leaf = student.detach().requires_grad_(true);
  ASSERT_OK_AND_ASSIGN(const at::Tensor loss, ComputeAnchorLoss(leaf, reference, valid));
  EXPECT_NEAR(loss.item<double>(), std::log(2.0), 1e-15);
  // The empty frame's NaN reaches neither the loss nor the gradient.
  loss.backward();
  EXPECT_TRUE(at::isfinite(leaf.grad()).all().item<bool>());
  EXPECT_EQ(leaf.grad()[2].abs().max().item<double>(), 0.0);
  EXPECT_GT(leaf.grad()[0].abs().max().item<double>(), 0.0);
}

TEST(AnchorLoss, WithoutAnyValidPixelIsAConnectedZero) {
  const at::Tensor reference = RandomDepth(2, 4);
  const at::Tensor student = at::full({2, 6, 7}, kNaN, at::kDouble).requires_grad_(true);
  ASSERT_OK_AND_ASSIGN(const at::Tensor loss, ComputeAnchorLoss(student, reference, at::Tensor()));
  EXPECT_EQ(loss.item<double>(), 0.0);
  ASSERT_TRUE(loss.requires_grad());
  loss.backward();
  EXPECT_EQ(student.grad().abs().max().item<double>(), 0.0);
}

TEST(AnchorLoss, RefusesMismatchedShapesAndNonBoolMasks) {
  const at::Tensor reference = RandomDepth(3, 5);
  EXPECT_THAT(ComputeAnchorLoss(reference, reference.narrow(0, 0, 2), at::Tensor()).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("reference_depth: expected shape")));
  EXPECT_THAT(ComputeAnchorLoss(reference, reference, at::ones({3, 6, 7}, at::kFloat)).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("valid: expected dtype bool")));
  EXPECT_THAT(ComputeAnchorLoss(reference[0], reference[0], at::Tensor()).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("student_depth: expected shape")));
}

TEST(ScaleDrift, IsTheMeanRelativeMedianChange) {
  const at::Tensor reference = RandomDepth(3, 6);
  ASSERT_OK_AND_ASSIGN(const double drift, ScaleDrift(1.1 * reference, reference, at::Tensor()));
  EXPECT_NEAR(drift, 0.1, 1e-12);
  at::Tensor mixed = reference.clone();
  mixed[0].mul_(1.1);
  mixed[1].mul_(0.8);
  ASSERT_OK_AND_ASSIGN(const double mixed_drift, ScaleDrift(mixed, reference, at::Tensor()));
  EXPECT_NEAR(mixed_drift, (0.1 + 0.2 + 0.0) / 3.0, 1e-12);
  ASSERT_OK_AND_ASSIGN(const double none, ScaleDrift(reference, reference, at::Tensor()));
  EXPECT_EQ(none, 0.0);
}

TEST(ScaleDrift, IsNaNWhenAFrameHasNoValidPixelAndNeedsNoGrad) {
  const at::Tensor reference = RandomDepth(2, 7);
  at::Tensor student = (1.1 * reference).requires_grad_(true);
  at::Tensor valid = at::ones({2, 6, 7}, at::kBool);
  valid[1].fill_(false);
  ASSERT_OK_AND_ASSIGN(const double drift, ScaleDrift(student, reference, valid));
  EXPECT_TRUE(std::isnan(drift));
  EXPECT_THAT(ScaleDrift(student, reference.narrow(1, 0, 5), at::Tensor()).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("reference_depth")));
}

}  // namespace
}  // namespace colon3r::training
