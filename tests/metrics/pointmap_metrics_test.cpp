#include "colon3r/metrics/pointmap_metrics.hpp"
#include "colon3r/tensor/torch_compat.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <vector>

#include "colon3r/testing/status_matchers.hpp"

namespace colon3r::metrics {
namespace {

using ::colon3r::testing::StatusIs;
using ::testing::HasSubstr;

constexpr double kNan = std::numeric_limits<double>::quiet_NaN();

at::Tensor Make(const std::vector<double>& values, at::IntArrayRef shape) {
  return at::tensor(values, at::dtype(at::kDouble)).view(shape).clone();
}

// Two frames of 1x3 pixels: four valid ones, one masked (huge prediction) and one with a NaN GT.
struct PointmapFixture {
  at::Tensor gt = Make({1, 0, 0, /**/ 0, 1, 0, /**/ 5, 5, 5,      // frame 0; (0,2) masked
                        0, 0, 1, /**/ 0, 0, 1, /**/ kNan, 0, 0},  // frame 1; (0,2) NaN GT
                       {2, 1, 3, 3});
  at::Tensor pred = Make({2, 0, 0, /**/ 0, 2, 0, /**/ 1e9, 1e9, 1e9,  //
                          0, 0, 2, /**/ 0, 0, 6, /**/ 1e9, 0, 0},
                         {2, 1, 3, 3});
  at::Tensor valid = Make({1, 1, 0, 1, 1, 1}, {2, 1, 3}).to(at::kBool);
};

TEST(PointmapMetrics, MatchesHandComputedValues) {
  PointmapFixture f;
  ASSERT_OK_AND_ASSIGN(PointmapMetrics m, ComputePointmapMetrics(f.pred, f.gt, f.valid));
  EXPECT_EQ(m.valid_pixels, 4);
  // GT norms 1,1,1,1 -> scale 1. Prediction norms 2,2,2,6 -> scale 3, so the normalised
  // prediction is (2/3,0,0), (0,2/3,0), (0,0,2/3), (0,0,2): distances 1/3, 1/3, 1/3, 1.
  EXPECT_NEAR(m.gt_scale, 1.0, 1e-12);
  EXPECT_NEAR(m.pred_scale, 3.0, 1e-12);
  EXPECT_NEAR(m.l2_mean, (3 * (1.0 / 3) + 1) / 4, 1e-12);  // 0.5
  // p95: position 0.95 * 3 = 2.85 between 1/3 and 1: 1/3 + 0.85 * 2/3 = 0.9.
  EXPECT_NEAR(m.l2_p95, 0.9, 1e-12);
}

TEST(PointmapMetrics, InvariantToTheScaleOfEitherPointmap) {
  colon3r::ManualSeedCpu(7);
  const at::Tensor gt = at::randn({3, 4, 5, 3}, at::kDouble) + 2.0;
  const at::Tensor pred = gt + 0.3 * at::randn({3, 4, 5, 3}, at::kDouble);
  const at::Tensor valid = at::rand({3, 4, 5}, at::kDouble) > 0.2;
  ASSERT_OK_AND_ASSIGN(PointmapMetrics base, ComputePointmapMetrics(pred, gt, valid));
  ASSERT_GT(base.l2_mean, 0.01);
  for (double factor : {1e-3, 0.5, 7.3, 1e4}) {
    SCOPED_TRACE(factor);
    ASSERT_OK_AND_ASSIGN(PointmapMetrics scaled, ComputePointmapMetrics(pred * factor, gt, valid));
    EXPECT_NEAR(scaled.l2_mean, base.l2_mean, 1e-12 * base.l2_mean);
    EXPECT_NEAR(scaled.l2_p95, base.l2_p95, 1e-12 * base.l2_p95);
    EXPECT_NEAR(scaled.pred_scale, factor * base.pred_scale, 1e-12 * factor * base.pred_scale);
    ASSERT_OK_AND_ASSIGN(PointmapMetrics gt_scaled,
                         ComputePointmapMetrics(pred, gt * factor, valid));
    EXPECT_NEAR(gt_scaled.l2_mean, base.l2_mean, 1e-12 * base.l2_mean);
  }
}

TEST(PointmapMetrics, InvalidPixelsWithHugeErrorsDoNotChangeTheResult) {
  PointmapFixture f;
  ASSERT_OK_AND_ASSIGN(PointmapMetrics before, ComputePointmapMetrics(f.pred, f.gt, f.valid));
  at::Tensor pred = f.pred.clone();
  pred[0][0][2][0] = -1e15;
  pred[1][0][2][1] = kNan;
  ASSERT_OK_AND_ASSIGN(PointmapMetrics after, ComputePointmapMetrics(pred, f.gt, f.valid));
  EXPECT_DOUBLE_EQ(after.l2_mean, before.l2_mean);
  EXPECT_DOUBLE_EQ(after.l2_p95, before.l2_p95);
}

TEST(PointmapMetrics, NonFinitePredictionAtAValidPixelGivesNaN) {
  PointmapFixture f;
  at::Tensor pred = f.pred.clone();
  pred[0][0][0][0] = kNan;
  ASSERT_OK_AND_ASSIGN(PointmapMetrics m, ComputePointmapMetrics(pred, f.gt, f.valid));
  EXPECT_TRUE(std::isnan(m.l2_mean));
  EXPECT_TRUE(std::isnan(m.l2_p95));
}

TEST(PointmapMetrics, ErrorsNameTheTensorAndTheExpectedShape) {
  const at::Tensor p = at::ones({2, 1, 3, 3}, at::kDouble);
  EXPECT_THAT(ComputePointmapMetrics(p, at::ones({2, 1, 2, 3}, at::kDouble)).status(),
              StatusIs(StatusCode::kInvalidArgument,
                       HasSubstr("gt_points has shape [2,1,2,3], expected [2,1,3,3] like "
                                 "pred_points")));
  EXPECT_THAT(ComputePointmapMetrics(at::ones({2, 1, 3, 2}, at::kDouble), p).status(),
              StatusIs(StatusCode::kInvalidArgument,
                       HasSubstr("pred_points has shape [2,1,3,2], expected [S,H,W,3]")));
  EXPECT_THAT(ComputePointmapMetrics(p, p, at::ones({2, 3}, at::kBool)).status(),
              StatusIs(StatusCode::kInvalidArgument,
                       HasSubstr("gt_valid has shape [2,3], expected [2,1,3]")));
  EXPECT_THAT(ComputePointmapMetrics(p, p, at::zeros({2, 1, 3}, at::kBool)).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("no valid pixel")));
  EXPECT_THAT(ComputePointmapMetrics(p, at::zeros({2, 1, 3, 3}, at::kDouble)).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("gt_points have mean distance 0")));
}

