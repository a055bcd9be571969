// Fuzz target: a safetensors file (header length, JSON header, dtypes, shapes, offsets, names,
// metadata) opened and every tensor converted to float32, as the checkpoint loader does.
#include <fstream>
#include <sstream>

#include "colon3r/core/safetensors.hpp"
#include "fuzz_target.hpp"

namespace {

constexpr int64_t kMaxConvertedElements = 1 << 20;  // keeps one run fast; sizes are not limited

std::string ReadBack(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

}  // namespace

COLON3R_FUZZ_TARGET(safetensors) {
  const std::string path = colon3r::fuzz::ScratchFile(
      std::string_view(reinterpret_cast<const char*>(data), size), ".safetensors");
  auto file = colon3r::SafetensorsFile::Open(path);
  if (!file.ok()) return false;
  for (const std::string& name : file->names()) {
    auto view = file->Get(name);
    if (!view.ok()) return false;
    if (view->info->numel() > kMaxConvertedElements) continue;
    std::vector<float> out(static_cast<size_t>(view->info->numel()));
    if (!colon3r::ConvertTensor(*view, colon3r::DType::kF32, out.data()).ok()) return false;
  }
  return true;
}

COLON3R_FUZZ_SEEDS(safetensors) {
  const float f32[6] = {1, -2, 3.5f, 0, 1e-3f, 7};
  const int64_t i64[2] = {3, -4};
  const uint16_t bf16[4] = {0x3f80, 0xc000, 0x0000, 0x7f80};
  const uint8_t flags[3] = {1, 0, 1};
  const std::string path = colon3r::fuzz::ScratchFile("", ".seed.safetensors");
  std::vector<colon3r::fuzz::Seed> seeds;
  const auto add = [&](const std::string& name, const std::vector<colon3r::TensorToWrite>& t,
                       const std::map<std::string, std::string>& metadata) {
    if (colon3r::WriteSafetensors(path, t, metadata).ok()) seeds.push_back({name, ReadBack(path)});
  };
  add("mixed.safetensors",
      {{"aggregator.weight", colon3r::DType::kF32, {2, 3}, f32},
       {"step", colon3r::DType::kI64, {2}, i64},
       {"head.bias", colon3r::DType::kBF16, {4}, bf16},
       {"mask", colon3r::DType::kBool, {3}, flags}},
      {{"colon3r.config", "{\"depth\":2}"}});
  add("scalar.safetensors", {{"s", colon3r::DType::kF32, {}, f32}}, {});
  add("empty.safetensors", {}, {});
  return seeds;
}
