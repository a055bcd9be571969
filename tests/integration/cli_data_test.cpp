// `colon3r simulate` -> `colon3r inspect` end to end: the real binary writes each dataset layout
// and reads it back; the summaries agree with each other within the formats' quantisation.
#include <sys/wait.h>

#include <array>
#include <cmath>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>

#include "colon3r/testing/command.hpp"
#include "colon3r/testing/paths.hpp"
#include "colon3r/testing/status_matchers.hpp"

namespace colon3r {
namespace {

using ::colon3r::testing::TempDir;

std::pair<int, std::string> RunCli(const std::string& args) {
  const colon3r::testing::CommandResult r =
      colon3r::testing::RunCommand(std::string(COLON3R_CLI) + " " + args);
  return {r.exit_code, r.output};
}

nlohmann::json SimulateAndInspect(const TempDir& dir, const std::string& domain,
                                  const std::string& format) {
  const std::string out = dir.File(domain + "-" + format);
  const auto [sim_code, sim_text] =
      RunCli("simulate --domain " + domain + " --format " + format +
             " --frames 4 --seed 3 --size 48x40 --preview --out " + out);
  EXPECT_EQ(sim_code, 0) << sim_text;
  EXPECT_TRUE(std::ifstream(out + "/preview.png").good()) << out;
  const auto [code, text] = RunCli("inspect " + out + " --format " + format + " --json");
  EXPECT_EQ(code, 0) << text;
  return nlohmann::json::parse(text);
}

TEST(CliSimulateInspect, EveryFormatReadsBackWhatTheSimulatorWrote) {
  TempDir dir;
  const nlohmann::json c3vd = SimulateAndInspect(dir, "phantom", "c3vd");
  EXPECT_EQ(c3vd["frames"], 4);
  EXPECT_EQ(c3vd["width"], 48);
  EXPECT_EQ(c3vd["height"], 40);
  EXPECT_EQ(c3vd["camera"]["model"], "scaramuzza");
  EXPECT_GT(c3vd["depth_min_cm"].get<double>(), 0.0);
  EXPECT_LE(c3vd["depth_max_cm"].get<double>(), 10.0);  // C3VD saturates at 100 mm
  EXPECT_GT(c3vd["path_length_cm"].get<double>(), 0.0);

  const nlohmann::json simcol = SimulateAndInspect(dir, "synthetic", "simcol3d");
  EXPECT_EQ(simcol["frames"], 4);
  EXPECT_EQ(simcol["camera"]["model"], "pinhole");
  EXPECT_LE(simcol["depth_max_cm"].get<double>(), 20.0);  // SimCol3D saturates at 20 cm

  // The same domain and seed in two layouts: the same trajectory back, within the formats'
  // text precision (C3VD writes 10 significant digits in mm).
  const nlohmann::json video = SimulateAndInspect(dir, "phantom", "video");
  EXPECT_EQ(video["frames"], 4);
  EXPECT_NEAR(video["path_length_cm"].get<double>(), c3vd["path_length_cm"].get<double>(), 1e-6);
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 4; ++c) {
      EXPECT_NEAR(video["last_pose"][r][c].get<double>(), c3vd["last_pose"][r][c].get<double>(),
                  1e-6);
    }
  }
}

TEST(CliSimulateInspect, UnknownDomainAndFormatAreErrors) {
  TempDir dir;
  EXPECT_NE(RunCli("simulate --domain mars --format c3vd --out " + dir.File("x")).first, 0);
  EXPECT_NE(RunCli("simulate --domain phantom --format png --out " + dir.File("y")).first, 0);
  EXPECT_NE(RunCli("inspect " + dir.File("missing") + " --format c3vd").first, 0);
}

}  // namespace
}  // namespace colon3r
