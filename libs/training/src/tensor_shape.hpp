// Private to colon3r::training: shape checks whose errors name the tensor and the shape expected.
#pragma once

#include <ATen/ATen.h>

#include <cstdint>
#include <string>
#include <vector>

#include "colon3r/core/status.hpp"

namespace colon3r::training::internal {

// "[1,3,126,126,1]".
std::string ShapeString(at::IntArrayRef sizes);

// OK when `tensor` is defined and its sizes equal `expected`, where an entry < 0 matches any
// size. Otherwise InvalidArgument
//   "<name>: expected shape <pattern> = [1,3,126,126,1], got [1,3,126,126]"
// (or "... got an undefined tensor"); wildcard entries print as '*'.
Status CheckShape(const at::Tensor& tensor, const std::string& name, const std::string& pattern,
                  const std::vector<int64_t>& expected);

// OK when `tensor` has a floating dtype, else InvalidArgument naming it and its dtype.
Status CheckFloating(const at::Tensor& tensor, const std::string& name);

}  // namespace colon3r::training::internal
