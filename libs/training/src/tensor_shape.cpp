#include "tensor_shape.hpp"

#include <sstream>

namespace colon3r::training::internal {
namespace {

std::string ExpectedString(const std::vector<int64_t>& expected) {
  std::ostringstream os;
  os << '[';
  for (size_t i = 0; i < expected.size(); ++i) {
    if (i > 0) os << ',';
    if (expected[i] < 0) {
      os << '*';
    } else {
      os << expected[i];
    }
  }
  os << ']';
  return os.str();
}

}  // namespace

std::string ShapeString(at::IntArrayRef sizes) {
  return ExpectedString(std::vector<int64_t>(sizes.begin(), sizes.end()));
}

Status CheckShape(const at::Tensor& tensor, const std::string& name, const std::string& pattern,
                  const std::vector<int64_t>& expected) {
  const std::string head =
      name + ": expected shape " + pattern + " = " + ExpectedString(expected) + ", got ";
  if (!tensor.defined()) return InvalidArgumentError(head + "an undefined tensor");
  bool match = tensor.dim() == static_cast<int64_t>(expected.size());
  for (int64_t i = 0; match && i < tensor.dim(); ++i) {
    match = expected[i] < 0 || tensor.size(i) == expected[i];
  }
  if (!match) return InvalidArgumentError(head + ShapeString(tensor.sizes()));
  return OkStatus();
}

Status CheckFloating(const at::Tensor& tensor, const std::string& name) {
  if (!at::isFloatingType(tensor.scalar_type())) {
    return InvalidArgumentError(name + ": expected a floating dtype, got " +
                                std::string(c10::toString(tensor.scalar_type())));
  }
  return OkStatus();
}

}  // namespace colon3r::training::internal
