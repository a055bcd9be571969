#include "colon3r/geometry/pose_encoding.hpp"

#include <vector>

#include "colon3r/core/check.hpp"
#include "tensor_util.hpp"

namespace colon3r::geometry {

using internal::ShapeString;

namespace {

std::vector<int64_t> WithTrailing(at::IntArrayRef lead, std::initializer_list<int64_t> tail) {
  std::vector<int64_t> shape(lead.begin(), lead.end());
  shape.insert(shape.end(), tail.begin(), tail.end());
  return shape;
}

// sqrt(max(x, 0)) with a zero (not NaN) gradient where x <= 0.
at::Tensor SqrtPositivePart(const at::Tensor& x) {
  const at::Tensor positive = x > 0;
  return at::where(positive, at::sqrt(at::where(positive, x, at::ones_like(x))), at::zeros_like(x));
}

}  // namespace

at::Tensor QuaternionToMatrix(const at::Tensor& quaternions) {
  COLON3R_CHECK(quaternions.defined() && quaternions.dim() >= 1 && quaternions.size(-1) == 4)
      << "quaternions: expected [...,4], got " << ShapeString(quaternions);
  const at::Tensor i = quaternions.select(-1, 0), j = quaternions.select(-1, 1);
  const at::Tensor k = quaternions.select(-1, 2), r = quaternions.select(-1, 3);
  const at::Tensor s = 2.0 / (quaternions * quaternions).sum(-1);
  const at::Tensor m =
      at::stack({1 - s * (j * j + k * k), s * (i * j - k * r), s * (i * k + j * r),
                 s * (i * j + k * r), 1 - s * (i * i + k * k), s * (j * k - i * r),
                 s * (i * k - j * r), s * (j * k + i * r), 1 - s * (i * i + j * j)},
                -1);
  return m.reshape(WithTrailing(quaternions.sizes().slice(0, quaternions.dim() - 1), {3, 3}));
}

at::Tensor MatrixToQuaternion(const at::Tensor& rotations) {
  COLON3R_CHECK(rotations.defined() && rotations.dim() >= 2 && rotations.size(-2) == 3 &&
                rotations.size(-1) == 3)
      << "rotations: expected [...,3,3], got " << ShapeString(rotations);
  const auto lead = rotations.sizes().slice(0, rotations.dim() - 2);
  auto m = [&](int64_t a, int64_t b) { return rotations.select(-2, a).select(-1, b); };
  const at::Tensor m00 = m(0, 0), m01 = m(0, 1), m02 = m(0, 2);
  const at::Tensor m10 = m(1, 0), m11 = m(1, 1), m12 = m(1, 2);
  const at::Tensor m20 = m(2, 0), m21 = m(2, 1), m22 = m(2, 2);
  // |r|, |i|, |j|, |k| (times 2) from the diagonal; rows of quat_by_rijk are the four candidate
  // (r, i, j, k) quaternions, each scaled by 2 times one of them.
  const at::Tensor q_abs = SqrtPositivePart(at::stack(
      {1.0 + m00 + m11 + m22, 1.0 + m00 - m11 - m22, 1.0 - m00 + m11 - m22, 1.0 - m00 - m11 + m22},
      -1));
  const at::Tensor a0 = q_abs.select(-1, 0), a1 = q_abs.select(-1, 1);
  const at::Tensor a2 = q_abs.select(-1, 2), a3 = q_abs.select(-1, 3);
  const at::Tensor quat_by_rijk =
      at::stack({at::stack({a0 * a0, m21 - m12, m02 - m20, m10 - m01}, -1),
                 at::stack({m21 - m12, a1 * a1, m10 + m01, m02 + m20}, -1),
                 at::stack({m02 - m20, m10 + m01, a2 * a2, m12 + m21}, -1),
                 at::stack({m10 - m01, m20 + m02, m21 + m12, a3 * a3}, -1)},
                -2);
  // The floor only matters for candidates that are never selected (PyTorch3D's 0.1).
  const at::Tensor candidates = quat_by_rijk / (2.0 * q_abs.unsqueeze(-1).clamp_min(0.1));
  const at::Tensor best = q_abs.argmax(-1);
  const at::Tensor index = best.unsqueeze(-1).unsqueeze(-1).expand(WithTrailing(lead, {1, 4}));
  const at::Tensor rijk = candidates.gather(-2, index).squeeze(-2);
  // (r, i, j, k) -> (x, y, z, w) = (i, j, k, r), then w >= 0.
  const at::Tensor xyzw = at::cat({rijk.narrow(-1, 1, 3), rijk.narrow(-1, 0, 1)}, -1);
  return at::where(xyzw.narrow(-1, 3, 1) < 0, -xyzw, xyzw);
}

at::Tensor ExtriIntriToPoseEncoding(const at::Tensor& extrinsics, const at::Tensor& intrinsics,
                                    int64_t height, int64_t width) {
  COLON3R_CHECK(extrinsics.defined() && extrinsics.dim() >= 2 && extrinsics.size(-2) == 3 &&
                extrinsics.size(-1) == 4)
      << "extrinsics: expected [...,3,4], got " << ShapeString(extrinsics);
  COLON3R_CHECK(intrinsics.defined() && intrinsics.dim() == extrinsics.dim() &&
                intrinsics.size(-2) == 3 && intrinsics.size(-1) == 3 &&
                intrinsics.sizes().slice(0, intrinsics.dim() - 2) ==
                    extrinsics.sizes().slice(0, extrinsics.dim() - 2))
      << "intrinsics: expected the leading dims of extrinsics " << ShapeString(extrinsics)
      << " and [...,3,3], got " << ShapeString(intrinsics);
  const at::Tensor t = extrinsics.select(-1, 3);
  const at::Tensor quat = MatrixToQuaternion(extrinsics.narrow(-1, 0, 3));
  const at::Tensor fx = intrinsics.select(-2, 0).select(-1, 0);
  const at::Tensor fy = intrinsics.select(-2, 1).select(-1, 1);
  const at::Tensor fov_h = 2.0 * at::atan((static_cast<double>(height) / 2.0) / fy);
  const at::Tensor fov_w = 2.0 * at::atan((static_cast<double>(width) / 2.0) / fx);
  return at::cat({t, quat.to(t.scalar_type()), fov_h.unsqueeze(-1).to(t.scalar_type()),
                  fov_w.unsqueeze(-1).to(t.scalar_type())},
                 -1);
}

std::pair<at::Tensor, at::Tensor> PoseEncodingToExtriIntri(const at::Tensor& pose_encoding,
                                                           int64_t height, int64_t width) {
  COLON3R_CHECK(pose_encoding.defined() && pose_encoding.dim() >= 1 && pose_encoding.size(-1) == 9)
      << "pose_encoding: expected [...,9], got " << ShapeString(pose_encoding);
  const at::Tensor t = pose_encoding.narrow(-1, 0, 3);
  const at::Tensor rotation = QuaternionToMatrix(pose_encoding.narrow(-1, 3, 4));
  const at::Tensor extrinsics = at::cat({rotation, t.unsqueeze(-1)}, -1);
  const at::Tensor fov_h = pose_encoding.select(-1, 7), fov_w = pose_encoding.select(-1, 8);
  const at::Tensor fy = (static_cast<double>(height) / 2.0) / at::tan(fov_h / 2.0);
  const at::Tensor fx = (static_cast<double>(width) / 2.0) / at::tan(fov_w / 2.0);
  const at::Tensor zero = at::zeros_like(fx);
  const at::Tensor one = at::ones_like(fx);
  const at::Tensor cx = at::full_like(fx, static_cast<double>(width) / 2.0);
  const at::Tensor cy = at::full_like(fx, static_cast<double>(height) / 2.0);
  const at::Tensor k = at::stack({fx, zero, cx, zero, fy, cy, zero, zero, one}, -1);
  const auto lead = pose_encoding.sizes().slice(0, pose_encoding.dim() - 1);
  return {extrinsics, k.reshape(WithTrailing(lead, {3, 3}))};
}

}  // namespace colon3r::geometry
