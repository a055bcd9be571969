// A similarity between two point sets robust to gross outliers: RANSAC over minimal 3-point
// samples (Fischler & Bolles 1981) with Umeyama (1991) as the minimal and the refit solver. The
// map chains windows with it (global_map.hpp): the correspondences are the same pixel of a frame
// two windows share, and some of them are wrong (occlusion edges, specular highlights).
#pragma once

#include <cstdint>
#include <vector>

#include <Eigen/Core>

#include "colon3r/core/status.hpp"
#include "colon3r/geometry/se3.hpp"

namespace colon3r::mapping {

struct RobustSim3Options {
  int iterations = 128;  // RANSAC samples (>= 1)
  // Inlier threshold as a fraction of the destination points' RMS distance to their centroid:
  // scale-free, so windows of any (predicted) scale use the same setting. > 0.
  double inlier_fraction = 0.05;
  uint64_t seed = 0;  // sampling; the same seed and input give the same result

  // InvalidArgument naming the field.
  Status Validate() const;
};

struct RobustSim3 {
  geometry::Sim3 dst_from_src;  // dst ~= s R src + t
  std::vector<int> inliers;     // column indices, ascending
  double threshold = 0;         // inlier distance (destination units)
  double rms_residual = 0;      // RMS of || dst - sim(src) || over the inliers
};

// dst ~= s R src + t for corresponding columns of `src` and `dst` [3,N]. The best 3-point
// hypothesis (most inliers; the first on ties) is refit by Umeyama on its inliers, the inliers
// are selected again with the refit and it is refit once more. Non-finite columns never count
// as inliers. InvalidArgument for different sizes, fewer than 3 columns or invalid options;
// FailedPrecondition when no sample gives a hypothesis with 3 inliers (degenerate points).
Result<RobustSim3> EstimateRobustSim3(const Eigen::Matrix3Xd& src, const Eigen::Matrix3Xd& dst,
                                      const RobustSim3Options& options);

}  // namespace colon3r::mapping
