#include "colon3r/mapping/robust_sim3.hpp"

#include <cmath>
#include <string>

namespace colon3r::mapping {
namespace {

// SplitMix64 (Steele et al. 2014): the same sequence on every standard library, unlike
// std::uniform_int_distribution.
class SplitMix64 {
 public:
  explicit SplitMix64(uint64_t seed) : state_(seed) {}
  uint64_t Next() {
    uint64_t z = (state_ += 0x9e3779b97f4a7c15ull);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    return z ^ (z >> 31);
  }
  // Uniform in [0, n) up to a bias of n / 2^64.
  size_t Below(size_t n) { return static_cast<size_t>(Next() % n); }

 private:
  uint64_t state_;
};

std::vector<int> Inliers(const geometry::Sim3& sim, const Eigen::Matrix3Xd& src,
                         const Eigen::Matrix3Xd& dst, const std::vector<int>& candidates,
                         double threshold) {
  const double limit = threshold * threshold;
  std::vector<int> inliers;
  for (int i : candidates) {
    if ((sim.Apply(Eigen::Vector3d(src.col(i))) - dst.col(i)).squaredNorm() < limit) {
      inliers.push_back(i);
    }
  }
  return inliers;
}

Result<geometry::Sim3> Fit(const Eigen::Matrix3Xd& src, const Eigen::Matrix3Xd& dst,
                           const std::vector<int>& columns) {
  Eigen::Matrix3Xd a(3, columns.size()), b(3, columns.size());
  for (size_t k = 0; k < columns.size(); ++k) {
    a.col(static_cast<Eigen::Index>(k)) = src.col(columns[k]);
    b.col(static_cast<Eigen::Index>(k)) = dst.col(columns[k]);
  }
  return geometry::Umeyama(a, b, /*with_scale=*/true);
}

// The RMS distance of the finite destination points to their centroid.
double Spread(const Eigen::Matrix3Xd& dst, const std::vector<int>& finite) {
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
  for (int i : finite) centroid += dst.col(i);
  centroid /= static_cast<double>(finite.size());
  double sum = 0;
  for (int i : finite) sum += (dst.col(i) - centroid).squaredNorm();
  return std::sqrt(sum / static_cast<double>(finite.size()));
}

struct Hypothesis {
  geometry::Sim3 sim;
  std::vector<int> inliers;  // empty when no sample gave a hypothesis
};

Hypothesis BestSample(const Eigen::Matrix3Xd& src, const Eigen::Matrix3Xd& dst,
                      const std::vector<int>& finite, double threshold,
                      const RobustSim3Options& options) {
  SplitMix64 rng(options.seed);
  Hypothesis best;
  const size_t n = finite.size();
  for (int it = 0; it < options.iterations; ++it) {
    const size_t a = rng.Below(n);
    size_t b = rng.Below(n - 1);
    b += b >= a ? 1 : 0;
    size_t c = rng.Below(n - 2);
    for (size_t taken : {std::min(a, b), std::max(a, b)}) c += c >= taken ? 1 : 0;
    auto sim = Fit(src, dst, {finite[a], finite[b], finite[c]});
    if (!sim.ok()) continue;  // collinear or coincident sample
    std::vector<int> inliers = Inliers(*sim, src, dst, finite, threshold);
    if (inliers.size() > best.inliers.size()) best = {*sim, std::move(inliers)};
  }
  return best;
}

}  // namespace

Status RobustSim3Options::Validate() const {
  if (iterations < 1) {
    return InvalidArgumentError("RobustSim3Options.iterations = " + std::to_string(iterations) +
                                ": must be >= 1");
  }
  if (!(inlier_fraction > 0) || !std::isfinite(inlier_fraction)) {
    return InvalidArgumentError("RobustSim3Options.inlier_fraction = " +
                                std::to_string(inlier_fraction) + ": must be finite and > 0");
  }
  return OkStatus();
}

Result<RobustSim3> EstimateRobustSim3(const Eigen::Matrix3Xd& src, const Eigen::Matrix3Xd& dst,
                                      const RobustSim3Options& options) {
  RETURN_IF_ERROR(options.Validate());
  if (src.cols() != dst.cols() || src.cols() < 3) {
    return InvalidArgumentError("EstimateRobustSim3: " + std::to_string(src.cols()) +
                                " source and " + std::to_string(dst.cols()) +
                                " destination points, expected the same number >= 3");
  }
  std::vector<int> finite;
  for (Eigen::Index i = 0; i < src.cols(); ++i) {
    if (src.col(i).allFinite() && dst.col(i).allFinite()) finite.push_back(static_cast<int>(i));
  }
  if (finite.size() < 3) {
    return InvalidArgumentError("EstimateRobustSim3: " + std::to_string(finite.size()) +
                                " finite correspondences, expected >= 3");
  }
  RobustSim3 out;
  out.threshold = options.inlier_fraction * Spread(dst, finite);
  Hypothesis best = BestSample(src, dst, finite, out.threshold, options);
  out.dst_from_src = best.sim;
  std::vector<int> inliers = std::move(best.inliers);
  // Two refits: the second selection admits inliers the minimal sample's noise left out.
  for (int round = 0; round < 2 && inliers.size() >= 3; ++round) {
    auto refit = Fit(src, dst, inliers);
    if (!refit.ok()) break;
    out.dst_from_src = *refit;
    inliers = Inliers(out.dst_from_src, src, dst, finite, out.threshold);
  }
  if (inliers.size() < 3) {
    return FailedPreconditionError("EstimateRobustSim3: no hypothesis of " +
                                   std::to_string(options.iterations) + " samples has 3 inliers " +
                                   "within " + std::to_string(out.threshold) +
                                   " (degenerate or inconsistent correspondences)");
  }
  double sum = 0;
  for (int i : inliers) {
    sum += (out.dst_from_src.Apply(Eigen::Vector3d(src.col(i))) - dst.col(i)).squaredNorm();
  }
  out.rms_residual = std::sqrt(sum / static_cast<double>(inliers.size()));
  out.inliers = std::move(inliers);
  return out;
}

}  // namespace colon3r::mapping
