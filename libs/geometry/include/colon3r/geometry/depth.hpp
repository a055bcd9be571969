// Depth maps to point maps (camera-axis z depth, OpenCV axes, world-to-camera extrinsics).
#pragma once

#include <ATen/ATen.h>

#include "colon3r/geometry/camera_models.hpp"

namespace colon3r::geometry {

// depth [S,H,W] -> camera-frame points [S,H,W,3]: pixel (u, v) of frame s unprojected by `camera`
// with frames = 0..S-1 (so a PinholeCameras must hold S intrinsics, or 1). H, W must equal the
// camera's image size (COLON3R_CHECK). Autograd-aware; keeps dtype/device of `depth`.
at::Tensor DepthToCameraPoints(const at::Tensor& depth, const CameraModel& camera);

// depth [S,H,W], extrinsics [S,3,4] world-to-camera -> world points [S,H,W,3],
// X_world = R^T (X_cam - t) (VGGT.md §4.1).
at::Tensor DepthToWorldPoints(const at::Tensor& depth, const at::Tensor& extrinsics,
                              const CameraModel& camera);

}  // namespace colon3r::geometry
