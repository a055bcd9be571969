#include "commands.hpp"

namespace colon3r::cli {

const std::vector<Command>& Commands() {
  static const std::vector<Command> commands = {
      VersionCommand(),
      ExampleWindowCommand(),
      PredictCommand(),
      BenchPredictCommand(),
      VggtLossCommand(),
#ifdef COLON3R_HAVE_METRICS
      MetricsCommand(),
#endif
#ifdef COLON3R_HAVE_DATA
      SimulateCommand(),
      InspectCommand(),
#endif
#ifdef COLON3R_HAVE_PIPELINE
      TrainSourceCommand(),
      AdaptCommand(),
      BenchUpdateCommand(),
      CompareCommand(),
#endif
#ifdef COLON3R_HAVE_REPORT
      EvalCommand(),
      ReliabilityCommand(),
      StudyCommand(),
#endif
#ifdef COLON3R_HAVE_MAPPING
      ReconstructCommand(),
      EvalMapCommand(),
#endif
#ifdef COLON3R_HAVE_SERVICES
      LaunchCommand(),
      MonitorCommand(),
#endif
  };
  return commands;
}

}  // namespace colon3r::cli
