// The in-vivo consistency metric of METHOD.md §6: the unweighted cross-view depth residual CV of a
// predicted window, which needs no ground truth.
#pragma once

#include <ATen/ATen.h>

#include <cstdint>

#include "colon3r/core/status.hpp"
#include "colon3r/geometry/camera_models.hpp"
#include "colon3r/geometry/cross_view.hpp"

namespace colon3r::metrics {

struct CrossViewResidualOptions {
  double border = 1.0;                  // pixels of margin for u' (METHOD.md §5, mask m)
  geometry::CrossViewMaskOptions mask;  // occlusion ratio and specular thresholds of m
};

struct CrossViewResidual {
  double cv = 0;       // mean |r| over the masked pixels of all pairs (depth unit)
  int64_t pixels = 0;  // number of (pair, pixel) terms with m = 1
  int64_t pairs = 0;   // S (S - 1) directed pairs
};

// CV = mean over all directed pairs (i, j), i != j, and pixels u with m = 1 of
//   |r| = | D_j(u') - d~ |,   (u', d~) = Pi_j(T_j T_i^-1 D_i(u) K_i^-1 [u;1])      (Eqs. 6-7)
// i.e. the L_cv residual of Eq. 5 with w = m only (no reliability weights), where every quantity
// (D, T, K) is the prediction's own: D_j(u') is bilinearly sampled from the predicted depth of
// frame j and d~ is transferred from the predicted depth of frame i. m is geometry::CrossViewMask
// (in view with `border`, finite positive depths, not occluded, not specular when images are
// given).
//
//   depth      [S,H,W]   predicted camera-axis depth
//   extrinsics [S,3,4]   predicted world-to-camera poses
//   intrinsics [S,3,3]   pinhole K per frame (pixels, centre of pixel (0,0) at (0,0))
//   images     [S,3,H,W] RGB in [0,1] for the specular part of m; undefined = no specular test
//
// Computed in float64. Errors: InvalidArgument naming the tensor and the expected shape for shape
// mismatches or S < 2; InvalidArgument when no pixel of any pair passes the mask.
Result<CrossViewResidual> ComputeCrossViewResidual(const at::Tensor& depth,
                                                   const at::Tensor& extrinsics,
                                                   const at::Tensor& intrinsics,
                                                   const at::Tensor& images = at::Tensor(),
                                                   const CrossViewResidualOptions& options = {});

// The same with any camera model (e.g. geometry::ScaramuzzaCamera for C3VD); the model's
// width/height must match depth's W/H.
Result<CrossViewResidual> ComputeCrossViewResidual(const at::Tensor& depth,
                                                   const at::Tensor& extrinsics,
                                                   const geometry::CameraModel& camera,
                                                   const at::Tensor& images = at::Tensor(),
                                                   const CrossViewResidualOptions& options = {});

}  // namespace colon3r::metrics
