// at::Tensor <-> safetensors files and DType <-> at::ScalarType.
#pragma once

#include <ATen/ATen.h>

#include <map>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "colon3r/core/safetensors.hpp"
#include "colon3r/core/status.hpp"

namespace colon3r {

Result<at::ScalarType> ToScalarType(DType dtype);
Result<DType> ToDType(at::ScalarType type);

// Copies a tensor out of an open file into a CPU at::Tensor, converted to `as` when given
// (conversions as ConvertTensor; F16/BF16 etc. natively).
Result<at::Tensor> ToTensor(const TensorView& view, std::optional<DType> as = std::nullopt);

// Reads `name` from `file`, converting to `as`; checks the rank when `expected_rank` >= 0, with an
// error naming the file, the tensor, its shape and the expected rank.
Result<at::Tensor> ReadTensor(const SafetensorsFile& file, const std::string& name,
                              std::optional<DType> as = std::nullopt, int expected_rank = -1);

// Every tensor of the file at `path`.
Result<std::map<std::string, at::Tensor>> ReadSafetensorsFile(
    const std::string& path, std::optional<DType> as = std::nullopt);

// Writes tensors (any device, any layout: made contiguous on the CPU) atomically.
Status WriteSafetensorsFile(const std::string& path,
                            const std::vector<std::pair<std::string, at::Tensor>>& tensors,
                            const std::map<std::string, std::string>& metadata = {});

}  // namespace colon3r
