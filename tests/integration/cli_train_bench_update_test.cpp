// `colon3r bench-update` on the CPU, end to end on simulated data: the phase table, and the
// operator census of one more update (OpCensus) in the table and the JSON: the student step
// dispatches the most operators and is the only phase with autograd nodes; nothing waits for a
// device on the CPU.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <fstream>
#include <sstream>
#include <string>

#include <nlohmann/json.hpp>

#include "colon3r/testing/command.hpp"
#include "colon3r/testing/paths.hpp"
#include "cli_test_util.hpp"

namespace colon3r {
namespace {

using ::colon3r::testing::Cli;
using ::colon3r::testing::CommandResult;
using ::colon3r::testing::RunCommand;
using ::colon3r::testing::TempDir;
using ::testing::HasSubstr;

TEST(CliBenchUpdate, PrintsThePhasesAndTheOperatorCensusOfEachPhase) {
  if (RunCommand(Cli("help bench-update")).exit_code != 0) {
    GTEST_SKIP() << "this build has no `colon3r bench-update`";
  }
  TempDir dir;
  const std::string data = dir.File("data");
  for (const char* spec : {"phantom c3vd 1", "synthetic simcol3d 2", "invivo video 3"}) {
    std::istringstream in(spec);
    std::string domain, format, seed;
    in >> domain >> format >> seed;
    const CommandResult sim = RunCommand(
        Cli("simulate --domain " + domain + " --format " + format + " --frames 8 --seed " + seed +
            " --size 112x84 --out " + data + "/" + domain),
        /*merge_stderr=*/true);
    ASSERT_EQ(sim.exit_code, 0) << sim.output;
  }
  const std::string config = dir.File("bench.pbtxt");
  {
    std::ofstream out(config);
    out << "logging { level: \"warn\" }\nseed: 1\nwindow { frames: 4 }\n"
        << "model { preset: \"tiny\" image_size: 56 }\n"
        << "lora { rank: 4 alpha: 4 last_global_blocks: 1 }\n"
        << "adaptation { updates: 10 source_microbatches: 2 mode: \"colon3r\" }\n"
        << "data {\n"
        << "  source { format: \"c3vd\" root: \"" << data << "/phantom\" stride: 4 }\n"
        << "  source { format: \"simcol3d\" root: \"" << data << "/synthetic\" stride: 4 }\n"
        << "  target { format: \"video\" root: \"" << data << "/invivo\" stride: 4 }\n"
        << "}\nrun { dir: \"" << dir.File("run") << "\" device: \"cpu\" threads: 1 }\n";
    ASSERT_TRUE(out.good());
  }
  const std::string json = dir.File("bench.json");
  const CommandResult r = RunCommand(Cli("bench-update --config " + config +
                                         " --random-theta0 --updates 1 --warmup 1 --json " + json),
                                     /*merge_stderr=*/true);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_THAT(r.output, HasSubstr("| student step |"));
  EXPECT_THAT(r.output, HasSubstr("| phase | ATen ops | host syncs | autograd nodes |"));
  std::ifstream in(json);
  const nlohmann::json j = nlohmann::json::parse(in);
  const nlohmann::json& census = j.at("census");
  ASSERT_EQ(census.size(), 4u);
  const int64_t step = census.at("student step").at("ops").get<int64_t>();
  for (const char* phase : {"teacher prediction", "teacher reliability", "gate + EMA"}) {
    SCOPED_TRACE(phase);
    // The gate holds over the first updates (no EMA step yet): it may dispatch nothing.
    if (std::string(phase) != "gate + EMA") {
      EXPECT_GT(census.at(phase).at("ops").get<int64_t>(), 0);
    }
    EXPECT_LT(census.at(phase).at("ops").get<int64_t>(), step);
    EXPECT_EQ(census.at(phase).at("autograd_nodes").get<int64_t>(), 0);
  }
  EXPECT_GT(census.at("student step").at("autograd_nodes").get<int64_t>(), 100);
  EXPECT_GE(census.at("student step").at("ops_nested").get<int64_t>(), step);
  for (const auto& [phase, counts] : census.items()) {
    EXPECT_EQ(counts.at("host_syncs").get<int64_t>(), 0) << phase;
  }
  EXPECT_LT(j.at("eager_op_host_us").get<double>(), 0.0);  // no CUDA: not measured
}

}  // namespace
}  // namespace colon3r
