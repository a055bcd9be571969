#include "colon3r/metrics/pose_metrics.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "colon3r/testing/status_matchers.hpp"

namespace colon3r::metrics {
namespace {

using ::colon3r::testing::StatusIs;
using ::testing::HasSubstr;

constexpr double kPi = 3.14159265358979323846;

// Rotation of `deg` degrees about axis 0 (x), 1 (y) or 2 (z), [3,3] float64.
at::Tensor Rotation(int axis, double deg) {
  const double c = std::cos(deg * kPi / 180), s = std::sin(deg * kPi / 180);
  at::Tensor r = at::eye(3, at::kDouble);
  const int a = (axis + 1) % 3, b = (axis + 2) % 3;
  r[a][a] = c;
  r[a][b] = -s;
  r[b][a] = s;
  r[b][b] = c;
  return r;
}

// [R|t] as a 4x4 homogeneous matrix.
at::Tensor Homogeneous(const at::Tensor& r, const std::vector<double>& t) {
  at::Tensor x = at::eye(4, at::kDouble);
  x.narrow(0, 0, 3).narrow(1, 0, 3).copy_(r);
  x.narrow(0, 0, 3).select(1, 3).copy_(at::tensor(t, at::kDouble));
  return x;
}

// World-to-camera poses [S,3,4] from X_0 and the relative motions X_rel (X_{i+1} = X_rel X_i).
at::Tensor Chain(const at::Tensor& first, const std::vector<at::Tensor>& relative) {
  std::vector<at::Tensor> poses = {first};
  for (const at::Tensor& rel : relative) poses.push_back(at::matmul(rel, poses.back()));
  return at::stack(poses).narrow(1, 0, 3).clone();
}

// Ground truth: three frames with arbitrary motions. Prediction: the same relative motions, with
// the rotation of pair 0 off by 10 deg about z and its translation off by (0, 0, 0.5), and pair 1
// off by 20 deg about x and (0, 1.2, -0.9) (norm 1.5).
struct PoseFixture {
  at::Tensor first = Homogeneous(Rotation(1, 30), {1, -2, 3});
  at::Tensor gt_rel0 = Homogeneous(at::matmul(Rotation(2, 5), Rotation(0, -7)), {0.4, 0.1, 2});
  at::Tensor gt_rel1 = Homogeneous(Rotation(1, 12), {-0.3, 0.2, 1.5});
  at::Tensor pred_rel0 = Homogeneous(
      at::matmul(gt_rel0.narrow(0, 0, 3).narrow(1, 0, 3), Rotation(2, 10)), {0.4, 0.1, 2.5});
  at::Tensor pred_rel1 = Homogeneous(
      at::matmul(gt_rel1.narrow(0, 0, 3).narrow(1, 0, 3), Rotation(0, 20)), {-0.3, 1.4, 0.6});
  at::Tensor gt = Chain(first, {gt_rel0, gt_rel1});
  at::Tensor pred = Chain(at::eye(4, at::kDouble), {pred_rel0, pred_rel1});
};

TEST(RelativePoseError, RecoversKnownRotationAndTranslationOffsets) {
  PoseFixture f;
  ASSERT_OK_AND_ASSIGN(PoseMetrics m, ComputeRelativePoseError(f.pred, f.gt));
  EXPECT_EQ(m.pairs, 2);
  // angle(R_gt_rel^T R_gt_rel R_off) = angle(R_off): 10 and 20 deg -> mean 15 deg.
  EXPECT_NEAR(m.rpe_rot_deg, 15.0, 1e-9);
  // ||(0,0,0.5)|| = 0.5 and ||(0,1.2,-0.9)|| = 1.5 -> mean 1.0 (the predicted first pose differs
  // from the GT's: RPE ignores absolute placement).
  EXPECT_NEAR(m.rpe_trans, 1.0, 1e-12);
}

TEST(RelativePoseError, IdenticalPosesHaveZeroError) {
  PoseFixture f;
  ASSERT_OK_AND_ASSIGN(PoseMetrics m, ComputeRelativePoseError(f.gt, f.gt));
  // acos near 1 is ill-conditioned: a trace 1 ulp below 3 gives ~1e-6 deg.
  EXPECT_NEAR(m.rpe_rot_deg, 0.0, 1e-5);
  EXPECT_NEAR(m.rpe_trans, 0.0, 1e-12);
}

TEST(RelativePoseError, AcceptsHomogeneousFloat32Poses) {
  PoseFixture f;
  const at::Tensor bottom = at::tensor({0.0, 0.0, 0.0, 1.0}, at::kDouble).expand({3, 1, 4});
  const at::Tensor pred44 = at::cat({f.pred, bottom}, 1).to(at::kFloat);
  const at::Tensor gt44 = at::cat({f.gt, bottom}, 1).to(at::kFloat);
  ASSERT_OK_AND_ASSIGN(PoseMetrics m, ComputeRelativePoseError(pred44, gt44));
  EXPECT_NEAR(m.rpe_rot_deg, 15.0, 1e-3);  // float32 inputs
  EXPECT_NEAR(m.rpe_trans, 1.0, 1e-5);
}

TEST(RelativePoseError, RotationErrorOf180DegreesIsClampedNotNaN) {
  const at::Tensor gt = at::eye(4, at::kDouble).narrow(0, 0, 3).expand({2, 3, 4}).clone();
  at::Tensor pred = gt.clone();
  pred[1].narrow(1, 0, 3).copy_(Rotation(2, 180));
  ASSERT_OK_AND_ASSIGN(PoseMetrics m, ComputeRelativePoseError(pred, gt));
  EXPECT_NEAR(m.rpe_rot_deg, 180.0, 1e-6);
}

TEST(RelativePoseError, ErrorsNameTheTensorAndTheExpectedShape) {
  const at::Tensor p = at::eye(4, at::kDouble).narrow(0, 0, 3).expand({3, 3, 4}).clone();
  EXPECT_THAT(ComputeRelativePoseError(p, p.narrow(0, 0, 2)).status(),
              StatusIs(StatusCode::kInvalidArgument,
                       HasSubstr("gt_extrinsics has shape [2,3,4], expected [3,3,4] like "
                                 "pred_extrinsics")));
  EXPECT_THAT(ComputeRelativePoseError(at::ones({3, 3, 3}, at::kDouble), p).status(),
              StatusIs(StatusCode::kInvalidArgument,
                       HasSubstr("pred_extrinsics has shape [3,3,3], expected [S,3,4] or "
                                 "[S,4,4]")));
  EXPECT_THAT(ComputeRelativePoseError(p.narrow(0, 0, 1), p.narrow(0, 0, 1)).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("expected S >= 2")));
  EXPECT_THAT(
      ComputeRelativePoseError(at::ones({2, 4, 4}, at::kDouble), at::ones({2, 4, 4}, at::kDouble))
          .status(),
      StatusIs(StatusCode::kInvalidArgument, HasSubstr("bottom row is not [0,0,0,1]")));
}

}  // namespace
}  // namespace colon3r::metrics
