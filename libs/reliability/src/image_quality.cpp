#include "image_quality.hpp"

namespace colon3r::reliability::internal {

at::Tensor Luminance(const at::Tensor& images) {
  return 0.299 * images.select(1, 0) + 0.587 * images.select(1, 1) + 0.114 * images.select(1, 2);
}

ImageQuality ComputeImageQuality(const at::Tensor& grey, const ReliabilityOptions& options) {
  const int64_t s = grey.size(0);
  ImageQuality out;
  out.exposed_fraction =
      ((grey >= options.image_luminance_min) & (grey <= options.image_luminance_max))
          .to(grey.scalar_type())
          .mean({1, 2});
  // The 4-neighbour Laplacian over the valid region only: padding would invent edges at the
  // border of a blank frame.
  // Made where `grey` is, by fills: a host tensor's upload is refused inside a CUDA graph's
  // capture (adaptation::TeacherScorer). Row 1 and column 1 ones, the centre -4.
  at::Tensor kernel = at::zeros({3, 3}, grey.options());
  kernel.select(0, 1).fill_(1.0);
  kernel.select(1, 1).fill_(1.0);
  kernel.select(0, 1).select(0, 1).fill_(-4.0);
  kernel = kernel.view({1, 1, 3, 3});
  const at::Tensor laplacian = at::conv2d(grey.unsqueeze(1), kernel).reshape({s, -1});
  out.laplacian_variance = (laplacian - laplacian.mean(1, /*keepdim=*/true)).pow(2).mean(1);
  out.c_img = (out.exposed_fraction >= options.image_min_valid_fraction) &
              (out.laplacian_variance > options.image_min_laplacian_var);
  return out;
}

}  // namespace colon3r::reliability::internal
