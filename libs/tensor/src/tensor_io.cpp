#include "colon3r/tensor/tensor_io.hpp"

#include <cstring>

namespace colon3r {

Result<at::ScalarType> ToScalarType(DType dtype) {
  switch (dtype) {
    case DType::kF64: return at::kDouble;
    case DType::kF32: return at::kFloat;
    case DType::kF16: return at::kHalf;
    case DType::kBF16: return at::kBFloat16;
    case DType::kI64: return at::kLong;
    case DType::kI32: return at::kInt;
    case DType::kU8: return at::kByte;
    case DType::kBool: return at::kBool;
  }
  return InvalidArgumentError("unknown DType");
}

Result<DType> ToDType(at::ScalarType type) {
  switch (type) {
    case at::kDouble: return DType::kF64;
    case at::kFloat: return DType::kF32;
    case at::kHalf: return DType::kF16;
    case at::kBFloat16: return DType::kBF16;
    case at::kLong: return DType::kI64;
    case at::kInt: return DType::kI32;
    case at::kByte: return DType::kU8;
    case at::kBool: return DType::kBool;
    default:
      return InvalidArgumentError(std::string("scalar type ") + c10::toString(type) +
                                  " has no safetensors dtype here");
  }
}

Result<at::Tensor> ToTensor(const TensorView& view, std::optional<DType> as) {
  const DType target = as.value_or(view.info->dtype);
  ASSIGN_OR_RETURN(at::ScalarType type, ToScalarType(target));
  at::Tensor out = at::empty(view.info->shape, at::TensorOptions().dtype(type));
  if (view.info->numel() > 0) RETURN_IF_ERROR(ConvertTensor(view, target, out.data_ptr()));
  return out;
}

Result<at::Tensor> ReadTensor(const SafetensorsFile& file, const std::string& name,
                              std::optional<DType> as, int expected_rank) {
  ASSIGN_OR_RETURN(TensorView view, file.Get(name));
  if (expected_rank >= 0 && static_cast<int>(view.info->shape.size()) != expected_rank) {
    return InvalidArgumentError(file.path() + ": tensor '" + name + "' has shape " +
                                ShapeString(view.info->shape) + ", expected rank " +
                                std::to_string(expected_rank));
  }
  auto tensor = ToTensor(view, as);
  if (!tensor.ok()) return tensor.status().WithContext(file.path());
  return tensor;
}

Result<std::map<std::string, at::Tensor>> ReadSafetensorsFile(const std::string& path,
                                                              std::optional<DType> as) {
  ASSIGN_OR_RETURN(SafetensorsFile file, SafetensorsFile::Open(path));
  std::map<std::string, at::Tensor> out;
  for (const std::string& name : file.names()) {
    ASSIGN_OR_RETURN(out[name], ReadTensor(file, name, as));
  }
  return out;
}

Status WriteSafetensorsFile(const std::string& path,
                            const std::vector<std::pair<std::string, at::Tensor>>& tensors,
                            const std::map<std::string, std::string>& metadata) {
  std::vector<at::Tensor> keep;  // contiguous CPU copies outlive the write
  std::vector<TensorToWrite> to_write;
  keep.reserve(tensors.size());
  for (const auto& [name, tensor] : tensors) {
    if (!tensor.defined()) return InvalidArgumentError(path + ": tensor '" + name + "' is undefined");
    auto dtype = ToDType(tensor.scalar_type());
    if (!dtype.ok()) return dtype.status().WithContext(path + ": tensor '" + name + "'");
    keep.push_back(tensor.detach().to(at::kCPU).contiguous());
    const at::Tensor& t = keep.back();
    to_write.push_back({name, *dtype, t.sizes().vec(), t.data_ptr()});
  }
  return WriteSafetensors(path, to_write, metadata);
}

}  // namespace colon3r
