// Shape checks shared by the metric functions; every message names the function, the tensor, the
// shape seen and the shape expected.
#pragma once

#include <ATen/ATen.h>

#include <string>

#include "colon3r/core/status.hpp"

namespace colon3r::metrics::internal {

// "[2,3,4]".
std::string ShapeOf(const at::Tensor& tensor);

// InvalidArgument "<where>: <name> is undefined, expected <pattern>" when undefined, and
// "<where>: <name> has shape [..], expected <pattern>" when its rank is not `rank`.
Status CheckRank(const std::string& where, const at::Tensor& tensor, const std::string& name,
                 int64_t rank, const std::string& pattern);

// InvalidArgument "<where>: <name> has shape [..], expected [..] <context>" (e.g. "like
// pred_depth") unless tensor.sizes() == sizes.
Status CheckSizes(const std::string& where, const at::Tensor& tensor, const std::string& name,
                  at::IntArrayRef sizes, const std::string& context);

// A ground-truth mask as a bool tensor of `sizes` (non-zero = valid), or all-true when undefined.
// InvalidArgument for a floating mask or a shape other than `sizes`.
Result<at::Tensor> ValidMask(const std::string& where, const at::Tensor& mask,
                             const std::string& name, at::IntArrayRef sizes,
                             const std::string& context);

}  // namespace colon3r::metrics::internal
