// Ground-truth normalisation of VGGT training (VGGT.md §11.3, upstream
// `training/train_utils/normalization.py::normalize_camera_extrinsics_and_points_batch`, called by
// the trainer on every batch before the loss). Per batch item b:
//
//   1. E_i' = E_i E_0^-1 (4x4 homogeneous, world-to-camera): camera 0 becomes the identity.
//   2. X' = R_0 X + t_0: world points in camera 0's frame.
//   3. s = (sum over valid pixels of all frames of |X'|) / (number of valid pixels + 1e-3),
//      clamped to [1e-6, 1e6].
//   4. World points, camera points, depths and the translation column of every E_i' are divided
//      by s; NaN/Inf in the results become 0 (no clamping).
//
// Predictions are never normalised: the network learns to output this frame and scale directly.
#pragma once

#include <ATen/ATen.h>

#include "colon3r/core/status.hpp"
#include "colon3r/training/vggt_losses.hpp"

namespace colon3r::training {

struct VggtNormalizedBatch {
  // extrinsics, world_points, depths and (when given) cam_points normalised; intrinsics,
  // point_masks and images as given.
  VggtBatch batch;
  at::Tensor scale;  // [B] the divisor s of each batch item (same unit as the input points)
};

// Normalises extrinsics [B,S,3,4], world_points [B,S,H,W,3], depths [B,S,H,W] and, when
// defined, cam_points [B,S,H,W,3], with the mask point_masks [B,S,H,W] (bool or uint8).
// The normalised tensors and the scale come back in the dtype and on the device of the
// extrinsics.
//
// Errors: InvalidArgument naming the tensor and the expected shape when a required tensor is
// undefined or its shape disagrees with [B,S,...] of the extrinsics and [H,W] of point_masks.
Result<VggtNormalizedBatch> NormalizeVggtBatch(const VggtBatch& batch);

}  // namespace colon3r::training
