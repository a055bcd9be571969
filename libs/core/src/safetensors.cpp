#include "colon3r/core/safetensors.hpp"

#include <set>

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <limits>
#include <set>
#include <nlohmann/json.hpp>
#include <sstream>

#include "colon3r/core/file_util.hpp"

namespace colon3r {
namespace {

static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__, "safetensors data are little-endian");

// The reference implementation refuses headers above 100 MB; so do we.
constexpr uint64_t kMaxHeaderBytes = 100'000'000;

struct DTypeEntry {
  DType dtype;
  const char* name;
  size_t size;
};
constexpr DTypeEntry kDTypes[] = {
    {DType::kF64, "F64", 8}, {DType::kF32, "F32", 4}, {DType::kF16, "F16", 2},
    {DType::kBF16, "BF16", 2}, {DType::kI64, "I64", 8}, {DType::kI32, "I32", 4},
    {DType::kU8, "U8", 1},   {DType::kBool, "BOOL", 1}};

const DTypeEntry& Entry(DType dtype) {
  for (const auto& e : kDTypes) {
    if (e.dtype == dtype) return e;
  }
  return kDTypes[0];
}

uint32_t FloatBits(float f) {
  uint32_t u;
  std::memcpy(&u, &f, 4);
  return u;
}
float BitsFloat(uint32_t u) {
  float f;
  std::memcpy(&f, &u, 4);
  return f;
}

template <typename T>
T Load(const uint8_t* p) {
  T v;
  std::memcpy(&v, p, sizeof(T));
  return v;
}
template <typename T>
void Store(uint8_t* p, T v) {
  std::memcpy(p, &v, sizeof(T));
}

double LoadFloating(DType dtype, const uint8_t* p) {
  switch (dtype) {
    case DType::kF64: return Load<double>(p);
    case DType::kF32: return Load<float>(p);
    case DType::kF16: return HalfToFloat(Load<uint16_t>(p));
    case DType::kBF16: return BFloat16ToFloat(Load<uint16_t>(p));
    default: return 0;
  }
}

int64_t LoadInteger(DType dtype, const uint8_t* p) {
  switch (dtype) {
    case DType::kI64: return Load<int64_t>(p);
    case DType::kI32: return Load<int32_t>(p);
    case DType::kU8: return Load<uint8_t>(p);
    case DType::kBool: return Load<uint8_t>(p) != 0 ? 1 : 0;
    default: return 0;
  }
}

void StoreFloating(DType dtype, uint8_t* p, double v) {
  switch (dtype) {
    case DType::kF64: Store<double>(p, v); break;
    case DType::kF32: Store<float>(p, static_cast<float>(v)); break;
    case DType::kF16: Store<uint16_t>(p, FloatToHalf(static_cast<float>(v))); break;
    case DType::kBF16: Store<uint16_t>(p, FloatToBFloat16(static_cast<float>(v))); break;
    default: break;
  }
}

bool FitsInteger(DType dtype, int64_t v) {
  switch (dtype) {
    case DType::kI64: return true;
    case DType::kI32:
      return v >= std::numeric_limits<int32_t>::min() && v <= std::numeric_limits<int32_t>::max();
    case DType::kU8: return v >= 0 && v <= 255;
    case DType::kBool: return v == 0 || v == 1;
    default: return false;
  }
}

void StoreInteger(DType dtype, uint8_t* p, int64_t v) {
  switch (dtype) {
    case DType::kI64: Store<int64_t>(p, v); break;
    case DType::kI32: Store<int32_t>(p, static_cast<int32_t>(v)); break;
    case DType::kU8:
    case DType::kBool: Store<uint8_t>(p, static_cast<uint8_t>(v)); break;
    default: break;
  }
}

}  // namespace

const char* DTypeName(DType dtype) { return Entry(dtype).name; }
size_t DTypeSize(DType dtype) { return Entry(dtype).size; }
bool IsFloating(DType dtype) {
  return dtype == DType::kF64 || dtype == DType::kF32 || dtype == DType::kF16 ||
         dtype == DType::kBF16;
}

Result<DType> ParseDType(std::string_view name) {
  for (const auto& e : kDTypes) {
    if (name == e.name) return e.dtype;
  }
  return InvalidArgumentError("dtype '" + std::string(name) +
                              "': expected one of F64, F32, F16, BF16, I64, I32, U8, BOOL");
}

