#include "colon3r/tensor/medians.hpp"

#include <c10/core/GradMode.h>

#include <limits>

#include "colon3r/core/check.hpp"

namespace colon3r {

at::Tensor RowNanMedians(const at::Tensor& values) {
  COLON3R_CHECK(values.defined() && values.dim() == 2 && values.is_floating_point())
      << "RowNanMedians: expected a floating [R, N] tensor";
  if (values.size(1) == 0) {
    return at::full({values.size(0)}, std::numeric_limits<double>::quiet_NaN(),
                    values.options().requires_grad(false));
  }
  at::Tensor position;
  {
    c10::NoGradGuard no_grad;
    // An ascending sort puts NaN last: the row's count-th smallest entries are its non-NaN ones.
    const at::Tensor count = (~at::isnan(values)).sum(1, /*keepdim=*/true);
    position = ((count - 1).clamp_min(0)).div(2, "floor");
  }
  const at::Tensor sorted = std::get<0>(at::sort(values, /*dim=*/1));
  return sorted.gather(1, position).squeeze(1);
}

}  // namespace colon3r
