#include "colon3r/core/check.hpp"

#include <cstdio>
#include <cstdlib>

#include "colon3r/core/logging.hpp"

namespace colon3r::internal {

void CheckFailed(const char* file, int line, const char* condition, const std::string& message) {
  auto logger = GetLogger("check");
  logger->critical("CHECK failed at {}:{}: {} {}", file, line, condition, message);
  logger->flush();
  std::abort();
}

}  // namespace colon3r::internal