int64_t NumElements(const std::vector<int64_t>& shape) {
  int64_t n = 1;
  for (int64_t d : shape) n *= d;
  return n;
}

std::string ShapeString(const std::vector<int64_t>& shape) {
  std::ostringstream os;
  os << "[";
  for (size_t i = 0; i < shape.size(); ++i) os << (i ? "," : "") << shape[i];
  os << "]";
  return os.str();
}

float HalfToFloat(uint16_t h) {
  const uint32_t sign = static_cast<uint32_t>(h & 0x8000u) << 16;
  const uint32_t exponent = (h >> 10) & 0x1fu;
  uint32_t mantissa = h & 0x3ffu;
  if (exponent == 0x1f) return BitsFloat(sign | 0x7f800000u | (mantissa << 13));  // inf / NaN
  if (exponent == 0) {
    if (mantissa == 0) return BitsFloat(sign);
    // Subnormal: value = mantissa * 2^-24.
    const float magnitude = std::ldexp(static_cast<float>(mantissa), -24);
    return sign ? -magnitude : magnitude;
  }
  return BitsFloat(sign | ((exponent + 112) << 23) | (mantissa << 13));
}

uint16_t FloatToHalf(float f) {
  const uint32_t bits = FloatBits(f);
  const uint16_t sign = static_cast<uint16_t>((bits >> 16) & 0x8000u);
  const uint32_t abs_bits = bits & 0x7fffffffu;
  if (abs_bits >= 0x7f800000u) {  // inf or NaN
    return sign | 0x7c00u | (abs_bits > 0x7f800000u ? 0x200u : 0u);
  }
  const float a = BitsFloat(abs_bits);
  if (a >= 65520.0f) return sign | 0x7c00u;  // rounds to inf
  if (a < 6.103515625e-05f) {                 // subnormal half (or zero): units of 2^-24
    const float scaled = a * 16777216.0f;     // exact
    return sign | static_cast<uint16_t>(std::nearbyint(scaled));  // default mode: ties to even
  }
  // Normal: drop 13 mantissa bits with round-to-nearest-even.
  uint32_t rebased = abs_bits - (112u << 23);
  const uint32_t lsb = (rebased >> 13) & 1u;
  rebased += 0xfffu + lsb;
  return sign | static_cast<uint16_t>(rebased >> 13);
}

float BFloat16ToFloat(uint16_t b) { return BitsFloat(static_cast<uint32_t>(b) << 16); }

uint16_t FloatToBFloat16(float f) {
  const uint32_t bits = FloatBits(f);
  if ((bits & 0x7fffffffu) > 0x7f800000u) return static_cast<uint16_t>((bits >> 16) | 0x40u);
  const uint32_t lsb = (bits >> 16) & 1u;
  return static_cast<uint16_t>((bits + 0x7fffu + lsb) >> 16);
}

SafetensorsFile::SafetensorsFile(SafetensorsFile&& other) noexcept { *this = std::move(other); }

SafetensorsFile& SafetensorsFile::operator=(SafetensorsFile&& other) noexcept {
  if (this != &other) {
    if (map_ != nullptr) ::munmap(map_, map_size_);
    path_ = std::move(other.path_);
    map_ = std::exchange(other.map_, nullptr);
    map_size_ = std::exchange(other.map_size_, 0);
    data_ = std::exchange(other.data_, nullptr);
    tensors_ = std::move(other.tensors_);
    index_ = std::move(other.index_);
    metadata_ = std::move(other.metadata_);
  }
  return *this;
}

SafetensorsFile::~SafetensorsFile() {
  if (map_ != nullptr) ::munmap(map_, map_size_);
}

std::vector<std::string> SafetensorsFile::names() const {
  std::vector<std::string> out;
  out.reserve(tensors_.size());
  for (const auto& t : tensors_) out.push_back(t.name);
  return out;
}

Result<TensorView> SafetensorsFile::Get(const std::string& name) const {
  auto it = index_.find(name);
  if (it == index_.end()) {
    return NotFoundError(path_ + ": no tensor '" + name + "' (file has " +
                         std::to_string(tensors_.size()) + " tensors)");
  }
  const TensorInfo& info = tensors_[it->second];
  return TensorView{&info, data_ + info.begin};
}

