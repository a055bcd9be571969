// Building blocks of the per-pixel terms of METHOD.md §5 (Eq. 11) that are more than one formula.
#pragma once

#include <ATen/ATen.h>

#include "colon3r/geometry/camera_models.hpp"
#include "colon3r/geometry/cross_view.hpp"

namespace colon3r::reliability::internal {

// `term` clamped to [0,1] where `mask` and finite, 0 elsewhere.
at::Tensor UnitWhere(const at::Tensor& mask, const at::Tensor& term);

// Per-frame median over the finite values of maps [S,H,W] -> [S] (NaN for a frame without any);
// `valid` [S,H,W] bool further restricts the values.
at::Tensor FrameMedian(const at::Tensor& maps, const at::Tensor& valid);

// Unit surface normals [S,H,W,3] of camera-frame points [S,H,W,3] (H, W >= 3): the cross product
// of the finite differences along u and v (central inside, one-sided at the border), oriented
// towards the camera (n . X <= 0). NaN where a difference or the normal is undefined.
at::Tensor SurfaceNormals(const at::Tensor& points);

// cos of the angle between the normal at u in i and the ray from X_i(u) to camera j's centre,
// for every pair: points/normals [S,H,W,3] of the frames, relative [P,3,4] camera-i-to-camera-j
// poses, src [P] -> [P,H,W] (NaN where undefined).
at::Tensor VisibilityCosine(const at::Tensor& points, const at::Tensor& normals,
                            const at::Tensor& relative, const at::Tensor& src);

// Forward-backward error e [P,H,W] in pixels: u' is lifted with the depth of j at u'
// (`target_depth` [P,H,W]), moved by T_i T_j^-1 and projected into i; e = |that pixel - u|.
// +inf where !mask or the back-projection is invalid.
at::Tensor CycleError(const geometry::CrossViewTransfer& transfer, const at::Tensor& target_depth,
                      const at::Tensor& mask, const at::Tensor& extrinsics,
                      const geometry::CameraModel& camera);

}  // namespace colon3r::reliability::internal
