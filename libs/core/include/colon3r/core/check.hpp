// COLON3R_CHECK: invariants (programmer errors). On failure it logs file:line, the condition and
// a message through spdlog's default logger and aborts. Fallible operations return Status instead.
// (Named COLON3R_CHECK because LibTorch's c10 defines a CHECK macro of its own.)
#pragma once

#include <sstream>
#include <string>

namespace colon3r::internal {
[[noreturn]] void CheckFailed(const char* file, int line, const char* condition,
                              const std::string& message);
}  // namespace colon3r::internal

// COLON3R_CHECK(x > 0) << "x was " << x;
#define COLON3R_CHECK(condition)                                                \
  for (std::ostringstream colon3r_check_os_; !(condition);                      \
       ::colon3r::internal::CheckFailed(__FILE__, __LINE__, #condition,         \
                                        colon3r_check_os_.str()))               \
  colon3r_check_os_
