// Runs a shell command line for integration tests that spawn the real binaries.
#pragma once

#include <sys/wait.h>

#include <cstdio>
#include <string>

namespace colon3r::testing {

struct CommandResult {
  int exit_code = -1;  // -1 when the command could not start or did not exit normally
  std::string output;  // stdout (and stderr when merged)
};

// Runs `command` through /bin/sh; stderr is merged into the output or discarded.
inline CommandResult RunCommand(const std::string& command, bool merge_stderr = false) {
  CommandResult result;
  FILE* pipe = ::popen((command + (merge_stderr ? " 2>&1" : " 2>/dev/null")).c_str(), "r");
  if (pipe == nullptr) return result;
  char buffer[4096];
  size_t got;
  while ((got = std::fread(buffer, 1, sizeof(buffer), pipe)) > 0) result.output.append(buffer, got);
  const int status = ::pclose(pipe);
  result.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return result;
}

}  // namespace colon3r::testing
