// Medians of many rows at once, by one segmented sort. at::nanmedian along a dimension runs one
// thread block per row on CUDA (an 8-frame 518 x 518 window: two calls of 1.5 ms each, half of
// the reliability's kernel time, PERF.md), and a per-row masked_select + median reads the device
// once per row (the selection's size); a sort of the whole [R, N] block uses every SM and needs no
// read.
#pragma once

#include <ATen/ATen.h>

namespace colon3r {

// Per-row median of `values` [R, N] over the entries that are not NaN -> [R] in values' dtype:
// the lower of the two middle values for an even count (as at::median and at::nanmedian), NaN for
// a row without any. Equal to at::nanmedian(values, 1) value for value; differentiable in
// `values` (the gradient goes to the chosen entry; among equal entries to one of them).
at::Tensor RowNanMedians(const at::Tensor& values);

}  // namespace colon3r
