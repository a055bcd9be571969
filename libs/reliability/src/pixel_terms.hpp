// Building blocks of the per-pixel terms of METHOD.md §5 (Eq. 11) that are more than one formula.
#pragma once

#include <ATen/ATen.h>

#include "colon3r/core/status.hpp"
#include "colon3r/geometry/camera_models.hpp"
#include "colon3r/geometry/cross_view.hpp"
#include "colon3r/reliability/options.hpp"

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

// What the per-pair pixel terms of a window are computed from; ComputeTeacherReliability
// prepares it once (in the depth's dtype and device) for either path below.
struct PairPixelInputs {
  at::Tensor depth;        // [S,H,W] teacher depth
  at::Tensor depth_ok;     // [S,H,W] bool: finite and > 0
  at::Tensor conf;         // [S,H,W] depth confidence, or undefined
  at::Tensor conf_median;  // [S] FrameMedian of conf (with conf)
  at::Tensor rgb;          // [S,3,H,W]
  at::Tensor grey;         // [S,H,W] luminance of rgb
  at::Tensor extrinsics;   // [S,3,4]
  at::Tensor points;       // [S,H,W,3] camera points, NaN where the depth is invalid
  at::Tensor normals;      // [S,H,W,3] SurfaceNormals(points)
  geometry::PairIndex pairs;  // AllDirectedPairs, on the depth's device
  at::Tensor relative;        // [P,3,4] T_j T_i^-1
  const geometry::CameraModel* camera = nullptr;
};

// The per-pair pixel outputs of METHOD.md §5: the transfer (Eq. 7) [P,H,W,2] / [P,H,W], the
// mask m, the terms of Eq. 11 with w_pix, the cycle error e, and `consistent` (m with a relative
// depth error < geo_depth_rel and e < geo_fb_px: the pixels rho_geo counts), each [P,H,W].
struct PairPixelTerms {
  at::Tensor pixels, transferred_depth, target_depth, mask;
  at::Tensor eta_conf, eta_dep, eta_cyc, eta_vis, eta_app, w_pix, cycle_error, consistent;
};

// The operator path, for every camera model: geometry::TransferAllPairs, CrossViewMask and
// ~600 tensor operators over [P,H,W] tensors.
Result<PairPixelTerms> OperatorPairPixels(const PairPixelInputs& in,
                                          const ReliabilityOptions& options);

// The one-pass path of pair_pixels.hpp (pair_pixels.cpp): one CUDA kernel, or one CPU loop over
// the threads of at::parallel_for. FusedPairPixelsApply says whether it takes this window: the
// switch on (SetFusedPairPixels), a pinhole camera, float32 or float64, and for CUDA tensors a
// CUDA build. Errors: InvalidArgument for intrinsics of other than S frames; Internal for a
// failed kernel launch.
bool FusedPairPixelsApply(const PairPixelInputs& in);
Result<PairPixelTerms> FusedPairPixels(const PairPixelInputs& in,
                                       const ReliabilityOptions& options);

}  // namespace colon3r::reliability::internal
