#include "colon3r/geometry/se3.hpp"

#include <Eigen/Geometry>

#include <cmath>
#include <random>

#include "colon3r/testing/status_matchers.hpp"

namespace colon3r::geometry {
namespace {

using ::colon3r::testing::StatusIs;
using ::testing::HasSubstr;

constexpr double kPi = 3.14159265358979323846;

Eigen::Matrix3d AxisAngle(double angle, const Eigen::Vector3d& axis) {
  return Eigen::AngleAxisd(angle, axis.normalized()).toRotationMatrix();
}

SE3 RandomSE3(std::mt19937& rng) {
  std::normal_distribution<double> n(0.0, 1.0);
  SE3 pose;
  pose.R = Eigen::Quaterniond(n(rng), n(rng), n(rng), n(rng)).normalized().toRotationMatrix();
  pose.t = Eigen::Vector3d(n(rng), n(rng), n(rng)) * 3.0;
  return pose;
}

double MaxAbs(const at::Tensor& t) { return t.abs().max().item<double>(); }

TEST(SE3, ComposeAndInverseSatisfyTheGroupIdentities) {
  std::mt19937 rng(7);
  for (int trial = 0; trial < 20; ++trial) {
    const SE3 a = RandomSE3(rng), b = RandomSE3(rng);
    const Eigen::Vector3d x(0.3, -1.2, 2.5);
    EXPECT_LT(((a * b).Apply(x) - a.Apply(b.Apply(x))).norm(), 1e-12);
    EXPECT_LT(((a * a.Inverse()).Matrix3x4() - SE3::Identity().Matrix3x4()).norm(), 1e-12);
    EXPECT_LT(((a.Inverse() * a).Matrix3x4() - SE3::Identity().Matrix3x4()).norm(), 1e-12);
    EXPECT_LT(((a * b).Inverse().Matrix3x4() - (b.Inverse() * a.Inverse()).Matrix3x4()).norm(),
              1e-12);
    EXPECT_EQ(SE3::FromMatrix3x4(a.Matrix3x4()).Matrix3x4(), a.Matrix3x4());
  }
}

TEST(SE3, RotationAngleIsAccurateFromZeroToPi) {
  const Eigen::Vector3d axis(1.0, -2.0, 0.5);
  for (double angle : {0.0, 1e-9, 1e-4, 0.3, 1.0, 2.0, kPi - 1e-4, kPi - 1e-7, kPi}) {
    SE3 pose;
    pose.R = AxisAngle(angle, axis);
    EXPECT_NEAR(pose.RotationAngle(), angle, 1e-9) << angle;
  }
}

TEST(Sim3, ComposeAndInverseSatisfyTheGroupIdentities) {
  Sim3 a;
  a.s = 2.5;
  a.R = AxisAngle(0.7, {0.0, 1.0, 1.0});
  a.t = Eigen::Vector3d(1.0, -2.0, 3.0);
  Sim3 b;
  b.s = 0.4;
  b.R = AxisAngle(-1.9, {1.0, 0.0, 0.2});
  b.t = Eigen::Vector3d(-0.5, 0.1, 0.0);
  const Eigen::Vector3d x(0.3, -1.2, 2.5);
  EXPECT_LT(((a * b).Apply(x) - a.Apply(b.Apply(x))).norm(), 1e-12);
  EXPECT_LT((a.Inverse().Apply(a.Apply(x)) - x).norm(), 1e-12);
  EXPECT_NEAR((a * a.Inverse()).s, 1.0, 1e-15);
  EXPECT_LT(((a * a.Inverse()).t).norm(), 1e-12);
}

class UmeyamaTest : public ::testing::Test {
 protected:
  Eigen::Matrix3Xd RandomPoints(int n) {
    std::mt19937 rng(99);
    std::uniform_real_distribution<double> u(-5.0, 5.0);
    Eigen::Matrix3Xd points(3, n);
    for (int k = 0; k < n; ++k) points.col(k) = Eigen::Vector3d(u(rng), u(rng), u(rng));
    return points;
  }
};

TEST_F(UmeyamaTest, RecoversAKnownSimilarityFromNoiselessPoints) {
  Sim3 truth;
  truth.s = 2.5;
  truth.R = AxisAngle(2.1, {0.3, -0.4, 0.8});
  truth.t = Eigen::Vector3d(10.0, -3.0, 0.5);
  const Eigen::Matrix3Xd src = RandomPoints(50);
  ASSERT_OK_AND_ASSIGN(const Sim3 fit, Umeyama(src, truth.Apply(src)));
  EXPECT_NEAR(fit.s, 2.5, 1e-9);
  EXPECT_LT((fit.R - truth.R).norm(), 1e-9);
  EXPECT_LT((fit.t - truth.t).norm(), 1e-9);
  EXPECT_NEAR(fit.R.determinant(), 1.0, 1e-12);
}

TEST_F(UmeyamaTest, RecoversARigidTransformWithoutScaleAndFromThreeCoplanarPoints) {
  Sim3 truth;
  truth.R = AxisAngle(kPi - 1e-3, {1.0, 1.0, 0.0});
  truth.t = Eigen::Vector3d(-1.0, 2.0, 4.0);
  const Eigen::Matrix3Xd src = RandomPoints(3);  // three points always span a plane
  ASSERT_OK_AND_ASSIGN(const Sim3 rigid, Umeyama(src, truth.Apply(src), /*with_scale=*/false));
  EXPECT_EQ(rigid.s, 1.0);
  EXPECT_LT((rigid.R - truth.R).norm(), 1e-9);
  EXPECT_LT((rigid.t - truth.t).norm(), 1e-9);
  // A scaled target fitted without scale keeps s = 1 and the right rotation.
  Sim3 scaled = truth;
  scaled.s = 3.0;
  ASSERT_OK_AND_ASSIGN(const Sim3 unscaled, Umeyama(src, scaled.Apply(src), false));
  EXPECT_EQ(unscaled.s, 1.0);
  EXPECT_LT((unscaled.R - truth.R).norm(), 1e-9);
}

TEST_F(UmeyamaTest, RejectsTooFewMismatchedOrCollinearPoints) {
  const Eigen::Matrix3Xd two = RandomPoints(2);
  EXPECT_THAT(Umeyama(two, two).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("at least 3 point pairs, got 2")));
  EXPECT_THAT(Umeyama(RandomPoints(4), RandomPoints(5)).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("src has 4 points but dst has 5")));
  Eigen::Matrix3Xd line(3, 5);
  for (int k = 0; k < 5; ++k)
    line.col(k) = Eigen::Vector3d(1.0, 2.0, 3.0) * k + Eigen::Vector3d(0, 1, 0);
  EXPECT_THAT(Umeyama(line, line).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("degenerate")));
  const Eigen::Matrix3Xd same = Eigen::Matrix3Xd::Ones(3, 4);
  EXPECT_THAT(Umeyama(same, same).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("degenerate")));
}

