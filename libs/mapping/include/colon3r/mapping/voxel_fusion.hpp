// Confidence-weighted voxel fusion with a bounded footprint: the map's point cloud. Points fall
// into cubic voxels of edge `voxel_cm` (a hash grid aligned at the origin); a voxel keeps the
// sums of w * position, w * colour and w, so its point is the weighted mean of everything that
// fell into it. Fusing the same points twice therefore gives the same cloud as fusing them once
// (up to floating-point rounding of the sums; only the weights double). When a new voxel would
// make more than `max_points` voxels, the edge doubles and the voxels merge into the coarser grid
// (the old cells nest exactly in the new ones, so no sum is lost), until the bound holds again.
// Not thread-safe; a const VoxelGrid may be read from several threads.
#pragma once

#include <ATen/Tensor.h>
#include <Eigen/Core>

#include <cstdint>
#include <unordered_map>
#include <utility>
#include <vector>

#include "colon3r/mapping/global_map.hpp"

namespace colon3r::mapping {

class VoxelGrid {
 public:
  // COLON3R_CHECKs voxel_cm > 0 and max_points >= 1.
  VoxelGrid(double voxel_cm, int64_t max_points);

  // Adds points [N,3] (float32 or float64, cm), colours [N,3] uint8 RGB and weights [N]
  // (confidence, > 0; points with a non-finite coordinate or weight <= 0 are skipped). Points
  // too far for the grid's 21-bit voxel indices (|x| >= 2^20 voxels) are skipped as well.
  // Returns the number of points fused. COLON3R_CHECKs the shapes.
  int64_t Insert(const at::Tensor& points, const at::Tensor& colors, const at::Tensor& weights);

  // One point per occupied voxel, in the order the voxels were first occupied.
  FusedCloud Cloud() const;

  // The axis-aligned bounds of Cloud()'s points (cm); zero vectors when empty. O(size()).
  std::pair<Eigen::Vector3d, Eigen::Vector3d> Bounds() const;

  int64_t size() const { return static_cast<int64_t>(voxels_.size()); }
  double voxel_cm() const { return voxel_cm_; }
  int64_t max_points() const { return max_points_; }
  int coarsenings() const { return coarsenings_; }  // times the edge doubled

 private:
  struct Voxel {
    int64_t key;
    double wx, wy, wz, wr, wg, wb, w;
  };
  void Coarsen();

  double voxel_cm_;
  int64_t max_points_;
  int coarsenings_ = 0;
  std::vector<Voxel> voxels_;
  std::unordered_map<int64_t, int64_t> index_;  // voxel key -> position in voxels_
};

}  // namespace colon3r::mapping
