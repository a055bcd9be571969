#include "colon3r/training/vggt_normalization.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <array>
#include <cmath>

#include "colon3r/testing/status_matchers.hpp"

namespace colon3r::training {
namespace {

using ::colon3r::testing::StatusIs;
using ::testing::AllOf;
using ::testing::HasSubstr;

constexpr int64_t kS = 3, kH = 5, kW = 7;

// Rotation by `angle` radians about the unit axis `axis` (Rodrigues), [3,3] float64.
at::Tensor Rotation(std::array<double, 3> axis, double angle) {
  const double n = std::sqrt(axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]);
  const at::Tensor k = at::tensor({axis[0] / n, axis[1] / n, axis[2] / n}, at::kDouble);
  at::Tensor kx = at::zeros({3, 3}, at::kDouble);
  kx[0][1] = -k[2];
  kx[0][2] = k[1];
  kx[1][0] = k[2];
  kx[1][2] = -k[0];
  kx[2][0] = -k[1];
  kx[2][1] = k[0];
  return at::eye(3, at::kDouble) + std::sin(angle) * kx +
         (1 - std::cos(angle)) * at::matmul(kx, kx);
}

// Three cameras (camera 0 not the identity) looking at points 2..6 units away, with a mask that
// drops the first row of every frame.
VggtBatch SyntheticBatch() {
  VggtBatch batch;
  batch.extrinsics = at::zeros({1, kS, 3, 4}, at::kDouble);
  const std::array<std::array<double, 3>, kS> axes = {{{0.2, 1, 0}, {1, 0.3, 0.1}, {0, 0.5, 1}}};
  const std::array<double, kS> angles = {0.3, -0.5, 0.8};
  for (int64_t i = 0; i < kS; ++i) {
    batch.extrinsics[0][i].narrow(1, 0, 3).copy_(Rotation(axes[i], angles[i]));
    batch.extrinsics[0][i][0][3] = 0.5 * static_cast<double>(i) - 0.2;
    batch.extrinsics[0][i][1][3] = 1.5 - 0.3 * static_cast<double>(i);
    batch.extrinsics[0][i][2][3] = 2.0 + 0.7 * static_cast<double>(i);
  }
  const at::Tensor grid = at::arange(kS * kH * kW * 3, at::kDouble).reshape({1, kS, kH, kW, 3});
  batch.world_points = at::sin(grid * 0.37) * 2.0 + at::tensor({0.0, 0.0, 4.0}, at::kDouble);
  batch.depths = batch.world_points.select(-1, 2).clone();
  batch.cam_points = batch.world_points * 0.5;
  batch.point_masks = at::ones({1, kS, kH, kW}, at::kByte);
  batch.point_masks.select(2, 0).fill_(0);
  batch.intrinsics = at::eye(3, at::kDouble).repeat({1, kS, 1, 1});
  return batch;
}

at::Tensor Homogeneous(const at::Tensor& e34) {
  at::Tensor bottom = at::zeros({e34.size(0), e34.size(1), 1, 4}, e34.options());
  bottom.select(-1, 3).fill_(1.0);
  return at::cat({e34, bottom}, -2);
}

TEST(NormalizeVggtBatch, MakesCameraZeroTheIdentityAndTheMeanPointDistanceOne) {
  const VggtBatch batch = SyntheticBatch();
  ASSERT_OK_AND_ASSIGN(VggtNormalizedBatch n, NormalizeVggtBatch(batch));
  ASSERT_EQ(n.scale.sizes(), at::IntArrayRef({1}));
  const double s = n.scale.item<double>();

  const at::Tensor eye34 = at::eye(4, at::kDouble).narrow(0, 0, 3);
  EXPECT_LT((n.batch.extrinsics[0][0] - eye34).abs().max().item<double>(), 1e-12);

  // Mean distance of the valid points in camera 0's frame: sum / (count + 1e-3) = 1, up to the
  // float32 rounding of count + 1e-3 (upstream adds 1e-3 to an integer tensor, which yields the
  // default dtype float32; ATen does the same).
  const at::Tensor mask = batch.point_masks != 0;
  const double count = static_cast<double>(mask.sum().item<int64_t>());
  const at::Tensor dist = n.batch.world_points.norm(2, -1);
  const double mean = (dist * mask).sum().item<double>() / (count + 1e-3);
  EXPECT_NEAR(mean, 1.0, 1e-7);
  EXPECT_NEAR(mean, static_cast<double>(static_cast<float>(count + 1e-3)) / (count + 1e-3), 1e-14);

  EXPECT_LT((n.batch.depths - batch.depths / s).abs().max().item<double>(), 1e-12);
  EXPECT_LT((n.batch.cam_points - batch.cam_points / s).abs().max().item<double>(), 1e-12);
  EXPECT_TRUE(n.batch.intrinsics.equal(batch.intrinsics));
}

// E_i' = E_i E_0^-1 with the translation scaled: every camera sees the normalised points where
// it saw the originals, divided by s.
TEST(NormalizeVggtBatch, PreservesCameraCoordinatesUpToTheScale) {
  const VggtBatch batch = SyntheticBatch();
  ASSERT_OK_AND_ASSIGN(VggtNormalizedBatch n, NormalizeVggtBatch(batch));
  const double s = n.scale.item<double>();
  const at::Tensor e = Homogeneous(batch.extrinsics);
  const at::Tensor e_n = Homogeneous(n.batch.extrinsics);
  for (int64_t i = 0; i < kS; ++i) {
    const at::Tensor x = batch.world_points[0][i].reshape({-1, 3});
    const at::Tensor x_n = n.batch.world_points[0][i].reshape({-1, 3});
    const at::Tensor cam = at::matmul(x, e[0][i].narrow(0, 0, 3).narrow(1, 0, 3).t()) +
                           e[0][i].narrow(0, 0, 3).select(1, 3);
    const at::Tensor cam_n = at::matmul(x_n, e_n[0][i].narrow(0, 0, 3).narrow(1, 0, 3).t()) +
                             e_n[0][i].narrow(0, 0, 3).select(1, 3);
    EXPECT_LT((cam_n - cam / s).abs().max().item<double>(), 1e-12) << "camera " << i;
  }
}

TEST(NormalizeVggtBatch, ShapeErrorsNameTheTensor) {
  VggtBatch batch = SyntheticBatch();
  batch.depths = batch.depths.unsqueeze(-1);
  EXPECT_THAT(NormalizeVggtBatch(batch).status(),
              StatusIs(StatusCode::kInvalidArgument,
                       AllOf(HasSubstr("batch.depths"), HasSubstr("[B,S,H,W]"))));
  batch = SyntheticBatch();
  batch.extrinsics = batch.extrinsics.narrow(-1, 0, 3);
  EXPECT_THAT(NormalizeVggtBatch(batch).status(),
              StatusIs(StatusCode::kInvalidArgument,
                       AllOf(HasSubstr("batch.extrinsics"), HasSubstr("[B,S,3,4]"))));
  batch = SyntheticBatch();
  batch.world_points = at::Tensor();
  EXPECT_THAT(NormalizeVggtBatch(batch).status(),
              StatusIs(StatusCode::kInvalidArgument,
                       AllOf(HasSubstr("batch.world_points"), HasSubstr("undefined"))));
}

}  // namespace
}  // namespace colon3r::training
