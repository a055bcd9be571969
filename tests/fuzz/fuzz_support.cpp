// Shared by the replay binary and every libFuzzer executable: the registry and scratch files.
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <set>
#include <string>

#include "fuzz_target.hpp"

namespace colon3r::fuzz {

std::vector<Target>& Registry() {
  static std::vector<Target> targets;
  return targets;
}

namespace {

// The scratch files of this process, removed when it exits normally.
struct ScratchFiles {
  std::set<std::string> paths;
  ~ScratchFiles() {
    for (const std::string& p : paths) std::remove(p.c_str());
  }
};

}  // namespace

std::string ScratchFile(std::string_view bytes, const std::string& extension) {
  static ScratchFiles files;
  static const std::string dir = std::filesystem::is_directory("/dev/shm")
                                     ? "/dev/shm"
                                     : std::filesystem::temp_directory_path().string();
  const std::string path = dir + "/colon3r-fuzz-" + std::to_string(::getpid()) + extension;
  files.paths.insert(path);
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  return path;
}

}  // namespace colon3r::fuzz