namespace {

// The header's JSON object. JSON objects keep the last of duplicate keys, so a tensor named twice
// would be read as one: DataLoss, like invalid JSON or a non-object.
Result<nlohmann::json> ParseHeader(const uint8_t* begin, uint64_t size, const std::string& path) {
  nlohmann::json header;
  std::set<std::string> top_level_keys;
  std::string duplicate;
  try {
    header = nlohmann::json::parse(
        begin, begin + size,
        [&](int depth, nlohmann::json::parse_event_t event, nlohmann::json& parsed) {
          if (depth == 1 && event == nlohmann::json::parse_event_t::key &&
              !top_level_keys.insert(parsed.get<std::string>()).second && duplicate.empty()) {
            duplicate = parsed.get<std::string>();
          }
          return true;
        });
  } catch (const nlohmann::json::exception& e) {
    return DataLossError(path + ": header is not valid JSON: " + e.what());
  }
  if (!header.is_object()) return DataLossError(path + ": header is not a JSON object");
  if (!duplicate.empty()) {
    return DataLossError(path + ": header names tensor '" + duplicate + "' twice");
  }
  return header;
}

// The byte size of `info`'s dtype x shape, without overflow: a crafted shape must not wrap around
// to the span it claims.
Result<uint64_t> TensorBytes(const TensorInfo& info, uint64_t file_size, const std::string& where) {
  // An empty tensor's other dimensions must still multiply within int64 (no later element
  // count overflows); a non-empty one must fit the file.
  const bool empty = std::find(info.shape.begin(), info.shape.end(), 0) != info.shape.end();
  const uint64_t limit =
      empty ? static_cast<uint64_t>(std::numeric_limits<int64_t>::max()) : file_size;
  uint64_t expected = DTypeSize(info.dtype);
  for (const int64_t d : info.shape) {
    if (d == 0) continue;
    if (__builtin_mul_overflow(expected, static_cast<uint64_t>(d), &expected) ||
        expected > limit) {
      return DataLossError(where + ": shape " + ShapeString(info.shape) + " of " +
                           DTypeName(info.dtype) + " needs more bytes than the file's " +
                           std::to_string(file_size));
    }
  }
  if (empty) expected = 0;
  return expected;
}

// One tensor entry of the header, checked against the data section of `data_size` bytes.
Result<TensorInfo> ParseTensorEntry(const std::string& name, const nlohmann::json& entry,
                                    const std::string& path, uint64_t data_size,
                                    uint64_t file_size) {
  const std::string where = path + ": tensor '" + name + "'";
  if (!entry.is_object()) return DataLossError(where + ": header entry is not an object");
  if (!entry.contains("dtype") || !entry["dtype"].is_string()) {
    return DataLossError(where + ": missing string field 'dtype'");
  }
  TensorInfo info;
  info.name = name;
  auto dtype = ParseDType(entry["dtype"].get<std::string>());
  if (!dtype.ok()) return DataLossError(where + ": " + dtype.status().message());
  info.dtype = *dtype;
  if (!entry.contains("shape") || !entry["shape"].is_array()) {
    return DataLossError(where + ": missing array field 'shape'");
  }
  for (const auto& d : entry["shape"]) {
    if (!d.is_number_integer() || d.get<int64_t>() < 0) {
      return DataLossError(where + ": shape " + entry["shape"].dump() +
                           " must hold non-negative integers");
    }
    info.shape.push_back(d.get<int64_t>());
  }
  const auto& offsets = entry.contains("data_offsets") ? entry["data_offsets"] : nlohmann::json();
  if (!offsets.is_array() || offsets.size() != 2 || !offsets[0].is_number_unsigned() ||
      !offsets[1].is_number_unsigned()) {
    return DataLossError(where + ": 'data_offsets' must be [begin, end] of non-negative integers");
  }
  info.begin = offsets[0].get<uint64_t>();
  info.end = offsets[1].get<uint64_t>();
  if (info.begin > info.end) {
    return DataLossError(where + ": data_offsets [" + std::to_string(info.begin) + "," +
                         std::to_string(info.end) + "] end before they begin");
  }
  ASSIGN_OR_RETURN(const uint64_t expected, TensorBytes(info, file_size, where));
  if (info.end - info.begin != expected) {
    return DataLossError(where + ": data_offsets span " + std::to_string(info.end - info.begin) +
                         " bytes but " + DTypeName(info.dtype) + " " + ShapeString(info.shape) +
                         " needs " + std::to_string(expected));
  }
  if (info.end > data_size) {
    return DataLossError(where + ": truncated: its data end at byte " +
                         std::to_string(info.end) + " of the data section, which has only " +
                         std::to_string(data_size));
  }
  return info;
}

// The tensors, sorted by offset, tile the data section without gap or overlap.
Status CheckTiling(const std::vector<TensorInfo>& tensors, const std::string& path,
                   uint64_t data_size) {
  uint64_t cursor = 0;
  const TensorInfo* previous = nullptr;
  for (const TensorInfo& t : tensors) {
    if (t.begin != cursor) {
      return DataLossError(path + ": tensor '" + t.name + "' begins at byte " +
                           std::to_string(t.begin) + " but " +
                           (previous ? "tensor '" + previous->name + "' ends" : "the data begin") +
                           " at " + std::to_string(cursor) +
                           (t.begin < cursor ? " (overlap)" : " (gap)"));
    }
    cursor = t.end;
    previous = &t;
  }
  if (cursor != data_size) {
    return DataLossError(path + ": data section has " + std::to_string(data_size) +
                         " bytes but the tensors cover " + std::to_string(cursor));
  }
  return OkStatus();
}

}  // namespace

