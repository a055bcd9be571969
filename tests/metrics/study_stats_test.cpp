// Specification of the seed-study statistics (colon3r/metrics/study_stats.hpp).
#include "colon3r/metrics/study_stats.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "colon3r/testing/status_matchers.hpp"

namespace colon3r::metrics {
namespace {

using ::testing::HasSubstr;

TEST(StudyStats, SeedSummaryIsTheStudentTIntervalOfTheMean) {
  const SeedSummary s = SummarizeSeeds({1, 2, 3, 4, 5, NAN});
  EXPECT_EQ(s.n, 5);
  EXPECT_DOUBLE_EQ(s.mean, 3);
  EXPECT_NEAR(s.std, 1.5811388, 1e-6);
  EXPECT_NEAR(s.ci95, 2.7764 * 1.5811388 / std::sqrt(5.0), 1e-4);
  const SeedSummary one = SummarizeSeeds({0.3});
  EXPECT_EQ(one.n, 1);
  EXPECT_TRUE(std::isnan(one.ci95));
  EXPECT_TRUE(std::isnan(SummarizeSeeds({}).mean));
}

TEST(StudyStats, StudentQuantilesMatchTheTablesBeyondThirtyDegrees) {
  EXPECT_NEAR(StudentT975(1), 12.706, 1e-3);
  EXPECT_NEAR(StudentT975(40), 2.0211, 2e-4);
  EXPECT_NEAR(StudentT975(120), 1.9799, 2e-4);
  EXPECT_NEAR(StudentT975(1000000), 1.95996, 1e-4);
}

TEST(StudyStats, AConstantPairedDifferenceHasADegenerateIntervalAndCountsEverySeed) {
  const std::vector<std::vector<double>> base = {{0.30, 0.40, 0.50}, {0.20, 0.35}};
  std::vector<std::vector<double>> mode = base;
  for (auto& seed : mode) {
    for (double& v : seed) v -= 0.01;
  }
  ASSERT_OK_AND_ASSIGN(const PairedComparison p, ComparePaired(mode, base));
  EXPECT_NEAR(p.diff, -0.01, 1e-12);
  EXPECT_NEAR(p.ci95_lo, -0.01, 1e-12);
  EXPECT_NEAR(p.ci95_hi, -0.01, 1e-12);
  EXPECT_EQ(p.seeds, 2);
  EXPECT_EQ(p.windows, 5);
  EXPECT_EQ(p.seeds_better, 2);
  // Higher is better (delta_1): the same numbers count as worse.
  ASSERT_OK_AND_ASSIGN(const PairedComparison q,
                       ComparePaired(mode, base, {.lower_is_better = false}));
  EXPECT_EQ(q.seeds_better, 0);
}

TEST(StudyStats, TheBootstrapIntervalCoversTheMeanAndNarrowsWithMoreWindows) {
  // Differences -0.01 +- 0.02 (deterministic pseudo-noise), 5 seeds.
  auto make = [](int windows) {
    std::vector<std::vector<double>> mode(5), base(5);
    uint64_t x = 12345;
    for (int s = 0; s < 5; ++s) {
      for (int w = 0; w < windows; ++w) {
        x = x * 6364136223846793005ULL + 1442695040888963407ULL;
        const double u = static_cast<double>(x >> 11) / 9007199254740992.0;  // [0, 1)
        base[s].push_back(0.3);
        mode[s].push_back(0.3 - 0.01 + 0.04 * (u - 0.5));
      }
    }
    return std::make_pair(mode, base);
  };
  const auto [m10, b10] = make(10);
  const auto [m200, b200] = make(200);
  ASSERT_OK_AND_ASSIGN(const PairedComparison few, ComparePaired(m10, b10));
  ASSERT_OK_AND_ASSIGN(const PairedComparison many, ComparePaired(m200, b200));
  EXPECT_LT(few.ci95_lo, few.diff);
  EXPECT_GT(few.ci95_hi, few.diff);
  EXPECT_LT(many.ci95_lo, -0.01);
  EXPECT_GT(many.ci95_hi, -0.01);
  EXPECT_LT(many.ci95_hi - many.ci95_lo, few.ci95_hi - few.ci95_lo);
  EXPECT_LT(many.ci95_hi, 0) << "200 windows per seed resolve a 0.01 gain under 0.02 noise";
  // Reproducible: the bootstrap has its own fixed generator.
  ASSERT_OK_AND_ASSIGN(const PairedComparison again, ComparePaired(m10, b10));
  EXPECT_EQ(again.ci95_lo, few.ci95_lo);
  EXPECT_EQ(again.ci95_hi, few.ci95_hi);
}

TEST(StudyStats, MismatchedArmsAreRefusedNamingTheSeed) {
  EXPECT_THAT(ComparePaired({{1, 2}}, {{1, 2}, {3}}).status().message(), HasSubstr("1 seeds"));
  EXPECT_THAT(ComparePaired({{1, 2}, {1}}, {{1, 2}, {3, 4}}).status().message(),
              HasSubstr("seed 1 has 1 windows"));
  EXPECT_THAT(ComparePaired({{NAN}}, {{1}}).status().message(), HasSubstr("no window"));
  EXPECT_FALSE(ComparePaired({}, {}).ok());
}

}  // namespace
}  // namespace colon3r::metrics
