#pragma once
// Tensors in one another's memory layout, for LibTorch's multi-tensor (_foreach_) operators:
// their CUDA fast path (a few kernels for a whole list) needs every pair of tensors to have the
// same strides; a single mismatched pair (a channels-last weight next to its contiguous
// gradient) sends the whole list through one kernel per tensor.
#include <ATen/ATen.h>

namespace colon3r {

// `t` itself when it has `like`'s strides, else a copy of `t` laid out as `like` (same values).
inline at::Tensor InLayoutOf(const at::Tensor& t, const at::Tensor& like) {
  if (!t.defined() || !like.defined() || t.strides() == like.strides()) return t;
  at::Tensor out = at::empty_like(like, t.options());
  out.copy_(t);
  return out;
}

}  // namespace colon3r
