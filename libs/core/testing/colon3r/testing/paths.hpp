// Paths for tests: the reference fixtures in the source tree and a fresh temporary directory.
#pragma once

#include <gtest/gtest.h>

#include "colon3r/core/file_util.hpp"
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <string>

namespace colon3r::testing {

// tests/fixtures of the source tree: the reference data the tests compare against (made by the
// official implementations; tests/fixtures/*/README.md says where each came from). They travel
// with the repository, so a clone needs nothing beside it. COLON3R_FIXTURES_DIR overrides the
// folder (e.g. to try a test against other reference data).
inline std::string FixturesDir() {
  const char* env = std::getenv("COLON3R_FIXTURES_DIR");
  if (env != nullptr && *env != '\0') return env;
#ifdef COLON3R_SOURCE_DIR
  return std::string(COLON3R_SOURCE_DIR) + "/tests/fixtures";
#else
  return "tests/fixtures";
#endif
}

// A new empty directory unique to the running test, removed by the destructor.
class TempDir {
 public:
  TempDir() {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    std::string name = "colon3r-test";
    if (info != nullptr) name += std::string("-") + info->test_suite_name() + "-" + info->name();
    for (char& c : name) {
      if (c == '/') c = '_';
    }
    path_ = std::filesystem::temp_directory_path() / (name + "-" + std::to_string(::getpid()));
    (void)RemoveTree(path_.string());
    std::filesystem::create_directories(path_);
  }
  ~TempDir() {
    (void)RemoveTree(path_.string());
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;

  std::string path() const { return path_.string(); }
  std::string File(const std::string& name) const { return (path_ / name).string(); }

 private:
  std::filesystem::path path_;
};

}  // namespace colon3r::testing
