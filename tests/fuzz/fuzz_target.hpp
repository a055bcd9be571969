// Fuzz targets of Colon3R's parsers (issue 14): one file per parser under tests/fuzz/, each
//
//   COLON3R_FUZZ_TARGET(safetensors) { ...parse data[0..size)...; return parsed_ok; }
//   COLON3R_FUZZ_SEEDS(safetensors) { return {{"small.safetensors", bytes}, ...}; }
//
// The seeds are valid inputs made with the project's own writers; a target returns whether it
// accepted its input (every seed must be accepted: tests/fuzz/CMakeLists.txt checks it). The same
// source builds two ways:
//   * COLON3R_LIBFUZZER (clang, tools/fuzz.sh): one libFuzzer executable per target,
//     fuzz_<name>, whose LLVMFuzzerTestOneInput calls the target;
//   * otherwise: every target joins one replay binary, fuzz_replay (fuzz_replay.cpp), which
//     runs committed regression files and the seeds through the targets in the ordinary build
//     and under the sanitizers, and writes the seeds as libFuzzer's starting corpus.
// A target must not crash, hang, leak or throw on any input: exceptions escaping it are findings.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace colon3r::fuzz {

struct Seed {
  std::string name;   // file name inside the target's corpus folder
  std::string bytes;
};

using TargetFn = bool (*)(const uint8_t* data, size_t size);
using SeedsFn = std::vector<Seed> (*)();

struct Target {
  std::string name;
  TargetFn run;
  SeedsFn seeds;
};

// Every target linked into this binary (replay mode), in registration order.
std::vector<Target>& Registry();

struct Registrar {
  Registrar(const char* name, TargetFn run, SeedsFn seeds) {
    Registry().push_back({name, run, seeds});
  }
};

// A private scratch file for parsers that read paths (memory-backed where /dev/shm exists):
// writes `bytes` to it and returns its path; `extension` like ".avi".
std::string ScratchFile(std::string_view bytes, const std::string& extension);

}  // namespace colon3r::fuzz

#define COLON3R_FUZZ_SEEDS(name) std::vector<::colon3r::fuzz::Seed> Colon3rFuzzSeeds_##name()

#ifdef COLON3R_LIBFUZZER
#define COLON3R_FUZZ_TARGET(name)                                                  \
  bool Colon3rFuzzTarget_##name(const uint8_t* data, size_t size);                 \
  extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {        \
    Colon3rFuzzTarget_##name(data, size);                                          \
    return 0;                                                                      \
  }                                                                                \
  bool Colon3rFuzzTarget_##name(const uint8_t* data, size_t size)
#else
#define COLON3R_FUZZ_TARGET(name)                                                  \
  bool Colon3rFuzzTarget_##name(const uint8_t* data, size_t size);                 \
  COLON3R_FUZZ_SEEDS(name);                                                        \
  static const ::colon3r::fuzz::Registrar colon3r_fuzz_registrar_##name(           \
      #name, &Colon3rFuzzTarget_##name, &Colon3rFuzzSeeds_##name);                 \
  bool Colon3rFuzzTarget_##name(const uint8_t* data, size_t size)
#endif
