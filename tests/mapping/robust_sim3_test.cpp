#include "colon3r/mapping/robust_sim3.hpp"

#include <gtest/gtest.h>

#include <cmath>

#include "synthetic_scene.hpp"

namespace colon3r::mapping {
namespace {

using testing::MakeSim3;
using testing::Unit;

// 500 points in a 10 cm box, their images under `truth`, and 20% of the images moved by up to
// 20 cm (gross outliers).
struct Problem {
  Eigen::Matrix3Xd src, dst;
  std::vector<bool> outlier;
};

Problem MakeProblem(const geometry::Sim3& truth, double outliers, int n = 500) {
  Problem p{Eigen::Matrix3Xd(3, n), Eigen::Matrix3Xd(3, n), std::vector<bool>(n)};
  for (int i = 0; i < n; ++i) {
    p.src.col(i) = 10.0 * Eigen::Vector3d(Unit(3 * i), Unit(3 * i + 1), Unit(3 * i + 2));
    p.dst.col(i) = truth.Apply(Eigen::Vector3d(p.src.col(i)));
    p.outlier[i] = Unit(7000 + i) < outliers;
    if (p.outlier[i]) {
      p.dst.col(i) += 20.0 * Eigen::Vector3d(Unit(9000 + 3 * i) - 0.5, Unit(9001 + 3 * i) - 0.5,
                                             Unit(9002 + 3 * i) - 0.5);
    }
  }
  return p;
}

TEST(RobustSim3, RecoversTheSimilarityDespiteTwentyPercentGrossOutliers) {
  const geometry::Sim3 truth = MakeSim3(1.7, 0.8, {1, -2, 0.5}, {3, -1, 12});
  const Problem p = MakeProblem(truth, 0.2);
  auto fit = EstimateRobustSim3(p.src, p.dst, RobustSim3Options{});
  ASSERT_TRUE(fit.ok()) << fit.status();
  EXPECT_NEAR(fit->dst_from_src.s / truth.s, 1.0, 1e-12);
  EXPECT_LT(geometry::RotationAngle(fit->dst_from_src.R * truth.R.transpose()), 1e-12);
  EXPECT_LT((fit->dst_from_src.t - truth.t).norm(), 1e-10);
  EXPECT_LT(fit->rms_residual, 1e-10);
  // Exactly the clean points are inliers (every outlier moved well beyond the threshold).
  int expected = 0;
  for (size_t i = 0; i < p.outlier.size(); ++i) expected += p.outlier[i] ? 0 : 1;
  EXPECT_GT(expected, 350);
  EXPECT_EQ(static_cast<int>(fit->inliers.size()), expected);
  for (int i : fit->inliers) EXPECT_FALSE(p.outlier[static_cast<size_t>(i)]) << i;
}

TEST(RobustSim3, SameSeedSameResultAndTheThresholdScalesWithTheSpread) {
  const geometry::Sim3 truth = MakeSim3(0.3, 2.0, {0, 1, 1}, {-5, 2, 1});
  const Problem p = MakeProblem(truth, 0.3);
  RobustSim3Options options;
  options.seed = 11;
  auto a = EstimateRobustSim3(p.src, p.dst, options);
  auto b = EstimateRobustSim3(p.src, p.dst, options);
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ(a->inliers, b->inliers);
  EXPECT_EQ(a->dst_from_src.s, b->dst_from_src.s);
  EXPECT_NEAR(a->dst_from_src.s, truth.s, 1e-12);
  // threshold = inlier_fraction * RMS distance of dst to its centroid.
  const Eigen::Vector3d centroid = p.dst.rowwise().mean();
  const double spread = std::sqrt((p.dst.colwise() - centroid).squaredNorm() / p.dst.cols());
  EXPECT_NEAR(a->threshold, options.inlier_fraction * spread, 1e-12 * spread);
}

TEST(RobustSim3, RejectsBadInput) {
  const Eigen::Matrix3Xd two = Eigen::Matrix3Xd::Random(3, 2);
  EXPECT_EQ(EstimateRobustSim3(two, two, {}).status().code(), StatusCode::kInvalidArgument);
  const Eigen::Matrix3Xd five = Eigen::Matrix3Xd::Random(3, 5);
  EXPECT_EQ(EstimateRobustSim3(five, two, {}).status().code(), StatusCode::kInvalidArgument);
  RobustSim3Options bad;
  bad.inlier_fraction = 0;
  const Status status = EstimateRobustSim3(five, five, bad).status();
  EXPECT_NE(status.message().find("inlier_fraction"), std::string::npos) << status;
  // Collinear points determine no rotation.
  Eigen::Matrix3Xd line(3, 10);
  for (int i = 0; i < 10; ++i) line.col(i) = Eigen::Vector3d(i, 2.0 * i, 0);
  EXPECT_EQ(EstimateRobustSim3(line, line, {}).status().code(), StatusCode::kFailedPrecondition);
}

}  // namespace
}  // namespace colon3r::mapping
