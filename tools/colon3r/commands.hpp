// The subcommand table of the `colon3r` binary. Each subcommand lives in its own cmd_*.cpp and
// registers here; `colon3r help` lists them, `colon3r help NAME` prints its flags.
#pragma once

#include <string>
#include <vector>

#include "colon3r/core/flags.hpp"
#include "colon3r/core/status.hpp"

namespace colon3r::cli {

struct Command {
  std::string name;
  std::string summary;  // one line for `colon3r help`
  std::string usage;    // "colon3r metrics --pred P --gt G [--json]"
  std::vector<FlagSpec> flags;
  // Runs with parsed flags; returns the process status (non-OK -> exit 1 with the message).
  Status (*run)(const Flags& flags);
};

const std::vector<Command>& Commands();

// Declared by each cmd_*.cpp.
Command VersionCommand();
Command MetricsCommand();
Command ExampleWindowCommand();
Command PredictCommand();
Command BenchPredictCommand();
Command BenchUpdateCommand();
Command VggtLossCommand();
Command SimulateCommand();
Command InspectCommand();
Command TrainSourceCommand();
Command AdaptCommand();
Command CompareCommand();
Command EvalCommand();
Command StudyCommand();
Command ReliabilityCommand();
Command ReconstructCommand();
Command EvalMapCommand();
Command LaunchCommand();
Command MonitorCommand();

}  // namespace colon3r::cli