TEST(Percentile, UsesNumpysLinearInterpolation) {
  std::vector<double> one_to_twenty;
  for (int i = 20; i >= 1; --i) one_to_twenty.push_back(i);  // unsorted on purpose
  // numpy.percentile(np.arange(1, 21), 95) = 1 + 0.95 * 19 = 19.05.
  ASSERT_OK_AND_ASSIGN(double p95, Percentile(one_to_twenty, 95));
  EXPECT_NEAR(p95, 19.05, 1e-12);
  ASSERT_OK_AND_ASSIGN(double p50, Percentile({1, 2, 3, 4}, 50));
  EXPECT_DOUBLE_EQ(p50, 2.5);
  ASSERT_OK_AND_ASSIGN(double p0, Percentile({3, 1, 2}, 0));
  EXPECT_DOUBLE_EQ(p0, 1);
  ASSERT_OK_AND_ASSIGN(double p100, Percentile({3, 1, 2}, 100));
  EXPECT_DOUBLE_EQ(p100, 3);
  ASSERT_OK_AND_ASSIGN(double single, Percentile({4.5}, 95));
  EXPECT_DOUBLE_EQ(single, 4.5);
  // numpy: np.percentile([0, 10], 33) = 3.3.
  ASSERT_OK_AND_ASSIGN(double p33, Percentile({10, 0}, 33));
  EXPECT_NEAR(p33, 3.3, 1e-12);
}

TEST(Percentile, NaNPropagatesAndBadArgumentsAreErrors) {
  ASSERT_OK_AND_ASSIGN(double with_nan, Percentile({1, kNan, 3}, 50));
  EXPECT_TRUE(std::isnan(with_nan));
  EXPECT_THAT(Percentile({}, 50).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("no values")));
  EXPECT_THAT(Percentile({1, 2}, 101).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("expected [0,100]")));
}

}  // namespace
}  // namespace colon3r::metrics
