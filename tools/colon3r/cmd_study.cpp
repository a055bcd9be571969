// `colon3r study --config F [--seeds LIST] [--modes LIST] --out DIR`: Tables I and II over seeds
// with intervals (pipeline/study.hpp runs it, report/study_report.hpp writes what people read).
#include <cstdio>
#include <sstream>
#include <string>
#include <vector>

#include "colon3r/core/config.hpp"
#include "colon3r/core/logging.hpp"
#include "colon3r/idl/colon3r_config.pb.h"
#include "colon3r/pipeline/study.hpp"
#include "colon3r/report/study_report.hpp"
#include "commands.hpp"

namespace colon3r::cli {
namespace {

std::vector<std::string> SplitList(const std::string& text) {
  std::vector<std::string> out;
  std::stringstream ss(text);
  for (std::string item; std::getline(ss, item, ',');) {
    if (!item.empty()) out.push_back(item);
  }
  return out;
}

// "0,1,2" or "0-4" or a mix ("0-2,7").
Result<std::vector<uint64_t>> ParseSeeds(const std::string& text) {
  std::vector<uint64_t> seeds;
  for (const std::string& item : SplitList(text)) {
    const size_t dash = item.find('-');
    try {
      size_t used = 0;
      if (dash == std::string::npos) {
        seeds.push_back(std::stoull(item, &used));
        if (used != item.size()) throw std::invalid_argument(item);
      } else {
        const uint64_t lo = std::stoull(item.substr(0, dash));
        const uint64_t hi = std::stoull(item.substr(dash + 1), &used);
        if (used != item.size() - dash - 1 || hi < lo || hi - lo > 1000) {
          throw std::invalid_argument(item);
        }
        for (uint64_t s = lo; s <= hi; ++s) seeds.push_back(s);
      }
    } catch (const std::exception&) {
      return InvalidArgumentError("--seeds '" + text + "': '" + item +
                                  "' is not a seed or a range LO-HI (e.g. 0,1,2 or 0-4)");
    }
  }
  if (seeds.empty()) return InvalidArgumentError("--seeds '" + text + "': no seed");
  for (size_t i = 0; i < seeds.size(); ++i) {
    for (size_t j = 0; j < i; ++j) {
      if (seeds[i] == seeds[j]) {
        return InvalidArgumentError("--seeds '" + text + "': seed " + std::to_string(seeds[i]) +
                                    " given twice");
      }
    }
  }
  return seeds;
}

Status RunStudy(const Flags& flags) {
  config::Colon3rConfig config;
  const std::string path = flags.Get("config");
  RETURN_IF_ERROR(LoadConfig(path, &config));
  RETURN_IF_ERROR(InitLogging(config.logging().level()));
  if (flags.Has("threads")) {
    ASSIGN_OR_RETURN(const long long threads, flags.GetIntAtLeast("threads", 1));
    config.mutable_run()->set_threads(static_cast<int>(threads));
  }
  pipeline::StudyOptions options;
  options.out = flags.Get("out");
  if (flags.Has("seeds")) {
    ASSIGN_OR_RETURN(options.seeds, ParseSeeds(flags.Get("seeds")));
  }
  if (flags.Has("modes")) options.modes = SplitList(flags.Get("modes"));
  ASSIGN_OR_RETURN(const pipeline::StudySummary summary, pipeline::RunStudy(config, path, options));
  RETURN_IF_ERROR(report::WriteStudyReport(summary, options.out));
  std::printf("%s\n%s", report::StudyTableOne(summary).c_str(),
              report::StudyTableTwo(summary).c_str());
  std::printf("study: %zu seeds x %zu modes in %.0f s; %s/{study.json,table1.md,table2.md,"
              "study.html,plots/}\n",
              summary.seeds.size(), summary.modes.size(), summary.seconds, options.out.c_str());
  std::fflush(stdout);
  return OkStatus();
}

}  // namespace

Command StudyCommand() {
  return {"study",
          "Tables I and II over seeds: stage 1 per seed, every stage-2 mode, evaluation on the "
          "held-out sets of study.eval, mean / std / ci95 and paired differences against "
          "source-only; resumable",
          "colon3r study --config F --out DIR [--seeds 0-4] [--modes source_only,ema,...] [--threads N]",
          {
              {"config", "Colon3R configuration with a study { eval ... } section", false, true, ""},
              {"out", "study folder (runs, evaluations, study.json, tables, plots)", false, true, ""},
              {"seeds", "model / sampling seeds, e.g. 0,1,2 or 0-4 (default study.seeds, else 0-4)",
               false, false, ""},
              {"modes",
               "stage-2 modes, comma-separated: source_only, ema, gated_ema, sequence, pair, "
               "colon3r (default study.modes, else all six; source_only is required)",
               false, false, ""},
              {"threads",
               "override run.threads (CPU: results are bit-identical for the same thread count, "
               "so two studies of disjoint --seeds into one --out may run side by side)",
               false, false, ""},
          },
          &RunStudy};
}

}  // namespace colon3r::cli
