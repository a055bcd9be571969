#include "commands.hpp"

namespace colon3r::cli {

const std::vector<Command>& Commands() {
  static const std::vector<Command> commands = {
      VersionCommand(),
      ExampleWindowCommand(),
      PredictCommand(),
      VggtLossCommand(),
#ifdef COLON3R_HAVE_METRICS
      MetricsCommand(),
#endif
#ifdef COLON3R_HAVE_DATA
      SimulateCommand(),
      InspectCommand(),
#endif
  };
  return commands;
}

}  // namespace colon3r::cli
