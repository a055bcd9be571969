#include "colon3r/geometry/se3.hpp"

#include <Eigen/Geometry>
#include <Eigen/SVD>

#include <cmath>
#include <sstream>

#include "colon3r/core/check.hpp"
#include "tensor_util.hpp"

namespace colon3r::geometry {

using internal::ShapeString;

SE3 SE3::FromMatrix3x4(const Eigen::Matrix<double, 3, 4>& m) {
  SE3 pose;
  pose.R = m.leftCols<3>();
  pose.t = m.col(3);
  return pose;
}

Eigen::Matrix<double, 3, 4> SE3::Matrix3x4() const {
  Eigen::Matrix<double, 3, 4> m;
  m.leftCols<3>() = R;
  m.col(3) = t;
  return m;
}

SE3 SE3::Compose(const SE3& other) const {
  SE3 out;
  out.R = R * other.R;
  out.t = R * other.t + t;
  return out;
}

SE3 SE3::Inverse() const {
  SE3 out;
  out.R = R.transpose();
  out.t = -(out.R * t);
  return out;
}

double SE3::RotationAngle() const { return geometry::RotationAngle(R); }

double RotationAngle(const Eigen::Matrix3d& rotation) {
  // |vee(R - R^T)| = 2 sin(theta), trace - 1 = 2 cos(theta).
  const Eigen::Vector3d axis(rotation(2, 1) - rotation(1, 2), rotation(0, 2) - rotation(2, 0),
                             rotation(1, 0) - rotation(0, 1));
  return std::atan2(axis.norm(), rotation.trace() - 1.0);
}

Eigen::Matrix3Xd Sim3::Apply(const Eigen::Matrix3Xd& points) const {
  return (s * R * points).colwise() + t;
}

Sim3 Sim3::Inverse() const {
  Sim3 out;
  out.s = 1.0 / s;
  out.R = R.transpose();
  out.t = -(out.R * t) / s;
  return out;
}

Sim3 Sim3::Compose(const Sim3& other) const {
  Sim3 out;
  out.s = s * other.s;
  out.R = R * other.R;
  out.t = s * (R * other.t) + t;
  return out;
}

Result<Sim3> Umeyama(const Eigen::Matrix3Xd& src, const Eigen::Matrix3Xd& dst, bool with_scale) {
  const Eigen::Index n = src.cols();
  if (dst.cols() != n) {
    return InvalidArgumentError("Umeyama: src has " + std::to_string(n) + " points but dst has " +
                                std::to_string(dst.cols()));
  }
  if (n < 3) {
    return InvalidArgumentError("Umeyama: expected at least 3 point pairs, got " +
                                std::to_string(n));
  }
  if (!src.allFinite() || !dst.allFinite()) {
    return InvalidArgumentError("Umeyama: points must be finite");
  }
  const Eigen::Vector3d src_mean = src.rowwise().mean();
  const Eigen::Vector3d dst_mean = dst.rowwise().mean();
  const Eigen::Matrix3Xd src_c = src.colwise() - src_mean;
  const Eigen::Matrix3Xd dst_c = dst.colwise() - dst_mean;
  const double src_var = src_c.squaredNorm() / static_cast<double>(n);
  const Eigen::Matrix3d cov = dst_c * src_c.transpose() / static_cast<double>(n);

  Eigen::JacobiSVD<Eigen::Matrix3d> svd(cov, Eigen::ComputeFullU | Eigen::ComputeFullV);
  const Eigen::Vector3d sv = svd.singularValues();
  // The rotation is determined by a covariance of rank >= 2 (points not all on one line).
  if (!(src_var > 0) || !(sv(1) > 1e-12 * sv(0))) {
    std::ostringstream os;
    os << "Umeyama: degenerate points (coincident or collinear), covariance singular values "
       << sv.transpose();
    return InvalidArgumentError(os.str());
  }
  Eigen::Vector3d sign = Eigen::Vector3d::Ones();
  if (svd.matrixU().determinant() * svd.matrixV().determinant() < 0) sign(2) = -1.0;

  Sim3 out;
  out.R = svd.matrixU() * sign.asDiagonal() * svd.matrixV().transpose();
  out.s = with_scale ? sv.dot(sign) / src_var : 1.0;
  out.t = dst_mean - out.s * (out.R * src_mean);
  return out;
}

namespace {

void CheckExtrinsics(const at::Tensor& e, const char* name) {
  COLON3R_CHECK(e.defined() && e.dim() >= 2 && e.size(-2) == 3 && e.size(-1) == 4)
      << name << ": expected [...,3,4], got " << ShapeString(e);
}

at::Tensor Rot(const at::Tensor& e) { return e.narrow(-1, 0, 3); }
at::Tensor Trans(const at::Tensor& e) { return e.narrow(-1, 3, 1); }

}  // namespace

at::Tensor InvertExtrinsics(const at::Tensor& extrinsics) {
  CheckExtrinsics(extrinsics, "extrinsics");
  const at::Tensor rt = Rot(extrinsics).transpose(-1, -2);
  return at::cat({rt, -at::matmul(rt, Trans(extrinsics))}, -1);
}

at::Tensor ComposeExtrinsics(const at::Tensor& a, const at::Tensor& b) {
  CheckExtrinsics(a, "a");
  CheckExtrinsics(b, "b");
  const at::Tensor ra = Rot(a);
  return at::cat({at::matmul(ra, Rot(b)), at::matmul(ra, Trans(b)) + Trans(a)}, -1);
}

at::Tensor RelativePose(const at::Tensor& from_i, const at::Tensor& to_j) {
  return ComposeExtrinsics(to_j, InvertExtrinsics(from_i));
}

at::Tensor TransformPoints(const at::Tensor& extrinsics, const at::Tensor& points) {
  CheckExtrinsics(extrinsics, "extrinsics");
  COLON3R_CHECK(points.defined() && points.dim() >= 2 && points.size(-1) == 3)
      << "points: expected [...,N,3], got " << ShapeString(points);
  return at::matmul(points, Rot(extrinsics).transpose(-1, -2)) +
         Trans(extrinsics).transpose(-1, -2);
}

at::Tensor RotationAngles(const at::Tensor& rotations) {
  COLON3R_CHECK(rotations.defined() && rotations.dim() >= 2 && rotations.size(-2) == 3 &&
                rotations.size(-1) == 3)
      << "rotations: expected [...,3,3], got " << ShapeString(rotations);
  auto m = [&](int64_t i, int64_t j) { return rotations.select(-2, i).select(-1, j); };
  const at::Tensor axis = at::stack({m(2, 1) - m(1, 2), m(0, 2) - m(2, 0), m(1, 0) - m(0, 1)}, -1);
  const at::Tensor trace = m(0, 0) + m(1, 1) + m(2, 2);
  return at::atan2(axis.norm(2, {-1}), trace - 1.0);
}

SE3 SE3FromTensor(const at::Tensor& extrinsic) {
  COLON3R_CHECK(extrinsic.defined() && extrinsic.dim() == 2 && extrinsic.size(0) == 3 &&
                extrinsic.size(1) == 4)
      << "extrinsic: expected [3,4], got " << ShapeString(extrinsic);
  const at::Tensor cpu = extrinsic.detach().to(at::kCPU, at::kDouble).contiguous();
  const double* data = cpu.data_ptr<double>();
  SE3 pose;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) pose.R(i, j) = data[i * 4 + j];
    pose.t(i) = data[i * 4 + 3];
  }
  return pose;
}

at::Tensor SE3ToTensor(const SE3& pose, const at::TensorOptions& options) {
  at::Tensor out = at::empty({3, 4}, at::kDouble);
  double* data = out.data_ptr<double>();
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) data[i * 4 + j] = pose.R(i, j);
    data[i * 4 + 3] = pose.t(i);
  }
  return out.to(options);
}

}  // namespace colon3r::geometry
