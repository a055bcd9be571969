// Tensor files in the safetensors format (https://github.com/huggingface/safetensors):
//   [u64 little-endian N][N bytes of JSON header][raw little-endian data]
// The header maps each tensor name to {"dtype", "shape", "data_offsets": [begin, end]} (offsets
// relative to the data section) plus an optional "__metadata__" object of string -> string.
// This is the format of the official VGGT checkpoint, of Colon3R's own checkpoints and of every
// tensor file the CLI reads or writes. No LibTorch here: libs/tensor bridges to at::Tensor.
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "colon3r/core/status.hpp"

namespace colon3r {

enum class DType { kF64, kF32, kF16, kBF16, kI64, kI32, kU8, kBool };

// "F64", "F32", "F16", "BF16", "I64", "I32", "U8", "BOOL".
const char* DTypeName(DType dtype);
Result<DType> ParseDType(std::string_view name);
size_t DTypeSize(DType dtype);
bool IsFloating(DType dtype);

// Number of elements of `shape` (1 for a scalar, shape []).
int64_t NumElements(const std::vector<int64_t>& shape);
// "[2,3,4]".
std::string ShapeString(const std::vector<int64_t>& shape);

struct TensorInfo {
  std::string name;
  DType dtype;
  std::vector<int64_t> shape;
  uint64_t begin = 0;  // byte offsets into the data section
  uint64_t end = 0;
  int64_t numel() const { return NumElements(shape); }
};

// A tensor's bytes inside an open file (valid while the file is open).
struct TensorView {
  const TensorInfo* info = nullptr;
  const uint8_t* data = nullptr;
  size_t size_bytes() const { return info->end - info->begin; }
};

// A memory-mapped, validated safetensors file. Move-only; views die with it.
class SafetensorsFile {
 public:
  // Maps and validates the whole header: every tensor's dtype, shape and offsets, offsets
  // contiguous and covering the data section exactly. Errors (DataLoss / InvalidArgument / NotFound)
  // name the file, the tensor and the problem.
  static Result<SafetensorsFile> Open(const std::string& path);

  SafetensorsFile(SafetensorsFile&&) noexcept;
  SafetensorsFile& operator=(SafetensorsFile&&) noexcept;
  SafetensorsFile(const SafetensorsFile&) = delete;
  SafetensorsFile& operator=(const SafetensorsFile&) = delete;
  ~SafetensorsFile();

  const std::string& path() const { return path_; }
  // Tensor names in data-section order.
  std::vector<std::string> names() const;
  size_t size() const { return tensors_.size(); }
  bool Contains(const std::string& name) const { return index_.count(name) > 0; }
  // NotFound naming the file and the tensor when absent.
  Result<TensorView> Get(const std::string& name) const;
  const std::map<std::string, std::string>& metadata() const { return metadata_; }

 private:
  SafetensorsFile() = default;
  std::string path_;
  void* map_ = nullptr;
  size_t map_size_ = 0;
  const uint8_t* data_ = nullptr;  // start of the data section
  std::vector<TensorInfo> tensors_;
  std::map<std::string, size_t> index_;
  std::map<std::string, std::string> metadata_;
};

// Converts the elements of `src` to `dst` into `out` (numel * DTypeSize(dst) bytes).
// Floating <-> floating (F16/BF16 round to nearest even), integer/bool -> any, integer <->
// integer with a range check. Floating -> integer/bool is refused (InvalidArgument naming the
// tensor), as is an integer that does not fit the target.
Status ConvertTensor(const TensorView& src, DType dst, void* out);

// A tensor to write; `data` (numel * DTypeSize(dtype) bytes, little-endian, row-major) is borrowed.
struct TensorToWrite {
  std::string name;
  DType dtype;
  std::vector<int64_t> shape;
  const void* data;
};

// Writes a safetensors file atomically (temporary file + rename). Names must be unique and
// non-empty and not "__metadata__". Data are laid out by descending element size, then name,
// so every tensor is aligned to its element size.
Status WriteSafetensors(const std::string& path, const std::vector<TensorToWrite>& tensors,
                        const std::map<std::string, std::string>& metadata = {});

// IEEE half and bfloat16 <-> float (round to nearest even; NaN stays NaN).
float HalfToFloat(uint16_t h);
uint16_t FloatToHalf(float f);
float BFloat16ToFloat(uint16_t b);
uint16_t FloatToBFloat16(float f);

}  // namespace colon3r
