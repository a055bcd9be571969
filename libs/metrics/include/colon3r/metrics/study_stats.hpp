// The statistics of a seed study (`colon3r study`): a metric's spread over seeds, and a mode's
// paired difference against a baseline over the same seeds and the same evaluation windows. No
// LibTorch here.
//
//   SeedSummary s = SummarizeSeeds({0.31, 0.29, 0.33});     // mean, std, ci95 (Student t)
//   PairedComparison p = ComparePaired(colon3r, source_only, {.lower_is_better = true});
//   // p.diff < 0 and p.ci95 entirely below 0: Colon3R lowers AbsRel on these windows.
//
// Paired values are indexed [seed][window]: the same windows (same order) for both arms of each
// seed, as a study evaluates every mode of a seed on the same held-out set.
#pragma once

#include <cstdint>
#include <vector>

#include "colon3r/core/status.hpp"

namespace colon3r::metrics {

struct SeedSummary {
  int64_t n = 0;     // seeds with a finite value
  double mean = 0;   // NaN when n = 0
  double std = 0;    // sample standard deviation (n - 1); NaN when n < 2
  double ci95 = 0;   // half-width of the 95 % Student-t interval of the mean; NaN when n < 2
};

// Summary of one value per seed; non-finite values are left out (and not counted in n).
SeedSummary SummarizeSeeds(const std::vector<double>& per_seed);

// The 0.975 quantile of Student's t with `dof` >= 1 degrees of freedom (exact table to 30, then
// the Cornish-Fisher expansion; 1.96 in the limit).
double StudentT975(int64_t dof);

struct PairedOptions {
  bool lower_is_better = true;  // AbsRel, L2, RPE, CV: lower; delta_1: higher
  int resamples = 2000;         // bootstrap resamples
  uint64_t seed = 0x5eed;       // the bootstrap's own generator (results are reproducible)
};

struct PairedComparison {
  // Mean over seeds of the seed's mean paired difference (mode - baseline) over its windows.
  double diff = 0;
  // 2.5 / 97.5 percentiles of `diff` under a two-level bootstrap: seeds drawn with replacement,
  // then each drawn seed's windows drawn with replacement (the hierarchy of the data: windows of
  // one seed share a model, so they are not independent of each other).
  double ci95_lo = 0, ci95_hi = 0;
  int64_t seeds = 0;         // seeds compared
  int64_t windows = 0;       // window pairs, all seeds together
  int64_t seeds_better = 0;  // seeds whose mean difference is in the better direction
};

// InvalidArgument when the two arms have different numbers of seeds or, for a seed, of windows,
// when there is no seed, or when a seed has no finite pair. Pairs with a non-finite side are left
// out of their seed (they would poison every mean).
Result<PairedComparison> ComparePaired(const std::vector<std::vector<double>>& mode,
                                       const std::vector<std::vector<double>>& baseline,
                                       const PairedOptions& options = {});

}  // namespace colon3r::metrics
