#include "colon3r/metrics/depth_metrics.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <vector>

#include "colon3r/testing/status_matchers.hpp"

namespace colon3r::metrics {
namespace {

using ::colon3r::testing::StatusIs;
using ::testing::AllOf;
using ::testing::HasSubstr;

at::Tensor Make(const std::vector<double>& values, at::IntArrayRef shape) {
  return at::tensor(values, at::dtype(at::kDouble)).view(shape).clone();
}

// Two frames of 2x2. Frame 1 has one masked pixel (pred 1000, a huge error) and one pixel with
// d* = 0 (invalid by definition), so 6 pixels count.
struct DepthFixture {
  at::Tensor gt = Make({1, 2, 4, 5,    // frame 0
                        10, 2, 0, 8},  // frame 1: (0,1) masked, (1,0) d* = 0
                       {2, 2, 2});
  at::Tensor pred = Make({1.1, 2.6, 4, 4,  //
                          12, 1000, 3, 9.6},
                         {2, 2, 2});
  at::Tensor valid = Make({1, 1, 1, 1, 1, 0, 1, 1}, {2, 2, 2}).to(at::kBool);
};

TEST(DepthMetrics, MatchesHandComputedValuesPooledOverFrames) {
  DepthFixture f;
  ASSERT_OK_AND_ASSIGN(DepthMetrics m, ComputeDepthMetrics(f.pred, f.gt, f.valid));
  EXPECT_EQ(m.valid_pixels, 6);
  // |d - d*| / d*: 0.1/1, 0.6/2, 0/4, 1/5, 2/10, 1.6/8 = 0.1, 0.3, 0, 0.2, 0.2, 0.2; sum 1.0.
  // Pooled: 1.0 / 6. (Per-frame first would give (0.6/4 + 0.4/2) / 2 = 0.175.)
  EXPECT_NEAR(m.abs_rel, 1.0 / 6.0, 1e-12);
  // max(d/d*, d*/d): 1.1 ok, 1.3 no, 1.0 ok, 5/4 = 1.25 no (strict <), 1.2 ok, 1.2 ok -> 4/6.
  EXPECT_NEAR(m.delta1, 4.0 / 6.0, 1e-12);
}

TEST(DepthMetrics, Float32InputsAndUint8MaskGiveTheSameValues) {
  DepthFixture f;
  ASSERT_OK_AND_ASSIGN(
      DepthMetrics m,
      ComputeDepthMetrics(f.pred.to(at::kFloat), f.gt.to(at::kFloat), f.valid.to(at::kByte)));
  EXPECT_EQ(m.valid_pixels, 6);
  EXPECT_NEAR(m.abs_rel, 1.0 / 6.0, 1e-6);  // float32 rounding of the inputs only
  EXPECT_NEAR(m.delta1, 4.0 / 6.0, 1e-12);
}

TEST(DepthMetrics, InvalidPixelsWithHugeErrorsDoNotChangeTheResult) {
  DepthFixture f;
  ASSERT_OK_AND_ASSIGN(DepthMetrics before, ComputeDepthMetrics(f.pred, f.gt, f.valid));
  at::Tensor pred = f.pred.clone();
  pred[1][0][1] = 1e12;                                      // masked pixel
  pred[1][1][0] = std::numeric_limits<double>::quiet_NaN();  // pixel with d* = 0
  at::Tensor gt = f.gt.clone();
  gt[1][0][1] = std::numeric_limits<double>::infinity();  // masked and non-finite GT
  ASSERT_OK_AND_ASSIGN(DepthMetrics after, ComputeDepthMetrics(pred, gt, f.valid));
  EXPECT_EQ(after.valid_pixels, before.valid_pixels);
  EXPECT_DOUBLE_EQ(after.abs_rel, before.abs_rel);
  EXPECT_DOUBLE_EQ(after.delta1, before.delta1);
}

TEST(DepthMetrics, NonFiniteGroundTruthIsInvalidWithoutAMask) {
  at::Tensor gt = Make({2, 4, std::numeric_limits<double>::quiet_NaN(), -1}, {1, 2, 2});
  at::Tensor pred = Make({3, 4, 5, 6}, {1, 2, 2});
  ASSERT_OK_AND_ASSIGN(DepthMetrics m, ComputeDepthMetrics(pred, gt));
  EXPECT_EQ(m.valid_pixels, 2);
  EXPECT_NEAR(m.abs_rel, (0.5 + 0.0) / 2, 1e-12);  // 1/2 and 0/4
  EXPECT_NEAR(m.delta1, 0.5, 1e-12);               // 1.5 fails, 1.0 passes
}

TEST(DepthMetrics, NonPositivePredictionFailsDelta1AndUsesItsValueInAbsRel) {
  at::Tensor gt = Make({2, 2, 2, 2}, {1, 2, 2});
  at::Tensor pred = Make({0, -1, 2, 2.2}, {1, 2, 2});
  ASSERT_OK_AND_ASSIGN(DepthMetrics m, ComputeDepthMetrics(pred, gt));
  // |0-2|/2 = 1, |-1-2|/2 = 1.5, 0, 0.1 -> 2.6 / 4.
  EXPECT_NEAR(m.abs_rel, 2.6 / 4, 1e-12);
  // d = 0 and d = -1 fail; without the rule d = -1 would pass (max(-0.5, -2) = -0.5 < 1.25).
  EXPECT_NEAR(m.delta1, 0.5, 1e-12);
}

TEST(DepthMetrics, NonFinitePredictionFailsDelta1AndMakesAbsRelNonFinite) {
  at::Tensor gt = Make({2, 2}, {1, 1, 2});
  at::Tensor pred = Make({std::numeric_limits<double>::quiet_NaN(), 2}, {1, 1, 2});
  ASSERT_OK_AND_ASSIGN(DepthMetrics m, ComputeDepthMetrics(pred, gt));
  EXPECT_TRUE(std::isnan(m.abs_rel));
  EXPECT_NEAR(m.delta1, 0.5, 1e-12);
}

TEST(DepthMetrics, ShapeMismatchNamesTheTensorAndTheExpectedShape) {
  at::Tensor pred = at::ones({2, 2, 2}, at::kDouble);
  EXPECT_THAT(ComputeDepthMetrics(pred, at::ones({2, 2, 3}, at::kDouble)).status(),
              StatusIs(StatusCode::kInvalidArgument,
                       HasSubstr("gt_depth has shape [2,2,3], expected [2,2,2] like pred_depth")));
  EXPECT_THAT(ComputeDepthMetrics(at::ones({2, 2}, at::kDouble), pred).status(),
              StatusIs(StatusCode::kInvalidArgument,
                       HasSubstr("pred_depth has shape [2,2], expected [S,H,W]")));
  EXPECT_THAT(ComputeDepthMetrics(pred, pred, at::ones({1, 2, 2}, at::kBool)).status(),
              StatusIs(StatusCode::kInvalidArgument,
                       HasSubstr("gt_valid has shape [1,2,2], expected [2,2,2] like pred_depth")));
  EXPECT_THAT(ComputeDepthMetrics(pred, pred, at::ones({2, 2, 2}, at::kFloat)).status(),
              StatusIs(StatusCode::kInvalidArgument,
                       AllOf(HasSubstr("gt_valid has dtype Float"), HasSubstr("bool"))));
}

TEST(DepthMetrics, WindowWithoutValidPixelsIsAnError) {
  at::Tensor pred = at::ones({2, 2, 2}, at::kDouble);
  EXPECT_THAT(ComputeDepthMetrics(pred, pred, at::zeros({2, 2, 2}, at::kBool)).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("no valid pixel")));
  EXPECT_THAT(ComputeDepthMetrics(pred, at::zeros({2, 2, 2}, at::kDouble)).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("no valid pixel")));
}

}  // namespace
}  // namespace colon3r::metrics
