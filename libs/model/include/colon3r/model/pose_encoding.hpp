// Decoding of VGGT's camera encoding `absT_quaR_FoV` (VGGT.md §4.1, vggt/utils/pose_enc.py):
// enc[..., 0:3] = t, enc[..., 3:7] = quaternion (x, y, z, w), enc[..., 7] = fov_h,
// enc[..., 8] = fov_w (radians). The model library's own copy, so that the model does not
// depend on colon3r::geometry (which has the same functions; to be reconciled).
#pragma once

#include <ATen/ATen.h>

#include <cstdint>
#include <utility>

namespace colon3r::model {

// Quaternions [...,4] (x, y, z, w), used unnormalised with s = 2 / |q|^2 (any non-zero
// quaternion gives a proper rotation) -> rotation matrices [...,3,3].
at::Tensor QuaternionToRotation(const at::Tensor& quaternions);

// pose_encoding [...,9] -> (extrinsics [...,3,4] = [R|t], world-to-camera, OpenCV axes:
// X_cam = R X_world + t; intrinsics [...,3,3] with fy = (H/2)/tan(fov_h/2),
// fx = (W/2)/tan(fov_w/2), cx = W/2, cy = H/2, K[2,2] = 1, no skew), for an H x W input
// (pixels). Dtype and device of the input; autograd-aware.
std::pair<at::Tensor, at::Tensor> PoseEncodingToExtriIntri(const at::Tensor& pose_encoding,
                                                           int64_t height, int64_t width);

}  // namespace colon3r::model
