// Shape and dtype checks at the public boundary of colon3r::reliability; every message names the
// function, the tensor, what was seen and what was expected.
#pragma once

#include <ATen/ATen.h>

#include <string>
#include <vector>

#include "colon3r/core/status.hpp"

namespace colon3r::reliability::internal {

// "[2,3,4]" (or "undefined").
std::string ShapeString(const at::Tensor& tensor);
std::string ShapeString(at::IntArrayRef sizes);

// InvalidArgument "<where>: <name> has shape <seen>, expected <pattern> = <sizes> <context>"
// unless `tensor` is defined with exactly `sizes`, and
// "<where>: <name> has dtype <seen>, expected float32 or float64" for other dtypes.
Status CheckFloatTensor(const std::string& where, const at::Tensor& tensor, const std::string& name,
                        at::IntArrayRef sizes, const std::string& pattern,
                        const std::string& context);

}  // namespace colon3r::reliability::internal
