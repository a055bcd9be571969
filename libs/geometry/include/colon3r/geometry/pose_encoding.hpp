// VGGT's camera encoding `absT_quaR_FoV` (VGGT.md §4.1, vggt/utils/pose_enc.py, rotation.py):
// enc[..., 0:3] = t of the world-to-camera extrinsic [R|t] (OpenCV axes),
// enc[..., 3:7] = quaternion of R, scalar-last (x, y, z, w),
// enc[..., 7]   = vertical field of view fov_h = 2 atan((H/2) / fy)   (radians),
// enc[..., 8]   = horizontal field of view fov_w = 2 atan((W/2) / fx) (radians).
// All functions are autograd-aware, keep dtype/device, and accept any leading dims ([B,S] in the
// model). Shape violations are programmer errors (COLON3R_CHECK).
#pragma once

#include <ATen/ATen.h>

#include <utility>

namespace colon3r::geometry {

// Quaternions [...,4] (x, y, z, w), used unnormalised with s = 2 / |q|^2 as VGGT does (any
// non-zero quaternion gives a proper rotation) -> rotations [...,3,3].
at::Tensor QuaternionToMatrix(const at::Tensor& quaternions);

// Rotations [...,3,3] -> unit quaternions [...,4] (x, y, z, w) by PyTorch3D's
// best-conditioned-candidate method (stable near 180 degrees), standardised to w >= 0.
at::Tensor MatrixToQuaternion(const at::Tensor& rotations);

// extrinsics [...,3,4] world-to-camera, intrinsics [...,3,3] (pinhole, no skew) -> [...,9].
at::Tensor ExtriIntriToPoseEncoding(const at::Tensor& extrinsics, const at::Tensor& intrinsics,
                                    int64_t height, int64_t width);

// [...,9] -> (extrinsics [...,3,4], intrinsics [...,3,3]) with fy = (H/2) / tan(fov_h/2),
// fx = (W/2) / tan(fov_w/2), cx = W/2, cy = H/2, K[2,2] = 1.
std::pair<at::Tensor, at::Tensor> PoseEncodingToExtriIntri(const at::Tensor& pose_encoding,
                                                           int64_t height, int64_t width);

}  // namespace colon3r::geometry
