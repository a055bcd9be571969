#include "colon3r/core/check.hpp"

#include <spdlog/spdlog.h>

#include <cstdlib>

namespace colon3r::internal {

void CheckFailed(const char* file, int line, const char* condition, const std::string& message) {
  spdlog::critical("CHECK failed at {}:{}: {} {}", file, line, condition, message);
  spdlog::default_logger()->flush();
  std::abort();
}

}  // namespace colon3r::internal
