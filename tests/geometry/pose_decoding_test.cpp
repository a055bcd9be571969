#include "colon3r/geometry/pose_encoding.hpp"
#include "colon3r/tensor/torch_compat.hpp"

#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include <cmath>

namespace colon3r::geometry {
namespace {

TEST(PoseDecoding, UnnormalisedQuaternionGivesTheSameProperRotation) {
  const double c = std::cos(M_PI / 4);
  const double s = std::sin(M_PI / 4);
  // 90 degrees about z, once unit and once scaled by 3.
  const at::Tensor q =
      at::tensor({0.0, 0.0, s, c, 0.0, 0.0, 3 * s, 3 * c}, at::kDouble).view({2, 4});
  const at::Tensor r = QuaternionToMatrix(q);
  const at::Tensor expected =
      at::tensor({0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0}, at::kDouble).view({3, 3});
  EXPECT_TRUE(at::allclose(r[0], expected, 0, 1e-15));
  EXPECT_TRUE(at::allclose(r[1], expected, 0, 1e-15));

  colon3r::ManualSeedCpu(1);
  const at::Tensor random = at::randn({5, 4}, at::kDouble) * 7;
  const at::Tensor rr = QuaternionToMatrix(random);
  const at::Tensor eye = at::eye(3, at::kDouble).expand({5, 3, 3});
  EXPECT_TRUE(at::allclose(at::matmul(rr, rr.transpose(-1, -2)), eye, 0, 1e-13));
  EXPECT_TRUE(at::allclose(at::det(rr), at::ones({5}, at::kDouble), 0, 1e-13));
}

TEST(PoseDecoding, DecodesExtrinsicsAndIntrinsicsFromFieldOfView) {
  // t = (1,2,3), identity rotation (w = 2, unnormalised), fov_h = 2 atan(0.5), fov_w = pi/2.
  const at::Tensor enc =
      at::tensor({1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 2.0, 2 * std::atan(0.5), M_PI / 2}, at::kDouble)
          .view({1, 1, 9});
  auto [extrinsics, intrinsics] = PoseEncodingToExtriIntri(enc, /*height=*/100, /*width=*/200);
  ASSERT_EQ(extrinsics.sizes(), (at::IntArrayRef{1, 1, 3, 4}));
  ASSERT_EQ(intrinsics.sizes(), (at::IntArrayRef{1, 1, 3, 3}));
  const at::Tensor expected_e =
      at::tensor({1.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 2.0, 0.0, 0.0, 1.0, 3.0}, at::kDouble)
          .view({3, 4});
  // fy = 50 / 0.5 = 100, fx = 100 / tan(pi/4) = 100, cx = 100, cy = 50.
  const at::Tensor expected_k =
      at::tensor({100.0, 0.0, 100.0, 0.0, 100.0, 50.0, 0.0, 0.0, 1.0}, at::kDouble).view({3, 3});
  EXPECT_TRUE(at::allclose(extrinsics[0][0], expected_e, 0, 1e-14));
  EXPECT_TRUE(at::allclose(intrinsics[0][0], expected_k, 0, 1e-12));
  EXPECT_EQ(intrinsics.scalar_type(), at::kDouble);
}

}  // namespace
}  // namespace colon3r::geometry
