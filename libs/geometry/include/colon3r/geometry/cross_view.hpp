// Cross-view transfer of METHOD.md §4 (Eq. 7) for all directed pairs (i, j), i != j, of a window,
// and bilinear sampling of depth maps at projected pixels.
#pragma once

#include <ATen/ATen.h>

#include "colon3r/geometry/camera_models.hpp"

namespace colon3r::geometry {

// All P = S(S-1) directed pairs in the order (0,1), (0,2), ..., (0,S-1), (1,0), (1,2), ...
struct PairIndex {
  at::Tensor src;  // [P] int64, i
  at::Tensor dst;  // [P] int64, j
};
PairIndex AllDirectedPairs(int64_t frames);

struct CrossViewTransfer {
  PairIndex pairs;
  at::Tensor pixels;  // [P,H,W,2] u' = Pi_j(T_j T_i^-1 D_i(u) K_i^-1 [u;1]) (Eq. 7)
  at::Tensor depth;   // [P,H,W]   transferred depth d~ = z(X_j)
  // [P,H,W] bool: D_i(u) finite and > 0, X_j projects validly (z > 0, model domain) and u'
  // lies inside the image with `border` pixels of margin (so bilinear sampling is defined).
  at::Tensor valid;
};

// depth [S,H,W] (camera-axis), extrinsics [S,3,4] world-to-camera, camera for the S frames.
// Differentiable with respect to depth and extrinsics (used with detached teacher values).
// InvalidArgument naming the tensor when shapes disagree.
Result<CrossViewTransfer> TransferAllPairs(const at::Tensor& depth, const at::Tensor& extrinsics,
                                           const CameraModel& camera, double border = 1.0);

// Bilinear sample of maps [N,H,W] at pixels [N,...,2] (u, v) -> [N,...]; align-corners pixel
// convention (pixel centres at integer coordinates), zero outside. Differentiable with respect to
// `maps` (and pixels).
at::Tensor SampleBilinear(const at::Tensor& maps, const at::Tensor& pixels);

}  // namespace colon3r::geometry

namespace colon3r::geometry {

// Specular pixels of images [S,3,H,W] (RGB in [0,1]) -> [S,H,W] bool: luminance
// Y = 0.299 R + 0.587 G + 0.114 B above `luminance` and HSV saturation (max-min)/max below
// `saturation` (METHOD.md §5, mask m).
at::Tensor SpecularMask(const at::Tensor& images, double luminance = 0.92,
                        double saturation = 0.15);

struct CrossViewMaskOptions {
  double occlusion_ratio = 1.1;  // occluded when d~ > ratio * D_j(u')
  double specular_luminance = 0.92;
  double specular_saturation = 0.15;
};

// The binary mask m of METHOD.md §5 for every pair: transfer valid (in view with the transfer's
// border, D_i(u) > 0 and finite), D_j(u') = `sampled_target_depth` [P,H,W] finite and > 0, not
// occluded, and (when `images` [S,3,H,W] is defined) neither u in i nor round(u') in j specular.
at::Tensor CrossViewMask(const CrossViewTransfer& transfer, const at::Tensor& sampled_target_depth,
                         const at::Tensor& images, const CrossViewMaskOptions& options = {});

}  // namespace colon3r::geometry
