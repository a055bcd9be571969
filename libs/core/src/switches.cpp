#include "colon3r/core/switches.hpp"

#include <cstdlib>
#include <string>

#include "colon3r/core/check.hpp"

namespace colon3r {

bool OnOffFromEnvironment(const char* name, bool unset) {
  const char* env = std::getenv(name);
  if (env == nullptr || *env == '\0') return unset;
  const std::string value(env);
  if (value == "1" || value == "on") return true;
  if (value == "0" || value == "off") return false;
  COLON3R_CHECK(false) << name << "=\"" << value << "\": expected on, off, 1 or 0";
  return true;
}

bool ProcessSwitch::Enabled() const {
  int state = state_.load(std::memory_order_relaxed);
  if (state < 0) {
    // A concurrent Set() wins over the environment's start value.
    state_.compare_exchange_strong(state, OnOffFromEnvironment(variable_, unset_) ? 1 : 0,
                                   std::memory_order_relaxed);
    state = state_.load(std::memory_order_relaxed);
  }
  return state == 1;
}

}  // namespace colon3r
