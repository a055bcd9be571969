// Shared by the CLI integration tests: the command line of the built `colon3r` binary and the
// tiny VGGT fixture weights.
#pragma once

#include <string>

#include "colon3r/testing/paths.hpp"

namespace colon3r::testing {

// "<path of the colon3r binary> <args>".
inline std::string Cli(const std::string& args) { return std::string(COLON3R_CLI) + " " + args; }

inline std::string TinyCheckpoint() {
  return FixturesDir() + "/vggt-tiny/tiny_weights.safetensors";
}

}  // namespace colon3r::testing
