#include "colon3r/training/schedules.hpp"

#include <gtest/gtest.h>

#include <cmath>

namespace colon3r::training {
namespace {

constexpr double kPeak = 2e-5;

TEST(LearningRate, WarmsUpLinearlyToThePeak) {
  // METHOD.md §3: 100 warm-up updates of 6000.
  EXPECT_DOUBLE_EQ(LearningRate(1, 6000, kPeak, 100), kPeak / 100);
  EXPECT_DOUBLE_EQ(LearningRate(50, 6000, kPeak, 100), kPeak / 2);
  EXPECT_DOUBLE_EQ(LearningRate(100, 6000, kPeak, 100), kPeak);
  for (int64_t k = 1; k < 100; ++k) {
    EXPECT_LT(LearningRate(k, 6000, kPeak, 100), LearningRate(k + 1, 6000, kPeak, 100)) << k;
  }
}

TEST(LearningRate, CosineDecayIsHalfAtTheMiddleAndZeroAtTheEnd) {
  // total - warmup = 5900; the middle of the decay is update 100 + 2950.
  EXPECT_NEAR(LearningRate(3050, 6000, kPeak, 100), kPeak / 2, 1e-15 * kPeak);
  EXPECT_NEAR(LearningRate(6000, 6000, kPeak, 100), 0.0, 1e-15 * kPeak);
  EXPECT_LT(LearningRate(101, 6000, kPeak, 100), kPeak);
  EXPECT_GT(LearningRate(101, 6000, kPeak, 100), 0.9999 * kPeak);
  // Exact value a quarter of the way: 0.5 (1 + cos(pi / 4)).
  EXPECT_NEAR(LearningRate(100 + 1475, 6000, kPeak, 100),
              kPeak * 0.5 * (1 + std::cos(3.14159265358979323846 / 4)), 1e-15 * kPeak);
}

TEST(LearningRate, StrictlyDecreasesAfterWarmUp) {
  for (int64_t k = 100; k < 6000; ++k) {
    ASSERT_GT(LearningRate(k, 6000, kPeak, 100), LearningRate(k + 1, 6000, kPeak, 100)) << k;
  }
}

TEST(LearningRate, NoWarmUpStartsTheDecayAtTheFirstUpdate) {
  EXPECT_DOUBLE_EQ(LearningRate(1, 4, 1.0, 0), 0.5 * (1 + std::cos(3.14159265358979323846 / 4)));
  EXPECT_NEAR(LearningRate(2, 4, 1.0, 0), 0.5, 1e-15);
  EXPECT_NEAR(LearningRate(4, 4, 1.0, 0), 0.0, 1e-15);
}

TEST(LearningRate, WarmUpLongerThanTrainingIsPureWarmUp) {
  EXPECT_DOUBLE_EQ(LearningRate(10, 10, 1.0, 20), 0.5);
  EXPECT_DOUBLE_EQ(LearningRate(10, 10, 1.0, 10), 1.0);  // peak reached at the last update
  EXPECT_DOUBLE_EQ(LearningRate(3, 10, 1.0, 10), 0.3);
}

TEST(LearningRateDeathTest, RefusesUpdatesOutsideOneToTotal) {
  EXPECT_DEATH((void)LearningRate(0, 10, 1.0, 2), "update: expected in \\[1, 10\\], got 0");
  EXPECT_DEATH((void)LearningRate(11, 10, 1.0, 2), "update: expected in \\[1, 10\\], got 11");
  EXPECT_DEATH((void)LearningRate(1, 10, 1.0, -1), "warmup_updates");
}

TEST(LambdaT, RampsLinearlyFromStartToEndOverTheHold) {
  // METHOD.md §3: 0.025 -> 0.5 over K_h = 500 updates, then 0.5.
  EXPECT_DOUBLE_EQ(LambdaT(1, 500, 0.025, 0.5), 0.025);
  EXPECT_DOUBLE_EQ(LambdaT(500, 500, 0.025, 0.5), 0.5);
  EXPECT_DOUBLE_EQ(LambdaT(501, 500, 0.025, 0.5), 0.5);
  EXPECT_DOUBLE_EQ(LambdaT(6000, 500, 0.025, 0.5), 0.5);
  // Linear: equal steps, and the value at the midpoint of [1, 500].
  const double step = (0.5 - 0.025) / 499;
  for (int64_t k = 1; k < 500; ++k) {
    EXPECT_NEAR(LambdaT(k + 1, 500, 0.025, 0.5) - LambdaT(k, 500, 0.025, 0.5), step, 1e-15) << k;
  }
  EXPECT_NEAR(LambdaT(250, 500, 0.025, 0.5), 0.025 + step * 249, 1e-15);
  EXPECT_DOUBLE_EQ(LambdaT(3, 5, 0.0, 1.0), 0.5);
}

TEST(LambdaT, HoldOfZeroOrOneGivesTheEndValue) {
  EXPECT_DOUBLE_EQ(LambdaT(1, 0, 0.025, 0.5), 0.5);
  EXPECT_DOUBLE_EQ(LambdaT(1, 1, 0.025, 0.5), 0.5);
  EXPECT_DOUBLE_EQ(LambdaT(7, 1, 0.025, 0.5), 0.5);
  EXPECT_DOUBLE_EQ(LambdaT(1, 2, 0.025, 0.5), 0.025);
  EXPECT_DOUBLE_EQ(LambdaT(2, 2, 0.025, 0.5), 0.5);
}

TEST(LambdaTDeathTest, RefusesUpdateZero) {
  EXPECT_DEATH((void)LambdaT(0, 500, 0.025, 0.5), "update: expected >= 1, got 0");
}

}  // namespace
}  // namespace colon3r::training