Result<SafetensorsFile> SafetensorsFile::Open(const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) {
    if (errno == ENOENT) return NotFoundError(path + ": no such file");
    return IoError(path + ": cannot open", errno);
  }
  struct stat st {};
  if (::fstat(fd, &st) != 0) {
    const int e = errno;
    ::close(fd);
    return IoError(path + ": cannot stat", e);
  }
  const size_t file_size = static_cast<size_t>(st.st_size);
  if (file_size < 8) {
    ::close(fd);
    return DataLossError(path + ": truncated: " + std::to_string(file_size) +
                         " bytes, but a safetensors file starts with an 8-byte header length");
  }
  void* map = ::mmap(nullptr, file_size, PROT_READ, MAP_PRIVATE, fd, 0);
  const int map_errno = errno;
  ::close(fd);
  if (map == MAP_FAILED) return IoError(path + ": mmap failed", map_errno);

  SafetensorsFile file;
  file.path_ = path;
  file.map_ = map;
  file.map_size_ = file_size;
  const auto* bytes = static_cast<const uint8_t*>(map);
  const uint64_t header_size = Load<uint64_t>(bytes);
  if (header_size > kMaxHeaderBytes) {
    return DataLossError(path + ": header length " + std::to_string(header_size) +
                         " exceeds the 100 MB limit (not a safetensors file?)");
  }
  if (header_size > file_size - 8) {
    return DataLossError(path + ": truncated: header length " + std::to_string(header_size) +
                         " but only " + std::to_string(file_size - 8) + " bytes follow it");
  }
  const uint64_t data_size = file_size - 8 - header_size;
  file.data_ = bytes + 8 + header_size;

  ASSIGN_OR_RETURN(const nlohmann::json header, ParseHeader(bytes + 8, header_size, path));
  for (auto it = header.begin(); it != header.end(); ++it) {
    const std::string& name = it.key();
    const nlohmann::json& entry = it.value();
    if (name == "__metadata__") {
      if (!entry.is_object()) return DataLossError(path + ": __metadata__ is not an object");
      for (auto m = entry.begin(); m != entry.end(); ++m) {
        if (!m.value().is_string()) {
          return DataLossError(path + ": __metadata__['" + m.key() + "'] is not a string");
        }
        file.metadata_[m.key()] = m.value().get<std::string>();
      }
      continue;
    }
    ASSIGN_OR_RETURN(TensorInfo info, ParseTensorEntry(name, entry, path, data_size, file_size));
    file.tensors_.push_back(std::move(info));
  }
  std::sort(file.tensors_.begin(), file.tensors_.end(),
            [](const TensorInfo& a, const TensorInfo& b) {
              return a.begin != b.begin ? a.begin < b.begin : a.end < b.end;
            });
  RETURN_IF_ERROR(CheckTiling(file.tensors_, path, data_size));
  for (size_t i = 0; i < file.tensors_.size(); ++i) file.index_[file.tensors_[i].name] = i;
  return file;
}

