// colon3r: the command line of the Colon3R system. `colon3r help` lists the subcommands.
#include <cstdio>
#include <exception>
#include <string>

#include "colon3r/core/cpu_kernels.hpp"
#include "colon3r/core/file_util.hpp"
#include "colon3r/core/logging.hpp"
#include "commands.hpp"

namespace {

void PrintHelp() {
  std::printf("colon3r — monocular colonoscopic 3D reconstruction (VGGT + Colon3R adaptation)\n\n"
              "usage: colon3r <command> [flags]\n\ncommands:\n");
  for (const auto& c : colon3r::cli::Commands()) {
    std::printf("  %-16s %s\n", c.name.c_str(), c.summary.c_str());
  }
  std::printf("  %-16s %s\n", "help", "list the commands, or `help <command>` for its flags");
  std::printf("\nEnvironment: COLON3R_LOG_LEVEL=trace|debug|info|warn|error overrides log levels;\n"
              "COLON3R_UMASK (octal, default 077: files 0600, folders 0700) the mode of what is written;\n"
              "COLON3R_CPU_KERNELS=native uses this CPU's fastest LibTorch / oneDNN kernels instead of\n"
              "the AVX2 ones that make runs on different CPUs bit-identical.\n");
}

int Help(const char* name) {
  for (const auto& c : colon3r::cli::Commands()) {
    if (c.name == name) {
      std::printf("usage: %s\n\n%s\n\nflags:\n%s", c.usage.c_str(), c.summary.c_str(),
                  colon3r::Flags::Usage(c.flags).c_str());
      return 0;
    }
  }
  std::fprintf(stderr, "colon3r: unknown command '%s' (see `colon3r help`)\n", name);
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  // Before anything can dispatch a tensor kernel (colon3r/core/cpu_kernels.hpp).
  const std::string kernels = colon3r::PinCpuKernels();
  if (argc < 2 || std::string(argv[1]) == "help" || std::string(argv[1]) == "--help") {
    if (argc >= 3) return Help(argv[2]);
    PrintHelp();
    return argc < 2 ? 2 : 0;
  }
  if (auto status = colon3r::InitLogging(); !status.ok()) {
    std::fprintf(stderr, "colon3r: %s\n", status.ToString().c_str());
    return 2;
  }
  if (auto status = colon3r::ApplyFileCreationMask(); !status.ok()) {
    std::fprintf(stderr, "colon3r: %s\n", status.ToString().c_str());
    return 2;
  }
  colon3r::GetLogger("colon3r")->debug("cpu_kernels={}", kernels);
  const std::string name = argv[1];
  for (const auto& command : colon3r::cli::Commands()) {
    if (command.name != name) continue;
    auto flags = colon3r::Flags::Parse(argc, argv, 2, command.flags);
    if (!flags.ok()) {
      std::fprintf(stderr, "colon3r %s: %s\n", name.c_str(), flags.status().message().c_str());
      return 2;
    }
    try {
      const colon3r::Status status = command.run(*flags);
      if (!status.ok()) {
        std::fprintf(stderr, "colon3r %s: %s\n", name.c_str(), status.ToString().c_str());
        return 1;
      }
      return 0;
    } catch (const std::exception& e) {
      std::fprintf(stderr, "colon3r %s: unexpected error: %s\n", name.c_str(), e.what());
      return 1;
    }
  }
  std::fprintf(stderr, "colon3r: unknown command '%s' (see `colon3r help`)\n", name.c_str());
  return 2;
}
