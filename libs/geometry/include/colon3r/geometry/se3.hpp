// Rigid (SE(3)) and similarity (Sim(3)) transforms: scalar ones in Eigen (double) and batched
// world-to-camera extrinsics on at::Tensor.
// Convention: an extrinsic [R|t] maps world to camera, X_cam = R X_world + t; composition a * b
// applies b first (X -> a(b(X))).
#pragma once

#include <ATen/ATen.h>
#include <Eigen/Core>

#include "colon3r/core/status.hpp"

namespace colon3r::geometry {

struct SE3 {
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t = Eigen::Vector3d::Zero();

  static SE3 Identity() { return SE3(); }
  // From [R|t] (3x4); R is taken as given (not re-orthonormalised).
  static SE3 FromMatrix3x4(const Eigen::Matrix<double, 3, 4>& m);
  Eigen::Matrix<double, 3, 4> Matrix3x4() const;
  // a * b: X -> a(b(X)).
  SE3 Compose(const SE3& other) const;
  SE3 operator*(const SE3& other) const { return Compose(other); }
  SE3 Inverse() const;
  Eigen::Vector3d Apply(const Eigen::Vector3d& point) const { return R * point + t; }
  // Rotation angle of R in radians, in [0, pi] (atan2 form: accurate near 0 and near pi).
  double RotationAngle() const;
};

// X -> s R X + t.
struct Sim3 {
  double s = 1.0;
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t = Eigen::Vector3d::Zero();

  static Sim3 Identity() { return Sim3(); }
  Eigen::Vector3d Apply(const Eigen::Vector3d& point) const { return s * (R * point) + t; }
  Eigen::Matrix3Xd Apply(const Eigen::Matrix3Xd& points) const;
  Sim3 Inverse() const;
  // a * b: X -> a(b(X)).
  Sim3 Compose(const Sim3& other) const;
  Sim3 operator*(const Sim3& other) const { return Compose(other); }
};

// Rotation angle (radians, [0, pi]) of a 3x3 rotation matrix.
double RotationAngle(const Eigen::Matrix3d& rotation);

// Least-squares similarity (Umeyama 1991) with dst ~= s R src + t over corresponding columns;
// with_scale = false fixes s = 1 (rigid). R is a proper rotation (det +1).
// InvalidArgument when the sizes differ, fewer than 3 points are given, a value is not finite,
// or the points are degenerate (coincident or collinear: the rotation is not determined).
Result<Sim3> Umeyama(const Eigen::Matrix3Xd& src, const Eigen::Matrix3Xd& dst,
                     bool with_scale = true);

// ---- Batched extrinsics on tensors: [...,3,4] world-to-camera [R|t], float32/float64. ----

// [...,3,4] -> [...,3,4] inverse [R^T | -R^T t].
at::Tensor InvertExtrinsics(const at::Tensor& extrinsics);
// a∘b: X -> a(b(X)), i.e. [Ra Rb | Ra tb + ta]; leading dims broadcast.
at::Tensor ComposeExtrinsics(const at::Tensor& a, const at::Tensor& b);
// Camera-i-to-camera-j transform T_j T_i^-1 of world-to-camera extrinsics (METHOD.md §4).
at::Tensor RelativePose(const at::Tensor& from_i, const at::Tensor& to_j);
// Applies [...,3,4] extrinsics to points [...,N,3] -> [...,N,3] (X -> R X + t).
at::Tensor TransformPoints(const at::Tensor& extrinsics, const at::Tensor& points);
// Rotation angles (radians, [0, pi]) of rotations [...,3,3] -> [...].
at::Tensor RotationAngles(const at::Tensor& rotations);

// [3,4] tensor <-> SE3 (the tensor is read as float64 on the CPU).
SE3 SE3FromTensor(const at::Tensor& extrinsic);
at::Tensor SE3ToTensor(const SE3& pose, const at::TensorOptions& options = at::kDouble);

}  // namespace colon3r::geometry