TEST(Extrinsics, BatchedHelpersMatchTheScalarSE3) {
  std::mt19937 rng(21);
  std::vector<at::Tensor> as, bs;
  std::vector<SE3> sa, sb;
  for (int k = 0; k < 6; ++k) {
    sa.push_back(RandomSE3(rng));
    sb.push_back(RandomSE3(rng));
    as.push_back(SE3ToTensor(sa.back()));
    bs.push_back(SE3ToTensor(sb.back()));
  }
  const at::Tensor a = at::stack(as).reshape({2, 3, 3, 4});
  const at::Tensor b = at::stack(bs).reshape({2, 3, 3, 4});
  const at::Tensor inv = InvertExtrinsics(a).reshape({6, 3, 4});
  const at::Tensor ab = ComposeExtrinsics(a, b).reshape({6, 3, 4});
  const at::Tensor rel = RelativePose(a, b).reshape({6, 3, 4});
  const at::Tensor angles = RotationAngles(a.narrow(-1, 0, 3)).reshape({6});
  for (int k = 0; k < 6; ++k) {
    EXPECT_LT((SE3FromTensor(inv[k]).Matrix3x4() - sa[k].Inverse().Matrix3x4()).norm(), 1e-12);
    EXPECT_LT((SE3FromTensor(ab[k]).Matrix3x4() - (sa[k] * sb[k]).Matrix3x4()).norm(), 1e-12);
    EXPECT_LT((SE3FromTensor(rel[k]).Matrix3x4() - (sb[k] * sa[k].Inverse()).Matrix3x4()).norm(),
              1e-12);
    EXPECT_NEAR(angles[k].item<double>(), sa[k].RotationAngle(), 1e-12);
  }
  // RelativePose moves camera-i coordinates of a world point to its camera-j coordinates.
  const Eigen::Vector3d world(0.5, -0.25, 4.0);
  const at::Tensor xi =
      at::tensor(std::vector<double>{sa[0].Apply(world).x(), sa[0].Apply(world).y(),
                                     sa[0].Apply(world).z()})
          .reshape({1, 3});
  const at::Tensor xj = TransformPoints(rel[0], xi);
  const Eigen::Vector3d expected = sb[0].Apply(world);
  EXPECT_LT(MaxAbs(xj - at::tensor({expected.x(), expected.y(), expected.z()}).reshape({1, 3})),
            1e-12);
  EXPECT_EQ(SE3ToTensor(sa[0], at::kFloat).scalar_type(), at::kFloat);
}

}  // namespace
}  // namespace colon3r::geometry
