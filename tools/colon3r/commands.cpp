#include "commands.hpp"

namespace colon3r::cli {

const std::vector<Command>& Commands() {
  static const std::vector<Command> commands = {
      VersionCommand(),
      ExampleWindowCommand(),
#ifdef COLON3R_HAVE_METRICS
      MetricsCommand(),
#endif
  };
  return commands;
}

}  // namespace colon3r::cli
