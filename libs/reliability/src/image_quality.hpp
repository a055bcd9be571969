// Frame-level image terms of METHOD.md §5: grey values and the C_img test of w_seq.
#pragma once

#include <ATen/ATen.h>

#include "colon3r/reliability/options.hpp"

namespace colon3r::reliability::internal {

// images [S,3,H,W] RGB -> grey values [S,H,W]: luminance Y = 0.299 R + 0.587 G + 0.114 B (the
// luminance of geometry::SpecularMask).
at::Tensor Luminance(const at::Tensor& images);

struct ImageQuality {
  at::Tensor exposed_fraction;    // [S] fraction of pixels with luminance in the C_img range
  at::Tensor laplacian_variance;  // [S] population variance of the 3x3 Laplacian (valid region)
  at::Tensor c_img;               // [S] bool
};

// grey [S,H,W] with H, W >= 3.
ImageQuality ComputeImageQuality(const at::Tensor& grey, const ReliabilityOptions& options);

}  // namespace colon3r::reliability::internal
