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

}  // namespace colon3r
