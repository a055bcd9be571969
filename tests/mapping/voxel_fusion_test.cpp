#include "colon3r/mapping/voxel_fusion.hpp"

#include <gtest/gtest.h>

#include <ATen/ATen.h>

#include <limits>

namespace colon3r::mapping {
namespace {

struct Points {
  at::Tensor xyz, rgb, w;
};

Points RandomPoints(int64_t n, uint64_t seed, double box_cm) {
  at::Generator gen = at::detail::createCPUGenerator(seed);
  Points p;
  p.xyz = at::rand({n, 3}, gen, at::kDouble) * box_cm;
  p.rgb = at::randint(0, 256, {n, 3}, gen, at::kLong).to(at::kByte);
  p.w = 1.0 + at::rand({n}, gen, at::kDouble) * 4.0;
  return p;
}

TEST(VoxelGrid, AVoxelHoldsTheConfidenceWeightedMean) {
  VoxelGrid grid(1.0, 100);
  const at::Tensor xyz =
      at::tensor({0.1, 0.2, 0.3, 0.5, 0.6, 0.7, 2.5, 0.5, 0.5}, at::kDouble).view({3, 3});
  const at::Tensor rgb = at::tensor({0, 0, 0, 200, 100, 40, 9, 9, 9}, at::kByte).view({3, 3});
  const at::Tensor w = at::tensor({1.0, 3.0, 2.0}, at::kDouble);
  EXPECT_EQ(grid.Insert(xyz, rgb, w), 3);
  const FusedCloud c = grid.Cloud();
  ASSERT_EQ(c.points.size(0), 2);
  EXPECT_NEAR(c.points[0][0].item<float>(), (0.1 + 3 * 0.5) / 4, 1e-7);
  EXPECT_NEAR(c.points[0][2].item<float>(), (0.3 + 3 * 0.7) / 4, 1e-7);
  EXPECT_EQ(c.colors[0][0].item<uint8_t>(), 150);  // 3 * 200 / 4
  EXPECT_EQ(c.colors[0][1].item<uint8_t>(), 75);
  EXPECT_EQ(c.colors[0][2].item<uint8_t>(), 30);
  EXPECT_FLOAT_EQ(c.confidence[0].item<float>(), 4.0f);
  EXPECT_FLOAT_EQ(c.points[1][0].item<float>(), 2.5f);
  const auto [lo, hi] = grid.Bounds();
  EXPECT_FLOAT_EQ(static_cast<float>(hi.x()), 2.5f);
  EXPECT_FLOAT_EQ(static_cast<float>(lo.y()), c.points[0][1].item<float>());
}

TEST(VoxelGrid, FusingTheSamePointsTwiceEqualsFusingThemOnce) {
  const Points p = RandomPoints(20000, 3, 5.0);
  VoxelGrid once(0.2, 1000000), twice(0.2, 1000000);
  once.Insert(p.xyz, p.rgb, p.w);
  twice.Insert(p.xyz, p.rgb, p.w);
  twice.Insert(p.xyz, p.rgb, p.w);
  const FusedCloud a = once.Cloud(), b = twice.Cloud();
  ASSERT_EQ(a.points.size(0), b.points.size(0));
  EXPECT_TRUE(at::allclose(a.points, b.points, /*rtol=*/1e-6, /*atol=*/1e-6));
  EXPECT_TRUE(at::equal(a.colors, b.colors));
  EXPECT_TRUE(at::allclose(2 * a.confidence, b.confidence, 1e-6));
}

TEST(VoxelGrid, SkipsNonFiniteAndNonPositiveWeights) {
  VoxelGrid grid(0.5, 100);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const at::Tensor xyz =
      at::tensor({nan, 0.0, 0.0, 1.0, 1.0, 1.0, 2.0, 2.0, 2.0}, at::kDouble).view({3, 3});
  const at::Tensor rgb = at::zeros({3, 3}, at::kByte);
  EXPECT_EQ(grid.Insert(xyz, rgb, at::tensor({1.0, 0.0, 1.0}, at::kDouble)), 1);
  EXPECT_EQ(grid.size(), 1);
}

TEST(VoxelGrid, TheBoundHoldsByDoublingTheEdgeWithoutLosingWeight) {
  const Points p = RandomPoints(50000, 5, 10.0);
  VoxelGrid grid(0.05, 500);
  EXPECT_EQ(grid.Insert(p.xyz, p.rgb, p.w), 50000);
  EXPECT_LE(grid.size(), 500);
  EXPECT_GE(grid.coarsenings(), 1);
  EXPECT_DOUBLE_EQ(grid.voxel_cm(), 0.05 * (1 << grid.coarsenings()));
  const FusedCloud c = grid.Cloud();
  EXPECT_NEAR(c.confidence.to(at::kDouble).sum().item<double>(), p.w.sum().item<double>(),
              1e-5 * p.w.sum().item<double>());
  // A grid that fits never coarsens.
  VoxelGrid roomy(0.05, 10000000);
  roomy.Insert(p.xyz, p.rgb, p.w);
  EXPECT_EQ(roomy.coarsenings(), 0);
  EXPECT_GT(roomy.size(), 500);
}

}  // namespace
}  // namespace colon3r::mapping
