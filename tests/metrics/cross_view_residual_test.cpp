#include "colon3r/metrics/cross_view_residual.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <vector>

#include "colon3r/testing/status_matchers.hpp"

namespace colon3r::metrics {
namespace {

using ::colon3r::testing::StatusIs;
using ::testing::HasSubstr;

constexpr int64_t kH = 6, kW = 8;
constexpr double kF = 6, kCx = 3.5, kCy = 2.5;
constexpr double kPlaneZ = 10;  // fronto-parallel plane z = 10 in the world (first camera) frame

at::Tensor Intrinsics(int64_t frames) {
  at::Tensor k = at::zeros({frames, 3, 3}, at::kDouble);
  k.select(1, 0).select(1, 0).fill_(kF);
  k.select(1, 1).select(1, 1).fill_(kF);
  k.select(1, 0).select(1, 2).fill_(kCx);
  k.select(1, 1).select(1, 2).fill_(kCy);
  k.select(1, 2).select(1, 2).fill_(1);
  return k;
}

// Three cameras with R = I translated in x, y (world-to-camera t; X_cam = X_world + t), so the
// plane has constant depth 10 in each view and bilinear sampling of depth is exact. Shifts between
// views are fx * dt / z = 0.12 .. 0.48 px, never an integer, so no u' lies exactly on the border.
const std::array<std::array<double, 2>, 3> kOffsets = {{{0, 0}, {0.5, 0.2}, {-0.3, 0.4}}};

at::Tensor PlaneExtrinsics() {
  at::Tensor e = at::zeros({3, 3, 4}, at::kDouble);
  for (int64_t s = 0; s < 3; ++s) {
    e[s].narrow(1, 0, 3).copy_(at::eye(3, at::kDouble));
    e[s][0][3] = kOffsets[s][0];
    e[s][1][3] = kOffsets[s][1];
  }
  return e;
}

// Number of pixels of frame i (constant depth z_i) whose transfer into frame j lands inside
// [1, W-2] x [1, H-2] (the 1-pixel border of the mask m): u' = u + f (t_j - t_i) / z_i.
int64_t InViewCount(int64_t i, int64_t j, double z_i) {
  const double du = kF * (kOffsets[j][0] - kOffsets[i][0]) / z_i;
  const double dv = kF * (kOffsets[j][1] - kOffsets[i][1]) / z_i;
  int64_t nu = 0, nv = 0;
  for (int64_t u = 0; u < kW; ++u) nu += (u + du >= 1 && u + du <= kW - 2) ? 1 : 0;
  for (int64_t v = 0; v < kH; ++v) nv += (v + dv >= 1 && v + dv <= kH - 2) ? 1 : 0;
  return nu * nv;
}

TEST(CrossViewResidual, ZeroForAnExactPlaneSeenByThreeCameras) {
  const at::Tensor depth = at::full({3, kH, kW}, kPlaneZ, at::kDouble);
  ASSERT_OK_AND_ASSIGN(CrossViewResidual r,
                       ComputeCrossViewResidual(depth, PlaneExtrinsics(), Intrinsics(3)));
  EXPECT_EQ(r.pairs, 6);
  int64_t expected_pixels = 0;
  for (int64_t i = 0; i < 3; ++i) {
    for (int64_t j = 0; j < 3; ++j) expected_pixels += i == j ? 0 : InViewCount(i, j, kPlaneZ);
  }
  EXPECT_EQ(r.pixels, expected_pixels);
  EXPECT_NEAR(r.cv, 0.0, 1e-12);
}

TEST(CrossViewResidual, EqualsTheHandComputedResidualWhenOneFrameIsScaled) {
  // Frame 1 predicts depth 10.5 instead of 10: every pair involving frame 1 has |r| = 0.5 (d~ and
  // D_j(u') differ by 0.5 either way; 10.5 < 1.1 * 10, so nothing counts as occluded), the pair
  // (0,2) / (2,0) has r = 0. CV = 0.5 * (pixels of pairs with frame 1) / (all pixels).
  at::Tensor depth = at::full({3, kH, kW}, kPlaneZ, at::kDouble);
  depth[1].fill_(10.5);
  int64_t with_frame1 = 0, all = 0;
  for (int64_t i = 0; i < 3; ++i) {
    for (int64_t j = 0; j < 3; ++j) {
      if (i == j) continue;
      const int64_t n = InViewCount(i, j, i == 1 ? 10.5 : kPlaneZ);
      all += n;
      if (i == 1 || j == 1) with_frame1 += n;
    }
  }
  ASSERT_OK_AND_ASSIGN(CrossViewResidual r,
                       ComputeCrossViewResidual(depth, PlaneExtrinsics(), Intrinsics(3)));
  EXPECT_EQ(r.pixels, all);
  EXPECT_GT(r.cv, 0.1);
  EXPECT_NEAR(r.cv, 0.5 * static_cast<double>(with_frame1) / static_cast<double>(all), 1e-12);
}

TEST(CrossViewResidual, SpecularPixelsAreExcludedWhenImagesAreGiven) {
  at::Tensor depth = at::full({3, kH, kW}, kPlaneZ, at::kDouble);
  depth[1].fill_(10.5);
  at::Tensor images = at::full({3, 3, kH, kW}, 0.4, at::kDouble);  // grey: not specular
  ASSERT_OK_AND_ASSIGN(CrossViewResidual grey,
                       ComputeCrossViewResidual(depth, PlaneExtrinsics(), Intrinsics(3), images));
  ASSERT_OK_AND_ASSIGN(CrossViewResidual none,
                       ComputeCrossViewResidual(depth, PlaneExtrinsics(), Intrinsics(3)));
  EXPECT_EQ(grey.pixels, none.pixels);
  EXPECT_DOUBLE_EQ(grey.cv, none.cv);
  // Frame 1 saturated white (luminance 1, saturation 0): every pair involving it drops out and only
  // the consistent pairs (0,2), (2,0) remain.
  images[1].fill_(1.0);
  ASSERT_OK_AND_ASSIGN(CrossViewResidual white,
                       ComputeCrossViewResidual(depth, PlaneExtrinsics(), Intrinsics(3), images));
  EXPECT_EQ(white.pixels, InViewCount(0, 2, kPlaneZ) + InViewCount(2, 0, kPlaneZ));
  EXPECT_NEAR(white.cv, 0.0, 1e-12);
}

// A tilted plane n . X = c seen by three rotated and translated cameras, depth computed exactly
// per pixel: D(u) = (c + (R n) . t) / ((R n) . K^-1 [u;1]). Depth is not bilinear in the pixel
// coordinates (1/D is), so bilinear sampling leaves a second-order residual: |d^2 D/du^2| / 8
// ~ 2 D^3 b^2 / 8 ~ 1e-3 here (b = d(1/D)/du ~ 2e-3). The tolerance 5e-3 is 100x below the
// 0.5 residual of a 5% depth error.
TEST(CrossViewResidual, NearZeroForAnExactTiltedPlaneWithRotatedCameras) {
  const std::array<double, 3> n = {0.15, -0.1, 1.0};
  const double c = 10.0;
  const std::array<double, 3> yaw_deg = {0, 2, -3};
  const std::array<std::array<double, 3>, 3> t = {{{0, 0, 0}, {0.4, -0.1, 0.2}, {-0.3, 0.3, -0.1}}};
  at::Tensor extrinsics = at::zeros({3, 3, 4}, at::kDouble);
  at::Tensor depth = at::zeros({3, kH, kW}, at::kDouble);
  auto e = extrinsics.accessor<double, 3>();
  auto d = depth.accessor<double, 3>();
  for (int64_t s = 0; s < 3; ++s) {
    const double a = yaw_deg[s] * M_PI / 180, ca = std::cos(a), sa = std::sin(a);
    const double r[3][3] = {{ca, 0, sa}, {0, 1, 0}, {-sa, 0, ca}};  // about y
    double rn[3], rn_dot_t = 0;
    for (int row = 0; row < 3; ++row) {
      rn[row] = r[row][0] * n[0] + r[row][1] * n[1] + r[row][2] * n[2];
      rn_dot_t += rn[row] * t[s][row];
      for (int col = 0; col < 3; ++col) e[s][row][col] = r[row][col];
      e[s][row][3] = t[s][row];
    }
    for (int64_t v = 0; v < kH; ++v) {
      for (int64_t u = 0; u < kW; ++u) {
        const double ray[3] = {(u - kCx) / kF, (v - kCy) / kF, 1.0};
        d[s][v][u] = (c + rn_dot_t) / (rn[0] * ray[0] + rn[1] * ray[1] + rn[2] * ray[2]);
      }
    }
  }
  ASSERT_OK_AND_ASSIGN(CrossViewResidual exact,
                       ComputeCrossViewResidual(depth, extrinsics, Intrinsics(3)));
  EXPECT_GT(exact.pixels, 3 * 2 * (kH - 2) * (kW - 2) / 2);  // most pixels transfer
  EXPECT_LT(exact.cv, 5e-3);
  depth[2].mul_(1.05);
  ASSERT_OK_AND_ASSIGN(CrossViewResidual perturbed,
                       ComputeCrossViewResidual(depth, extrinsics, Intrinsics(3)));
  EXPECT_GT(perturbed.cv, 0.2);
}

TEST(CrossViewResidual, ErrorsNameTheTensorAndTheExpectedShape) {
  const at::Tensor depth = at::full({3, kH, kW}, kPlaneZ, at::kDouble);
  EXPECT_THAT(
      ComputeCrossViewResidual(depth, PlaneExtrinsics().narrow(0, 0, 2), Intrinsics(3)).status(),
      StatusIs(StatusCode::kInvalidArgument,
               HasSubstr("extrinsics has shape [2,3,4], expected [3,3,4]")));
  EXPECT_THAT(ComputeCrossViewResidual(depth, PlaneExtrinsics(), Intrinsics(2)).status(),
              StatusIs(StatusCode::kInvalidArgument,
                       HasSubstr("intrinsics has shape [2,3,3], expected [3,3,3]")));
  EXPECT_THAT(ComputeCrossViewResidual(depth, PlaneExtrinsics(), Intrinsics(3),
                                       at::zeros({3, 3, kH, kW + 1}, at::kDouble))
                  .status(),
              StatusIs(StatusCode::kInvalidArgument,
                       HasSubstr("images has shape [3,3,6,9], expected [3,3,6,8]")));
  EXPECT_THAT(ComputeCrossViewResidual(depth.narrow(0, 0, 1), PlaneExtrinsics().narrow(0, 0, 1),
                                       Intrinsics(1))
                  .status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("expected S >= 2")));
  EXPECT_THAT(ComputeCrossViewResidual(at::zeros({3, kH, kW}, at::kDouble), PlaneExtrinsics(),
                                       Intrinsics(3))
                  .status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("no pixel of any of the 6 pairs")));
}

}  // namespace
}  // namespace colon3r::metrics
