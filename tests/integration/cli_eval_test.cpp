// `colon3r simulate` -> `colon3r eval` end to end with the real binary: simulator video with ground
// truth, the tiny VGGT fixture checkpoint (a small random-weight model with its config in the
// file), the JSON on stdout and the report folder; without ground truth only CV is reported; bad
// flags fail naming the flag.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>

#include "colon3r/core/file_util.hpp"
#include "colon3r/testing/command.hpp"
#include "colon3r/testing/paths.hpp"
#include "cli_test_util.hpp"

namespace colon3r {
namespace {

namespace fs = std::filesystem;
using ::colon3r::testing::Cli;
using ::colon3r::testing::CommandResult;
using ::colon3r::testing::RunCommand;
using ::colon3r::testing::TempDir;
using ::colon3r::testing::TinyCheckpoint;
using ::testing::HasSubstr;
using ::testing::StartsWith;

class CliEvalTest : public ::testing::Test {
 protected:
  void SetUp() override {
    if (RunCommand(Cli("help eval")).exit_code != 0) {
      GTEST_SKIP() << "this build has no `colon3r eval` (colon3r::pipeline not built)";
    }
    // Tracked in tests/fixtures/: missing means a broken checkout, not an optional input.
    ASSERT_TRUE(fs::is_regular_file(TinyCheckpoint())) << "missing fixture " << TinyCheckpoint();
    // 8 frames at 112 x 84: two 4-frame windows at the model's input size (no resizing).
    const CommandResult sim =
        RunCommand(Cli("simulate --domain synthetic --format video --frames 8 --seed 5 "
                       "--size 112x84 --out " +
                       data_ + "/seq_a"),
                   /*merge_stderr=*/true);
    ASSERT_EQ(sim.exit_code, 0) << sim.output;
  }

  std::string EvalArgs() const {
    return "eval --checkpoint " + TinyCheckpoint() + " --data " + data_ +
           " --format video --window-frames 4 --image-size 112 --intrinsics calibrated";
  }

  TempDir dir_;
  std::string data_ = dir_.File("data");
};

TEST_F(CliEvalTest, JsonHasTheMetricsOfEveryWindowAndTheReportIsWritten) {
  const std::string report = dir_.File("report");
  const CommandResult r = RunCommand(Cli(EvalArgs() + " --json --out " + report));
  ASSERT_EQ(r.exit_code, 0) << RunCommand(Cli(EvalArgs() + " --json"), true).output;
  const nlohmann::json json = nlohmann::json::parse(r.output);  // stdout is the JSON only
  for (const char* key : {"abs_rel", "delta1", "pointmap_l2", "pointmap_p95", "rpe_rot_deg",
                          "rpe_trans", "cv", "windows", "sequences", "per_window", "descriptive"}) {
    EXPECT_TRUE(json.contains(key)) << key << " in " << r.output;
  }
  EXPECT_EQ(json["windows"], 2);
  ASSERT_EQ(json["sequences"].size(), 1u);
  EXPECT_EQ(json["sequences"][0]["sequence"], "seq_a");
  ASSERT_EQ(json["per_window"].size(), 2u);
  EXPECT_EQ(json["per_window"][0]["window"], "0000");
  EXPECT_EQ(json["per_window"][1]["window"], "0004");
  const double delta1 = json["delta1"].get<double>();
  EXPECT_GE(delta1, 0.0);
  EXPECT_LE(delta1, 1.0);
  EXPECT_GT(json["abs_rel"].get<double>(), 0.0);  // a random model is not the ground truth

  for (const char* name :
       {"metrics.md", "metrics.json", "report.html", "img/seq_a_0000_depth.png",
        "img/seq_a_0000_cloud.png", "img/seq_a_0004_depth.png", "ply/seq_a_0000_pred.ply"}) {
    EXPECT_TRUE(fs::is_regular_file(fs::path(report) / name)) << name;
  }
  std::ifstream file(fs::path(report) / "metrics.json");
  const nlohmann::json written = nlohmann::json::parse(file);
  EXPECT_EQ(written, json);
}

TEST_F(CliEvalTest, PrintsTheMarkdownTableByDefault) {
  const CommandResult r = RunCommand(Cli(EvalArgs() + " --max-windows 1"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_THAT(r.output, StartsWith("| sequence | windows | AbsRel | delta_1 |"));
  EXPECT_THAT(r.output, HasSubstr("| seq_a | 1 |"));
  EXPECT_THAT(r.output, HasSubstr("| all | 1 |"));
  EXPECT_THAT(r.output, HasSubstr("depth median"));
}

TEST_F(CliEvalTest, WithoutGroundTruthReportsOnlyCv) {
  ASSERT_TRUE(::colon3r::RemoveTree((fs::path(data_) / "seq_a" / "gt").string()).ok());
  const CommandResult r = RunCommand(Cli(EvalArgs() + " --json"));
  ASSERT_EQ(r.exit_code, 0) << RunCommand(Cli(EvalArgs() + " --json"), true).output;
  const nlohmann::json json = nlohmann::json::parse(r.output);
  EXPECT_TRUE(json.contains("cv"));
  EXPECT_FALSE(json.contains("abs_rel"));
  EXPECT_FALSE(json.contains("rpe_rot_deg"));
  EXPECT_EQ(json["windows"], 2);
  EXPECT_GT(json["descriptive"]["depth_median"].get<double>(), 0.0);
}

TEST_F(CliEvalTest, ErrorsNameTheFlag) {
  const std::string base = "eval --checkpoint " + TinyCheckpoint() + " --data " + data_;
  CommandResult r = RunCommand(Cli(base + " --format avi"), /*merge_stderr=*/true);
  EXPECT_NE(r.exit_code, 0);
  EXPECT_THAT(r.output, HasSubstr("--format"));
  EXPECT_THAT(r.output, HasSubstr("avi"));

  r = RunCommand(Cli("eval --checkpoint " + dir_.File("missing.safetensors") + " --data " + data_ +
                     " --format video"),
                 true);
  EXPECT_NE(r.exit_code, 0);
  EXPECT_THAT(r.output, HasSubstr("--checkpoint"));
  EXPECT_THAT(r.output, HasSubstr("missing.safetensors"));

  r = RunCommand(Cli(base + " --format video --image-size 100"), true);
  EXPECT_NE(r.exit_code, 0);
  EXPECT_THAT(r.output, HasSubstr("--image-size 100"));

  r = RunCommand(Cli(base + "/nothing --format video"), true);
  EXPECT_NE(r.exit_code, 0);
  EXPECT_THAT(r.output, HasSubstr("--data"));
}

}  // namespace
}  // namespace colon3r
