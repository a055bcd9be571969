#include "colon3r/metrics/study_stats.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

namespace colon3r::metrics {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// splitmix64: a small, well-mixed generator whose sequence is the same on every platform (the
// standard library's distributions are not specified bit for bit).
struct SplitMix64 {
  uint64_t state;
  uint64_t Next() {
    uint64_t z = (state += 0x9e3779b97f4a7c15ULL);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    return z ^ (z >> 31);
  }
  size_t Below(size_t n) { return static_cast<size_t>(Next() % n); }
};

double Percentile(std::vector<double> v, double q) {  // numpy's linear rule, v non-empty
  std::sort(v.begin(), v.end());
  const double pos = q / 100.0 * static_cast<double>(v.size() - 1);
  const size_t lo = static_cast<size_t>(std::floor(pos));
  const size_t hi = std::min(lo + 1, v.size() - 1);
  return v[lo] + (pos - static_cast<double>(lo)) * (v[hi] - v[lo]);
}

double Mean(const std::vector<double>& v) {
  double s = 0;
  for (double x : v) s += x;
  return s / static_cast<double>(v.size());
}

}  // namespace

double StudentT975(int64_t dof) {
  static const double kTable[] = {12.7062, 4.3027, 3.1824, 2.7764, 2.5706, 2.4469, 2.3646, 2.3060,
                                  2.2622,  2.2281, 2.2010, 2.1788, 2.1604, 2.1448, 2.1314, 2.1199,
                                  2.1098,  2.1009, 2.0930, 2.0860, 2.0796, 2.0739, 2.0687, 2.0639,
                                  2.0595,  2.0555, 2.0518, 2.0484, 2.0452, 2.0423};
  if (dof < 1) return kNaN;
  if (dof <= 30) return kTable[dof - 1];
  const double z = 1.959964, n = static_cast<double>(dof);
  const double z3 = z * z * z, z5 = z3 * z * z;
  return z + (z3 + z) / (4 * n) + (5 * z5 + 16 * z3 + 3 * z) / (96 * n * n);
}

SeedSummary SummarizeSeeds(const std::vector<double>& per_seed) {
  std::vector<double> v;
  for (double x : per_seed) {
    if (std::isfinite(x)) v.push_back(x);
  }
  SeedSummary s;
  s.n = static_cast<int64_t>(v.size());
  s.mean = v.empty() ? kNaN : Mean(v);
  s.std = s.ci95 = kNaN;
  if (v.size() >= 2) {
    double ss = 0;
    for (double x : v) ss += (x - s.mean) * (x - s.mean);
    s.std = std::sqrt(ss / static_cast<double>(v.size() - 1));
    s.ci95 = StudentT975(s.n - 1) * s.std / std::sqrt(static_cast<double>(v.size()));
  }
  return s;
}

Result<PairedComparison> ComparePaired(const std::vector<std::vector<double>>& mode,
                                       const std::vector<std::vector<double>>& baseline,
                                       const PairedOptions& options) {
  if (mode.size() != baseline.size()) {
    return InvalidArgumentError("paired comparison: " + std::to_string(mode.size()) +
                                " seeds against " + std::to_string(baseline.size()) +
                                " of the baseline");
  }
  if (mode.empty()) return InvalidArgumentError("paired comparison: no seed");
  if (options.resamples < 1) {
    return InvalidArgumentError("PairedOptions.resamples = " + std::to_string(options.resamples) +
                                ": must be >= 1");
  }
  std::vector<std::vector<double>> diffs(mode.size());
  PairedComparison p;
  p.seeds = static_cast<int64_t>(mode.size());
  const double sign = options.lower_is_better ? -1.0 : 1.0;  // > 0 = better
  std::vector<double> seed_means;
  for (size_t s = 0; s < mode.size(); ++s) {
    if (mode[s].size() != baseline[s].size()) {
      return InvalidArgumentError("paired comparison: seed " + std::to_string(s) + " has " +
                                  std::to_string(mode[s].size()) + " windows against " +
                                  std::to_string(baseline[s].size()) + " of the baseline");
    }
    for (size_t w = 0; w < mode[s].size(); ++w) {
      const double d = mode[s][w] - baseline[s][w];
      if (std::isfinite(d)) diffs[s].push_back(d);
    }
    if (diffs[s].empty()) {
      return InvalidArgumentError("paired comparison: seed " + std::to_string(s) +
                                  " has no window with finite values on both sides");
    }
    p.windows += static_cast<int64_t>(diffs[s].size());
    seed_means.push_back(Mean(diffs[s]));
    if (sign * seed_means.back() > 0) ++p.seeds_better;
  }
  p.diff = Mean(seed_means);
  SplitMix64 rng{options.seed};
  std::vector<double> stats;
  stats.reserve(static_cast<size_t>(options.resamples));
  for (int r = 0; r < options.resamples; ++r) {
    double total = 0;
    for (size_t i = 0; i < diffs.size(); ++i) {
      const std::vector<double>& d = diffs[rng.Below(diffs.size())];
      double sum = 0;
      for (size_t j = 0; j < d.size(); ++j) sum += d[rng.Below(d.size())];
      total += sum / static_cast<double>(d.size());
    }
    stats.push_back(total / static_cast<double>(diffs.size()));
  }
  p.ci95_lo = Percentile(stats, 2.5);
  p.ci95_hi = Percentile(stats, 97.5);
  return p;
}

}  // namespace colon3r::metrics
