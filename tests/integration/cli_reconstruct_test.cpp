// `colon3r simulate` -> `colon3r reconstruct` end to end with the real binary and the tiny VGGT
// fixture checkpoint: one sequence writes the map directory itself, several write one directory
// each; the files are there and agree with map.json; bad flags fail naming the flag.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>

#include "cli_test_util.hpp"
#include "colon3r/core/file_util.hpp"
#include "colon3r/testing/command.hpp"
#include "colon3r/testing/paths.hpp"

namespace colon3r {
namespace {

namespace fs = std::filesystem;
using ::colon3r::testing::Cli;
using ::colon3r::testing::CommandResult;
using ::colon3r::testing::RunCommand;
using ::colon3r::testing::TempDir;
using ::colon3r::testing::TinyCheckpoint;
using ::testing::HasSubstr;

class CliReconstructTest : public ::testing::Test {
 protected:
  void SetUp() override {
    if (RunCommand(Cli("help reconstruct")).exit_code != 0) {
      GTEST_SKIP() << "this build has no `colon3r reconstruct` (colon3r::mapping not built)";
    }
    // Tracked in tests/fixtures/: missing means a broken checkout, not an optional input.
    ASSERT_TRUE(fs::is_regular_file(TinyCheckpoint())) << "missing fixture " << TinyCheckpoint();
    Simulate("seq_a", 5);
    // 4-frame windows 2 frames apart: 8 frames give windows at 0, 2, 4.
    ASSERT_TRUE(WriteFileAtomically(config_,
                                    "window { frames: 4 }\n"
                                    "map { stride: 2 min_correspondences: 16 }\n")
                    .ok());
  }

  void Simulate(const std::string& name, int seed) {
    const CommandResult sim =
        RunCommand(Cli("simulate --domain synthetic --format video --frames 8 --seed " +
                       std::to_string(seed) + " --size 112x84 --out " + data_ + "/" + name),
                   /*merge_stderr=*/true);
    ASSERT_EQ(sim.exit_code, 0) << sim.output;
  }

  std::string Args(const std::string& out) const {
    return "reconstruct --checkpoint " + TinyCheckpoint() + " --data " + data_ +
           " --format video --config " + config_ + " --out " + out +
           // The fixture's random weights predict no usable camera; the simulator's is known.
           " --intrinsics calibrated";
  }

  static nlohmann::json ReadJson(const fs::path& path) {
    std::ifstream in(path);
    return nlohmann::json::parse(in);
  }

  // Every file map.json lists exists; trajectory.txt has one line per mapped frame.
  static void ExpectMapDirectory(const fs::path& dir, int windows, int frames) {
    ASSERT_TRUE(fs::is_regular_file(dir / "map.json")) << dir;
    const nlohmann::json j = ReadJson(dir / "map.json");
    EXPECT_EQ(j["summary"]["windows"], windows);
    EXPECT_EQ(j["summary"]["frames"], frames);
    EXPECT_GT(j["summary"]["points"].get<int64_t>(), 0);
    for (const char* name : {"map.ply", "trajectory.txt", "map.png"}) {
      EXPECT_TRUE(fs::is_regular_file(dir / name)) << name;
    }
    for (const auto& name : j["files"]) {
      EXPECT_TRUE(fs::is_regular_file(dir / name.get<std::string>())) << name;
    }
    std::ifstream trajectory(dir / "trajectory.txt");
    std::string line;
    int poses = 0;
    while (std::getline(trajectory, line)) poses += (!line.empty() && line[0] != '#') ? 1 : 0;
    EXPECT_EQ(poses, frames);
  }

  TempDir dir_;
  std::string data_ = dir_.File("data");
  std::string config_ = dir_.File("map.pbtxt");
};

TEST_F(CliReconstructTest, OneSequenceWritesTheMapDirectory) {
  const std::string out = dir_.File("map");
  // Info level for the progress line (ctest runs the tests at warn).
  const CommandResult r = RunCommand("COLON3R_LOG_LEVEL=info " + Cli(Args(out)), true);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_THAT(r.output, HasSubstr("seq_a: 3 windows, 8 frames"));
  EXPECT_THAT(r.output, HasSubstr("reconstruct 3/3"));  // the progress line
  ExpectMapDirectory(out, 3, 8);
}

TEST_F(CliReconstructTest, SeveralSequencesWriteOneDirectoryEach) {
  Simulate("seq_b", 6);
  const std::string out = dir_.File("maps");
  const CommandResult r = RunCommand(Cli(Args(out) + " --max-windows 4"), true);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  ExpectMapDirectory(fs::path(out) / "seq_a", 3, 8);
  ExpectMapDirectory(fs::path(out) / "seq_b", 1, 4);  // --max-windows 4 leaves it one window
}

TEST_F(CliReconstructTest, ErrorsNameTheFlag) {
  CommandResult r = RunCommand(Cli(Args(dir_.File("m")) + " --format avi"), true);
  EXPECT_NE(r.exit_code, 0);
  EXPECT_THAT(r.output, HasSubstr("--format"));

  r = RunCommand(
      Cli("reconstruct --checkpoint " + TinyCheckpoint() + " --data " + data_ +
          " --format video --out " + dir_.File("m") + " --config " + dir_.File("missing.pbtxt")),
      true);
  EXPECT_NE(r.exit_code, 0);
  EXPECT_THAT(r.output, HasSubstr("--config"));
  EXPECT_THAT(r.output, HasSubstr("missing.pbtxt"));

  r = RunCommand(Cli(Args(dir_.File("m")) + " --device tpu"), true);
  EXPECT_NE(r.exit_code, 0);
  EXPECT_THAT(r.output, HasSubstr("--device"));

  r = RunCommand(Cli("reconstruct --checkpoint " + dir_.File("none.safetensors") + " --data " +
                     data_ + " --format video --out " + dir_.File("m")),
                 true);
  EXPECT_NE(r.exit_code, 0);
  EXPECT_THAT(r.output, HasSubstr("--checkpoint"));
}

}  // namespace
}  // namespace colon3r
