// Fuzz target: a Colon3R configuration in protobuf text format, parsed and validated as
// LoadConfig does (METHOD.md §8 constraints: ranges, enums, devices, paths).
#include <filesystem>
#include <fstream>
#include <sstream>

#include "colon3r/core/config.hpp"
#include "colon3r/idl/colon3r_config.pb.h"
#include "fuzz_target.hpp"

COLON3R_FUZZ_TARGET(config) {
  colon3r::config::Colon3rConfig config;
  auto parsed = colon3r::ParseTextProto(
      std::string_view(reinterpret_cast<const char*>(data), size), "fuzz.pbtxt", &config);
  if (!parsed.ok()) return false;
  const auto violations = colon3r::ValidateConfig(config);
  for (const auto& v : violations) (void)parsed->ViolationError(v, &config);
  return violations.empty();
}

// The shipped configurations (configs/*.pbtxt) that are valid on their own.
COLON3R_FUZZ_SEEDS(config) {
  std::vector<colon3r::fuzz::Seed> seeds;
  for (const char* name : {"defaults.pbtxt", "demo.pbtxt", "demo_gpu.pbtxt"}) {
    std::ifstream in(std::string(COLON3R_SOURCE_DIR) + "/configs/" + name);
    if (!in) continue;
    std::ostringstream s;
    s << in.rdbuf();
    seeds.push_back({name, s.str()});
  }
  return seeds;
}
