#include "colon3r/model/pose_encoding.hpp"

#include "colon3r/core/check.hpp"

namespace colon3r::model {

at::Tensor QuaternionToRotation(const at::Tensor& quaternions) {
  COLON3R_CHECK(quaternions.dim() >= 1 && quaternions.size(-1) == 4)
      << "quaternions must be [...,4], got " << quaternions.sizes();
  const auto q = quaternions.unbind(-1);
  const at::Tensor& i = q[0];
  const at::Tensor& j = q[1];
  const at::Tensor& k = q[2];
  const at::Tensor& r = q[3];
  const at::Tensor two_s = 2.0 / (quaternions * quaternions).sum(-1);
  at::Tensor o =
      at::stack({1 - two_s * (j * j + k * k), two_s * (i * j - k * r), two_s * (i * k + j * r),
                 two_s * (i * j + k * r), 1 - two_s * (i * i + k * k), two_s * (j * k - i * r),
                 two_s * (i * k - j * r), two_s * (j * k + i * r), 1 - two_s * (i * i + j * j)},
                -1);
  std::vector<int64_t> shape = quaternions.sizes().vec();
  shape.back() = 3;
  shape.push_back(3);
  return o.reshape(shape);
}

std::pair<at::Tensor, at::Tensor> PoseEncodingToExtriIntri(const at::Tensor& pose_encoding,
                                                           int64_t height, int64_t width) {
  COLON3R_CHECK(pose_encoding.dim() >= 1 && pose_encoding.size(-1) == 9)
      << "pose encoding must be [...,9], got " << pose_encoding.sizes();
  const at::Tensor t = pose_encoding.slice(-1, 0, 3);
  const at::Tensor rotation = QuaternionToRotation(pose_encoding.slice(-1, 3, 7));
  const at::Tensor extrinsics = at::cat({rotation, t.unsqueeze(-1)}, -1);
  const at::Tensor fov_h = pose_encoding.select(-1, 7);
  const at::Tensor fov_w = pose_encoding.select(-1, 8);
  const at::Tensor fy = (static_cast<double>(height) / 2.0) / at::tan(fov_h / 2.0);
  const at::Tensor fx = (static_cast<double>(width) / 2.0) / at::tan(fov_w / 2.0);
  const at::Tensor zero = at::zeros_like(fx);
  const at::Tensor one = at::ones_like(fx);
  const at::Tensor cx = at::full_like(fx, static_cast<double>(width) / 2.0);
  const at::Tensor cy = at::full_like(fx, static_cast<double>(height) / 2.0);
  std::vector<int64_t> shape = fx.sizes().vec();
  shape.push_back(3);
  shape.push_back(3);
  const at::Tensor intrinsics =
      at::stack({fx, zero, cx, zero, fy, cy, zero, zero, one}, -1).reshape(shape);
  return {extrinsics, intrinsics};
}

}  // namespace colon3r::model
