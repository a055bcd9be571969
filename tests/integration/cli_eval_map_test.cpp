// `colon3r eval-map` end to end: `colon3r simulate` writes a C3VD sequence, the test builds the
// map of its own ground truth (read back from the files, put through a Sim(3)) and writes the
// map directory with writers independent of WriteMap; the real binary then reports a perfect
// map, in both layouts (one map directory; a folder of per-sequence map directories).
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>

#include "../mapping/map_test_util.hpp"
#include "colon3r/data/windows.hpp"
#include "colon3r/testing/command.hpp"
#include "colon3r/testing/paths.hpp"
#include "colon3r/testing/status_matchers.hpp"

namespace colon3r {
namespace {

using ::colon3r::testing::TempDir;
using ::testing::HasSubstr;

constexpr int kFrames = 24;

testing::CommandResult RunCli(const std::string& args, bool merge_stderr = false) {
  return testing::RunCommand(std::string(COLON3R_CLI) + " " + args, merge_stderr);
}

// Simulates DIR/data/cecum_sim (C3VD layout) and writes its ground-truth map to
// DIR/maps/cecum_sim; returns the number of map points.
int64_t MakeDataAndMap(const TempDir& dir) {
  const std::string seq_dir = dir.File("data/cecum_sim");
  const testing::CommandResult sim =
      RunCli("simulate --domain phantom --format c3vd --frames " + std::to_string(kFrames) +
             " --seed 3 --size 40x32 --out " + seq_dir);
  EXPECT_EQ(sim.exit_code, 0) << sim.output;
  auto seq = data::ReadDataset(data::DatasetFormat::kC3vd, seq_dir);
  EXPECT_OK(seq);
  if (!seq.ok()) return 0;
  const testing::GroundTruthMap map = testing::MapFromGroundTruth(*seq, testing::ArbitrarySim3());
  const std::string map_dir = dir.File("maps/cecum_sim");
  std::filesystem::create_directories(map_dir);
  EXPECT_TRUE(testing::WritePlyFile(map_dir + "/map.ply", map.cloud));
  EXPECT_TRUE(testing::WriteTumFile(map_dir + "/trajectory.txt", map.trajectory));
  return map.cloud.points.size(0);
}

void ExpectPerfect(const nlohmann::json& q, int64_t points) {
  EXPECT_LT(q.at("ate").get<double>(), 1e-3);
  EXPECT_GT(q.at("chamfer").get<double>(), 0.0);
  EXPECT_LT(q.at("chamfer").get<double>(), 0.05);  // a fraction of the 1 mm GT voxel
  EXPECT_GT(q.at("coverage").get<double>(), 0.999);
  EXPECT_LE(q.at("coverage").get<double>(), 1.0);
  EXPECT_EQ(q.at("frames_matched").get<int64_t>(), kFrames);
  EXPECT_EQ(q.at("map_points").get<int64_t>(), points);
  EXPECT_GT(q.at("gt_points").get<int64_t>(), 100);
  EXPECT_NEAR(q.at("scale").get<double>() * testing::ArbitrarySim3().s, 1.0, 1e-5);
}

TEST(CliEvalMap, GroundTruthMapOfASimulatedC3vdSequenceIsPerfect) {
  TempDir dir;
  const int64_t points = MakeDataAndMap(dir);
  ASSERT_GT(points, 0);
  const testing::CommandResult one =
      RunCli("eval-map --map " + dir.File("maps/cecum_sim") + " --data " +
             dir.File("data/cecum_sim") + " --format c3vd --json");
  ASSERT_EQ(one.exit_code, 0) << one.output;
  const nlohmann::json q = nlohmann::json::parse(one.output);
  ExpectPerfect(q, points);
  EXPECT_EQ(q.at("coverage_threshold_cm").get<double>(), 0.2);

  const testing::CommandResult table =
      RunCli("eval-map --map " + dir.File("maps/cecum_sim") + " --data " +
             dir.File("data/cecum_sim") + " --format c3vd");
  ASSERT_EQ(table.exit_code, 0) << table.output;
  EXPECT_THAT(table.output, HasSubstr("| ATE (cm) | chamfer (cm) |"));
  EXPECT_THAT(table.output, HasSubstr("| cecum_sim | 0.000 |"));
}

TEST(CliEvalMap, PerSequenceMapFoldersAreMatchedByName) {
  TempDir dir;
  const int64_t points = MakeDataAndMap(dir);
  ASSERT_GT(points, 0);
  const testing::CommandResult r = RunCli("eval-map --map " + dir.File("maps") + " --data " +
                                          dir.File("data") + " --format c3vd --json");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const nlohmann::json q = nlohmann::json::parse(r.output);
  ASSERT_EQ(q.at("sequences").size(), 1u);
  EXPECT_EQ(q["sequences"][0].at("sequence"), "cecum_sim");
  ExpectPerfect(q["sequences"][0], points);
  EXPECT_EQ(q.at("ate"), q["sequences"][0].at("ate"));  // the mean of one

  // A map folder of no sequence, and a map directory without its trajectory, are named.
  std::filesystem::create_directories(dir.File("maps/sigmoid_sim"));
  std::filesystem::copy_file(dir.File("maps/cecum_sim/map.ply"),
                             dir.File("maps/sigmoid_sim/map.ply"));
  const testing::CommandResult unmatched = RunCli(
      "eval-map --map " + dir.File("maps") + " --data " + dir.File("data") + " --format c3vd",
      true);
  EXPECT_NE(unmatched.exit_code, 0);
  EXPECT_THAT(unmatched.output, HasSubstr("maps/sigmoid_sim matches no sequence"));
  EXPECT_THAT(unmatched.output, HasSubstr("of --data " + dir.File("data")));
  std::filesystem::remove(dir.File("maps/cecum_sim/trajectory.txt"));
  const testing::CommandResult missing =
      RunCli("eval-map --map " + dir.File("maps/cecum_sim") + " --data " +
                 dir.File("data/cecum_sim") + " --format c3vd",
             true);
  EXPECT_NE(missing.exit_code, 0);
  EXPECT_THAT(missing.output, HasSubstr("cecum_sim/trajectory.txt not found"));
}

}  // namespace
}  // namespace colon3r