Status ConvertTensor(const TensorView& src, DType dst, void* out) {
  const TensorInfo& info = *src.info;
  const int64_t n = info.numel();
  const size_t in_size = DTypeSize(info.dtype);
  const size_t out_size = DTypeSize(dst);
  auto* o = static_cast<uint8_t*>(out);
  const uint8_t* in = src.data;
  if (info.dtype == dst) {
    std::memcpy(o, in, static_cast<size_t>(n) * in_size);
    return OkStatus();
  }
  const bool from_float = IsFloating(info.dtype);
  const bool to_float = IsFloating(dst);
  if (from_float && !to_float) {
    return InvalidArgumentError("tensor '" + info.name + "': refusing lossy conversion from " +
                                DTypeName(info.dtype) + " to " + DTypeName(dst));
  }
  for (int64_t i = 0; i < n; ++i) {
    const uint8_t* p = in + static_cast<size_t>(i) * in_size;
    uint8_t* q = o + static_cast<size_t>(i) * out_size;
    if (from_float) {
      StoreFloating(dst, q, LoadFloating(info.dtype, p));
    } else {
      const int64_t v = LoadInteger(info.dtype, p);
      if (to_float) {
        StoreFloating(dst, q, static_cast<double>(v));
      } else {
        if (!FitsInteger(dst, v)) {
          return InvalidArgumentError("tensor '" + info.name + "': element " + std::to_string(i) +
                                      " = " + std::to_string(v) + " does not fit " +
                                      DTypeName(dst));
        }
        StoreInteger(dst, q, v);
      }
    }
  }
  return OkStatus();
}

Status WriteSafetensors(const std::string& path, const std::vector<TensorToWrite>& tensors,
                        const std::map<std::string, std::string>& metadata) {
  std::vector<const TensorToWrite*> order;
  for (const TensorToWrite& t : tensors) {
    if (t.name.empty() || t.name == "__metadata__") {
      return InvalidArgumentError(path + ": invalid tensor name '" + t.name + "'");
    }
    for (int64_t d : t.shape) {
      if (d < 0) {
        return InvalidArgumentError(path + ": tensor '" + t.name + "' has negative shape " +
                                    ShapeString(t.shape));
      }
    }
    order.push_back(&t);
  }
  std::sort(order.begin(), order.end(), [](const TensorToWrite* a, const TensorToWrite* b) {
    const size_t sa = DTypeSize(a->dtype), sb = DTypeSize(b->dtype);
    return sa != sb ? sa > sb : a->name < b->name;
  });
  nlohmann::json header = nlohmann::json::object();
  uint64_t offset = 0;
  for (const TensorToWrite* t : order) {
    if (header.contains(t->name)) {
      return InvalidArgumentError(path + ": tensor name '" + t->name + "' given twice");
    }
    const uint64_t bytes = static_cast<uint64_t>(NumElements(t->shape)) * DTypeSize(t->dtype);
    header[t->name] = {{"dtype", DTypeName(t->dtype)},
                       {"shape", t->shape},
                       {"data_offsets", {offset, offset + bytes}}};
    offset += bytes;
  }
  if (!metadata.empty()) header["__metadata__"] = metadata;
  std::string text = header.dump();
  while ((8 + text.size()) % 8 != 0) text.push_back(' ');  // align the data section
  return WriteFileAtomically(path, [&](FileWriter& w) -> Status {
    const uint64_t n = text.size();
    RETURN_IF_ERROR(w.Write(&n, 8));
    RETURN_IF_ERROR(w.Write(text));
    for (const TensorToWrite* t : order) {
      const size_t bytes = static_cast<size_t>(NumElements(t->shape)) * DTypeSize(t->dtype);
      if (bytes > 0) RETURN_IF_ERROR(w.Write(t->data, bytes));
    }
    return OkStatus();
  });
}

}  // namespace colon3r
