#include "tensor_checks.hpp"

#include <sstream>

namespace colon3r::reliability::internal {

std::string ShapeString(at::IntArrayRef sizes) {
  std::ostringstream os;
  os << '[';
  for (size_t i = 0; i < sizes.size(); ++i) os << (i ? "," : "") << sizes[i];
  os << ']';
  return os.str();
}

std::string ShapeString(const at::Tensor& tensor) {
  return tensor.defined() ? ShapeString(tensor.sizes()) : "undefined";
}

Status CheckFloatTensor(const std::string& where, const at::Tensor& tensor, const std::string& name,
                        at::IntArrayRef sizes, const std::string& pattern,
                        const std::string& context) {
  if (!tensor.defined() || tensor.sizes() != sizes) {
    return InvalidArgumentError(where + ": " + name + " has shape " + ShapeString(tensor) +
                                ", expected " + pattern + " = " + ShapeString(sizes) +
                                (context.empty() ? "" : " " + context));
  }
  if (tensor.scalar_type() != at::kFloat && tensor.scalar_type() != at::kDouble) {
    return InvalidArgumentError(where + ": " + name + " has dtype " +
                                std::string(c10::toString(tensor.scalar_type())) +
                                ", expected float32 or float64");
  }
  return OkStatus();
}

}  // namespace colon3r::reliability::internal
