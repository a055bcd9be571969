#include "colon3r/mapping/voxel_fusion.hpp"

#include <ATen/ATen.h>

#include <algorithm>
#include <cmath>
#include <limits>

#include "colon3r/core/check.hpp"
#include "colon3r/core/logging.hpp"

namespace colon3r::mapping {
namespace {

constexpr int kIndexBits = 21;
constexpr int64_t kIndexOffset = int64_t{1} << (kIndexBits - 1);
constexpr int64_t kIndexMask = (int64_t{1} << kIndexBits) - 1;

int64_t Pack(int64_t ix, int64_t iy, int64_t iz) {
  return (ix + kIndexOffset) | ((iy + kIndexOffset) << kIndexBits) |
         ((iz + kIndexOffset) << (2 * kIndexBits));
}

int64_t Unpack(int64_t key, int axis) {
  return ((key >> (axis * kIndexBits)) & kIndexMask) - kIndexOffset;
}

// floor(i / 2) for negative i too: the parent cell of a cell.
int64_t Parent(int64_t i) { return i >= 0 ? i / 2 : -((1 - i) / 2); }

// The key of the voxel holding p, or -1 when p is outside the grid's index range.
int64_t KeyOf(const double* p, double edge) {
  int64_t index[3];
  for (int k = 0; k < 3; ++k) {
    const double cell = std::floor(p[k] / edge);
    if (!(std::abs(cell) < static_cast<double>(kIndexOffset))) return -1;
    index[k] = static_cast<int64_t>(cell);
  }
  return Pack(index[0], index[1], index[2]);
}

}  // namespace

VoxelGrid::VoxelGrid(double voxel_cm, int64_t max_points)
    : voxel_cm_(voxel_cm), max_points_(max_points) {
  COLON3R_CHECK(voxel_cm > 0 && std::isfinite(voxel_cm)) << "voxel_cm = " << voxel_cm;
  COLON3R_CHECK(max_points >= 1) << "max_points = " << max_points;
}

int64_t VoxelGrid::Insert(const at::Tensor& points, const at::Tensor& colors,
                          const at::Tensor& weights) {
  const at::Tensor p = points.detach().to(at::kCPU, at::kDouble).reshape({-1, 3}).contiguous();
  const at::Tensor c = colors.detach().to(at::kCPU, at::kByte).reshape({-1, 3}).contiguous();
  const at::Tensor w = weights.detach().to(at::kCPU, at::kDouble).reshape({-1}).contiguous();
  COLON3R_CHECK(c.size(0) == p.size(0) && w.size(0) == p.size(0))
      << p.size(0) << " points, " << c.size(0) << " colours, " << w.size(0) << " weights";
  const double* pp = p.data_ptr<double>();
  const uint8_t* cp = c.data_ptr<uint8_t>();
  const double* wp = w.data_ptr<double>();
  int64_t fused = 0;
  for (int64_t n = 0; n < p.size(0); ++n) {
    const double* x = pp + 3 * n;
    const double weight = wp[n];
    if (!(weight > 0) || !std::isfinite(weight) || !std::isfinite(x[0]) || !std::isfinite(x[1]) ||
        !std::isfinite(x[2])) {
      continue;
    }
    int64_t key = KeyOf(x, voxel_cm_);
    if (key < 0) continue;
    auto it = index_.find(key);
    if (it == index_.end() && size() >= max_points_) {
      while (size() >= max_points_) Coarsen();
      key = KeyOf(x, voxel_cm_);
      it = index_.find(key);
    }
    if (it == index_.end()) {
      it = index_.emplace(key, size()).first;
      voxels_.push_back({key, 0, 0, 0, 0, 0, 0, 0});
    }
    Voxel& v = voxels_[static_cast<size_t>(it->second)];
    v.wx += weight * x[0], v.wy += weight * x[1], v.wz += weight * x[2];
    v.wr += weight * cp[3 * n], v.wg += weight * cp[3 * n + 1], v.wb += weight * cp[3 * n + 2];
    v.w += weight;
    ++fused;
  }
  return fused;
}

void VoxelGrid::Coarsen() {
  std::vector<Voxel> merged;
  std::unordered_map<int64_t, int64_t> index;
  merged.reserve(voxels_.size() / 2 + 1);
  for (const Voxel& v : voxels_) {
    const int64_t key =
        Pack(Parent(Unpack(v.key, 0)), Parent(Unpack(v.key, 1)), Parent(Unpack(v.key, 2)));
    auto [it, inserted] = index.emplace(key, static_cast<int64_t>(merged.size()));
    if (inserted) {
      merged.push_back(v);
      merged.back().key = key;
      continue;
    }
    Voxel& m = merged[static_cast<size_t>(it->second)];
    m.wx += v.wx, m.wy += v.wy, m.wz += v.wz, m.wr += v.wr, m.wg += v.wg, m.wb += v.wb;
    m.w += v.w;
  }
  GetLogger("mapping")->info(
      "map fusion: {} voxels reached max_points={}: voxel edge {} -> {} cm, "
      "{} voxels",
      voxels_.size(), max_points_, voxel_cm_, 2 * voxel_cm_, merged.size());
  voxels_ = std::move(merged);
  index_ = std::move(index);
  voxel_cm_ *= 2;
  ++coarsenings_;
}

FusedCloud VoxelGrid::Cloud() const {
  const int64_t n = size();
  FusedCloud cloud;
  cloud.points = at::empty({n, 3}, at::kFloat);
  cloud.colors = at::empty({n, 3}, at::kByte);
  cloud.confidence = at::empty({n}, at::kFloat);
  float* pp = cloud.points.data_ptr<float>();
  uint8_t* cp = cloud.colors.data_ptr<uint8_t>();
  float* wp = cloud.confidence.data_ptr<float>();
  for (int64_t i = 0; i < n; ++i) {
    const Voxel& v = voxels_[static_cast<size_t>(i)];
    const double mean[6] = {v.wx / v.w, v.wy / v.w, v.wz / v.w, v.wr / v.w, v.wg / v.w, v.wb / v.w};
    for (int k = 0; k < 3; ++k) {
      pp[3 * i + k] = static_cast<float>(mean[k]);
      cp[3 * i + k] =
          static_cast<uint8_t>(std::lround(std::min(255.0, std::max(0.0, mean[3 + k]))));
    }
    wp[i] = static_cast<float>(v.w);
  }
  return cloud;
}

std::pair<Eigen::Vector3d, Eigen::Vector3d> VoxelGrid::Bounds() const {
  if (voxels_.empty()) return {Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()};
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity());
  Eigen::Vector3d hi = -lo;
  for (const Voxel& v : voxels_) {
    // The float rounding of Cloud(), so that the bounds are those of the written points.
    const Eigen::Vector3d p(static_cast<float>(v.wx / v.w), static_cast<float>(v.wy / v.w),
                            static_cast<float>(v.wz / v.w));
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  return {lo, hi};
}

}  // namespace colon3r::mapping
