#include "tensor_checks.hpp"

#include <sstream>

namespace colon3r::metrics::internal {
namespace {

std::string SizesString(at::IntArrayRef sizes) {
  std::ostringstream os;
  os << '[';
  for (size_t i = 0; i < sizes.size(); ++i) os << (i ? "," : "") << sizes[i];
  os << ']';
  return os.str();
}

}  // namespace

std::string ShapeOf(const at::Tensor& tensor) {
  return tensor.defined() ? SizesString(tensor.sizes()) : "undefined";
}

Status CheckRank(const std::string& where, const at::Tensor& tensor, const std::string& name,
                 int64_t rank, const std::string& pattern) {
  if (!tensor.defined()) {
    return InvalidArgumentError(where + ": " + name + " is undefined, expected " + pattern);
  }
  if (tensor.dim() != rank) {
    return InvalidArgumentError(where + ": " + name + " has shape " + ShapeOf(tensor) +
                                ", expected " + pattern);
  }
  return OkStatus();
}

Status CheckSizes(const std::string& where, const at::Tensor& tensor, const std::string& name,
                  at::IntArrayRef sizes, const std::string& context) {
  if (!tensor.defined() || tensor.sizes() != sizes) {
    return InvalidArgumentError(where + ": " + name + " has shape " + ShapeOf(tensor) +
                                ", expected " + SizesString(sizes) + " " + context);
  }
  return OkStatus();
}

Result<at::Tensor> ValidMask(const std::string& where, const at::Tensor& mask,
                             const std::string& name, at::IntArrayRef sizes,
                             const std::string& context) {
  if (!mask.defined()) return at::ones(sizes, at::TensorOptions().dtype(at::kBool));
  RETURN_IF_ERROR(CheckSizes(where, mask, name, sizes, context));
  if (at::isFloatingType(mask.scalar_type()) || at::isComplexType(mask.scalar_type())) {
    return InvalidArgumentError(where + ": " + name + " has dtype " +
                                std::string(c10::toString(mask.scalar_type())) +
                                ", expected bool or an integer type (non-zero = valid)");
  }
  return mask.to(at::kCPU) != 0;
}

}  // namespace colon3r::metrics::internal
