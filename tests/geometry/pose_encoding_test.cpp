#include "colon3r/geometry/pose_encoding.hpp"
#include "colon3r/tensor/torch_compat.hpp"

#include <cmath>
#include <vector>

#include <gtest/gtest.h>

namespace colon3r::geometry {
namespace {

constexpr double kPi = 3.14159265358979323846;

double MaxAbs(const at::Tensor& t) { return t.abs().max().item<double>(); }

// Unit quaternions (x, y, z, w) [58,4]: 41 random ones (fixed seed) plus identity, exact and
// near 180-degree rotations about coordinate and oblique axes.
at::Tensor TestQuaternions() {
  colon3r::ManualSeedCpu(2024);
  std::vector<at::Tensor> rows = {at::randn({41, 4}, at::kDouble)};
  auto axis_angle = [](double angle, double x, double y, double z) {
    const double n = std::sqrt(x * x + y * y + z * z), s = std::sin(angle / 2) / n;
    return at::tensor({x * s, y * s, z * s, std::cos(angle / 2)}, at::kDouble).reshape({1, 4});
  };
  rows.push_back(axis_angle(0.0, 1, 0, 0));
  for (double angle : {kPi, kPi - 1e-6, kPi - 1e-3, -(kPi - 1e-6)}) {
    rows.push_back(axis_angle(angle, 1, 0, 0));
    rows.push_back(axis_angle(angle, 0, 1, 0));
    rows.push_back(axis_angle(angle, 0, 0, 1));
    rows.push_back(axis_angle(angle, 0.3, -0.5, 0.81));
  }
  at::Tensor q = at::cat(rows, 0);
  return q / q.norm(2, {-1}, true);
}

at::Tensor Standardised(const at::Tensor& q) { return at::where(q.narrow(-1, 3, 1) < 0, -q, q); }

TEST(Quaternion, MatrixRoundTripIsExactIncludingNear180Degrees) {
  const at::Tensor q = TestQuaternions();
  const at::Tensor r = QuaternionToMatrix(q);
  // Proper rotations.
  const at::Tensor eye = at::eye(3, at::kDouble).expand_as(r);
  EXPECT_LT(MaxAbs(at::matmul(r.transpose(-1, -2), r) - eye), 1e-12);
  EXPECT_LT(MaxAbs(at::det(r) - 1.0), 1e-12);
  const at::Tensor back = MatrixToQuaternion(r);
  EXPECT_TRUE((back.select(-1, 3) >= 0).all().item<bool>());
  EXPECT_LT(MaxAbs(QuaternionToMatrix(back) - r), 1e-12);
  // Away from w = 0 the standardised quaternion itself is unique.
  const at::Tensor away = q.select(-1, 3).abs() > 1e-3;
  EXPECT_LT(MaxAbs((back - Standardised(q)).masked_select(away.unsqueeze(-1))), 1e-12);
  EXPECT_LT(MaxAbs(back.norm(2, {-1}) - 1.0), 1e-12);
}

TEST(Quaternion, UnnormalisedQuaternionsGiveTheSameProperRotation) {
  const at::Tensor q = TestQuaternions();
  const at::Tensor scale = at::linspace(0.1, 7.0, q.size(0), at::kDouble).unsqueeze(-1);
  EXPECT_LT(MaxAbs(QuaternionToMatrix(q * scale) - QuaternionToMatrix(q)), 1e-12);
}

TEST(Quaternion, MatrixToQuaternionHasFiniteGradientsAtTheIdentity) {
  at::Tensor r = at::eye(3, at::kDouble).unsqueeze(0).requires_grad_(true);
  const at::Tensor q = MatrixToQuaternion(r);
  EXPECT_LT(MaxAbs(q - at::tensor({0.0, 0.0, 0.0, 1.0}, at::kDouble)), 1e-15);
  (q * at::tensor({1.0, 2.0, 3.0, 4.0}, at::kDouble)).sum().backward();
  EXPECT_TRUE(at::isfinite(r.grad()).all().item<bool>());
}

// [B,S] = [2,...] cameras with random rotations, translations and focal lengths; principal point
// at the image centre as the encoding assumes.
struct Cameras {
  at::Tensor extrinsics;  // [2,S,3,4]
  at::Tensor intrinsics;  // [2,S,3,3]
};
Cameras TestCameras(int64_t height, int64_t width) {
  const at::Tensor q = TestQuaternions();
  const int64_t n = q.size(0);
  colon3r::ManualSeedCpu(17);
  const at::Tensor t = at::randn({n, 3}, at::kDouble) * 2.0;
  const at::Tensor fx = 200.0 + 600.0 * at::rand({n}, at::kDouble);
  const at::Tensor fy = 200.0 + 600.0 * at::rand({n}, at::kDouble);
  const at::Tensor zero = at::zeros({n}, at::kDouble), one = at::ones({n}, at::kDouble);
  Cameras cameras;
  cameras.extrinsics =
      at::cat({QuaternionToMatrix(q), t.unsqueeze(-1)}, -1).reshape({2, n / 2, 3, 4});
  cameras.intrinsics =
      at::stack({fx, zero, zero + width / 2.0, zero, fy, zero + height / 2.0, zero, zero, one}, -1)
          .reshape({2, n / 2, 3, 3});
  return cameras;
}

TEST(PoseEncoding, DecodeOfEncodeReturnsTheCameras) {
  const int64_t height = 392, width = 518;
  const Cameras cameras = TestCameras(height, width);
  const at::Tensor enc =
      ExtriIntriToPoseEncoding(cameras.extrinsics, cameras.intrinsics, height, width);
  ASSERT_EQ(enc.sizes(), (std::vector<int64_t>{2, cameras.extrinsics.size(1), 9}));
  EXPECT_TRUE((enc.select(-1, 6) >= 0).all().item<bool>());  // w >= 0
  const auto [extrinsics, intrinsics] = PoseEncodingToExtriIntri(enc, height, width);
  EXPECT_LT(MaxAbs(extrinsics - cameras.extrinsics), 1e-12);
  EXPECT_LT(MaxAbs((intrinsics - cameras.intrinsics) / (1.0 + cameras.intrinsics.abs())), 1e-12);
}

TEST(PoseEncoding, EncodeOfDecodeReturnsTheEncoding) {
  const int64_t height = 518, width = 518;
  colon3r::ManualSeedCpu(3);
  const at::Tensor q = Standardised(TestQuaternions());
  const int64_t n = q.size(0);
  const at::Tensor fov = 0.3 + 2.2 * at::rand({n, 2}, at::kDouble);
  const at::Tensor enc =
      at::cat({at::randn({n, 3}, at::kDouble), q, fov}, -1).reshape({2, n / 2, 9});
  const auto [extrinsics, intrinsics] = PoseEncodingToExtriIntri(enc, height, width);
  const at::Tensor again = ExtriIntriToPoseEncoding(extrinsics, intrinsics, height, width);
  // Quaternions with w == 0 are equal only up to sign; compare the rest and the rotations.
  const at::Tensor away = (enc.select(-1, 6).abs() > 1e-3).unsqueeze(-1);
  EXPECT_LT(MaxAbs((again - enc).masked_select(away)), 1e-12);
  EXPECT_LT(MaxAbs(again.narrow(-1, 0, 3) - enc.narrow(-1, 0, 3)), 1e-12);
  EXPECT_LT(MaxAbs(again.narrow(-1, 7, 2) - enc.narrow(-1, 7, 2)), 1e-12);
  EXPECT_LT(
      MaxAbs(QuaternionToMatrix(again.narrow(-1, 3, 4)) - QuaternionToMatrix(enc.narrow(-1, 3, 4))),
      1e-12);
}

TEST(PoseEncoding, FieldOfViewAndPrincipalPointFollowVggt) {
  // fy = H/2 and fx = W/2 give 90-degree fields of view; cx = W/2, cy = H/2 on decode.
  const int64_t height = 100, width = 160;
  const at::Tensor extrinsics = at::eye(3, 4, at::kFloat).reshape({1, 1, 3, 4});
  const at::Tensor intrinsics =
      at::tensor({80.0f, 0.0f, 80.0f, 0.0f, 50.0f, 50.0f, 0.0f, 0.0f, 1.0f}).reshape({1, 1, 3, 3});
  const at::Tensor enc = ExtriIntriToPoseEncoding(extrinsics, intrinsics, height, width);
  EXPECT_EQ(enc.scalar_type(), at::kFloat);
  EXPECT_NEAR(enc[0][0][7].item<float>(), kPi / 2, 1e-6);
  EXPECT_NEAR(enc[0][0][8].item<float>(), kPi / 2, 1e-6);
  EXPECT_NEAR(enc[0][0][6].item<float>(), 1.0, 1e-7);
  const auto [e, k] = PoseEncodingToExtriIntri(enc, height, width);
  EXPECT_LT(MaxAbs(k - intrinsics), 1e-4);
  EXPECT_LT(MaxAbs(e - extrinsics), 1e-6);
}

}  // namespace
}  // namespace colon3r::geometry
