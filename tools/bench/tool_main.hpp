// The main() of a bench tool: parse the flags against `specs` (usage on stderr and exit 2 when
// they do not parse), run, and print "<name>: <status>" with exit 1 when the run fails.
#pragma once

#include <cstdio>
#include <vector>

#include "colon3r/core/flags.hpp"
#include "colon3r/core/status.hpp"

namespace colon3r {

template <typename Run>
int ToolMain(int argc, char** argv, const char* name, const std::vector<FlagSpec>& specs,
             Run run) {
  auto flags = Flags::Parse(argc, argv, 1, specs);
  if (!flags.ok()) {
    std::fprintf(stderr, "%s\nusage:\n%s", flags.status().ToString().c_str(),
                 Flags::Usage(specs).c_str());
    return 2;
  }
  const Status s = run(*flags);
  if (!s.ok()) {
    std::fprintf(stderr, "%s: %s\n", name, s.ToString().c_str());
    return 1;
  }
  return 0;
}

}  // namespace colon3r
