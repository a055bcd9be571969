// Private helpers of colon3r::geometry for shape checks and messages.
#pragma once

#include <ATen/ATen.h>

#include <sstream>
#include <string>
#include <vector>

namespace colon3r::geometry::internal {

// "[2,3,4]" (or "undefined").
inline std::string ShapeString(const at::Tensor& t) {
  if (!t.defined()) return "undefined";
  std::ostringstream os;
  os << "[";
  for (int64_t d = 0; d < t.dim(); ++d) os << (d ? "," : "") << t.size(d);
  os << "]";
  return os.str();
}

// Shape [n, 1, ..., 1] with `rank` entries, for broadcasting a per-row value.
inline std::vector<int64_t> RowShape(int64_t n, int64_t rank) {
  std::vector<int64_t> shape(static_cast<size_t>(rank), 1);
  shape[0] = n;
  return shape;
}

}  // namespace colon3r::geometry::internal
