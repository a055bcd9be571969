// `colon3r simulate` -> `colon3r reliability` end to end with the real binary: the ground truth as
// teacher and student gives an accepted window whose report folder holds every term grid (PNG of
// the documented grid size), pairs.png, frames.png, summary.json and index.html, and whose printed
// summary matches summary.json; --start picks the window; --config's reliability section is
// applied; the tiny VGGT fixture can be the teacher; bad flags fail naming the flag.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <nlohmann/json.hpp>
#include <string>
#include <utility>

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

constexpr int kFrames = 4;
const char* const kTerms[] = {"m",       "eta_conf", "eta_dep", "eta_cyc",
                              "eta_vis", "eta_app",  "w_pix",   "w"};

// Width and height from a PNG's IHDR chunk ({0, 0} when the file is not a PNG).
std::pair<uint32_t, uint32_t> PngSize(const std::string& path) {
  std::ifstream file(path, std::ios::binary);
  unsigned char header[24] = {};
  file.read(reinterpret_cast<char*>(header), sizeof(header));
  const unsigned char signature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  if (!file || !std::equal(signature, signature + 8, header)) return {0, 0};
  auto be32 = [&](int at) {
    return (uint32_t{header[at]} << 24) | (uint32_t{header[at + 1]} << 16) |
           (uint32_t{header[at + 2]} << 8) | uint32_t{header[at + 3]};
  };
  return {be32(16), be32(20)};
}

nlohmann::json ReadJson(const std::string& path) {
  std::ifstream file(path);
  return nlohmann::json::parse(file);
}

class CliReliabilityTest : public ::testing::Test {
 protected:
  void SetUp() override {
    if (RunCommand(Cli("help reliability")).exit_code != 0) {
      GTEST_SKIP() << "this build has no `colon3r reliability` (colon3r::pipeline not built)";
    }
    // 8 frames at 112 x 84 with ground truth: two 4-frame windows at the input size.
    const CommandResult sim =
        RunCommand(Cli("simulate --domain synthetic --format video --frames 8 --seed 5 "
                       "--size 112x84 --out " +
                       data_ + "/seq_a"),
                   /*merge_stderr=*/true);
    ASSERT_EQ(sim.exit_code, 0) << sim.output;
  }

  std::string Args(const std::string& out) const {
    return "reliability --data " + data_ + " --format video --window-frames 4 --image-size 112 " +
           "--out " + out;
  }

  TempDir dir_;
  std::string data_ = dir_.File("data");
};

TEST_F(CliReliabilityTest, GroundTruthWindowWritesEveryFileAndPrintsTheSummary) {
  const std::string out = dir_.File("report");
  const CommandResult r = RunCommand(Cli(Args(out)));
  ASSERT_EQ(r.exit_code, 0) << RunCommand(Cli(Args(out)), true).output;
  EXPECT_THAT(r.output, HasSubstr("window: seq_a from frame 0, 4 frames of 112x84 px, 12 pairs"));
  EXPECT_THAT(r.output, HasSubstr("teacher: ground truth"));
  EXPECT_THAT(r.output, HasSubstr("student: teacher depth"));
  EXPECT_THAT(r.output, HasSubstr("w_seq: 1 (c_img 1, c_geo 1, rho_n 1.0000"));
  EXPECT_THAT(r.output, HasSubstr("reason: -"));
  EXPECT_THAT(r.output, HasSubstr("report: " + out + "/index.html"));

  const nlohmann::json j = ReadJson(out + "/summary.json");
  EXPECT_EQ(j["w_seq"], true);
  EXPECT_EQ(j["sequence"], "seq_a");
  EXPECT_EQ(j["start"], 0);
  const double s_k = j["mean_weight"].get<double>();
  EXPECT_GT(s_k, 0.0);
  char line[64];
  std::snprintf(line, sizeof(line), "S_k: %.6f", s_k);
  EXPECT_THAT(r.output, HasSubstr(line));
  for (const char* term : kTerms) {
    std::snprintf(line, sizeof(line), " %s %.4f", term, j["term_means"][term].get<double>());
    EXPECT_THAT(r.output, HasSubstr(line)) << term;
  }

  // Default tile width 160: tiles of 160 x 120, all term grids of one size, an S x S grid.
  const auto [width, height] = PngSize(out + "/m.png");
  EXPECT_GE(width, static_cast<uint32_t>(kFrames * 160));
  EXPECT_GE(height, static_cast<uint32_t>(kFrames * 120));
  EXPECT_LT(width, static_cast<uint32_t>(kFrames * 160 + 200));
  EXPECT_LT(height, static_cast<uint32_t>(kFrames * 120 + 100));
  for (const char* term : kTerms) {
    EXPECT_EQ(PngSize(out + "/" + term + ".png"), std::make_pair(width, height)) << term;
  }
  for (const char* name : {"pairs.png", "frames.png"}) {
    EXPECT_GT(PngSize(out + "/" + name).first, 0u) << name;
  }
  EXPECT_TRUE(fs::is_regular_file(out + "/index.html"));
}

TEST_F(CliReliabilityTest, StartPicksTheWindowAndConfigSetsTheOptions) {
  // rho_max 0.9 < rho_n = 1 (student = teacher): the scale gate rejects the window.
  const std::string config = dir_.File("rel.pbtxt");
  std::ofstream(config) << "reliability { rho_max: 0.9 }\n";
  const std::string out = dir_.File("report");
  const CommandResult r = RunCommand(Cli(Args(out) + " --start 3 --config " + config));
  ASSERT_EQ(r.exit_code, 0)
      << RunCommand(Cli(Args(out) + " --start 3 --config " + config), true).output;
  EXPECT_THAT(r.output, HasSubstr("from frame 3"));
  EXPECT_THAT(r.output, HasSubstr("w_seq: 0"));
  EXPECT_THAT(r.output, HasSubstr("scale ratio 1 outside [0.5, 0.9]"));
  const nlohmann::json j = ReadJson(out + "/summary.json");
  EXPECT_EQ(j["start"], 3);
  EXPECT_EQ(j["w_seq"], false);
  EXPECT_THAT(j["reason"].get<std::string>(), HasSubstr("scale ratio"));
  EXPECT_EQ(j["mean_weight"].get<double>(), 0.0);
}

TEST_F(CliReliabilityTest, TinyCheckpointCanBeTheTeacher) {
  // Tracked in tests/fixtures/: missing means a broken checkout, not an optional input.
  ASSERT_TRUE(fs::is_regular_file(TinyCheckpoint())) << "missing fixture " << TinyCheckpoint();
  const std::string out = dir_.File("report");
  // A random model's field of view can be degenerate: the calibrated camera.
  const std::string args =
      Args(out) + " --teacher " + TinyCheckpoint() + " --intrinsics calibrated";
  const CommandResult r = RunCommand(Cli(args));
  ASSERT_EQ(r.exit_code, 0) << RunCommand(Cli(args), true).output;
  EXPECT_THAT(r.output, HasSubstr("teacher: " + TinyCheckpoint() + " (calibrated K)"));
  const nlohmann::json j = ReadJson(out + "/summary.json");
  EXPECT_TRUE(j.contains("w_seq"));
  for (const char* term : kTerms) {
    EXPECT_GT(PngSize(out + "/" + term + ".png").first, 0u) << term;
  }
}

TEST_F(CliReliabilityTest, ErrorsNameTheFlag) {
  const std::string out = dir_.File("report");
  CommandResult r = RunCommand(Cli("reliability --data " + data_ + " --format avi --out " + out),
                               /*merge_stderr=*/true);
  EXPECT_NE(r.exit_code, 0);
  EXPECT_THAT(r.output, HasSubstr("--format"));
  EXPECT_THAT(r.output, HasSubstr("avi"));

  r = RunCommand(Cli(Args(out) + " --start 6"), true);  // frames 6..9 of 8
  EXPECT_NE(r.exit_code, 0);
  EXPECT_THAT(r.output, HasSubstr("--start 6"));

  r = RunCommand(Cli(Args(out) + " --teacher " + dir_.File("missing.safetensors")), true);
  EXPECT_NE(r.exit_code, 0);
  EXPECT_THAT(r.output, HasSubstr("--teacher"));
  EXPECT_THAT(r.output, HasSubstr("missing.safetensors"));

  r = RunCommand(Cli(Args(out) + " --config " + dir_.File("missing.pbtxt")), true);
  EXPECT_NE(r.exit_code, 0);
  EXPECT_THAT(r.output, HasSubstr("--config"));
}

// --redact leaves out every picture that shows frames (frames.png, the term grids), keeps the
// numbers; --repeat times the reliability and writes the times as JSON.
TEST_F(CliReliabilityTest, RedactedReportHasNoFramePicturesAndRepeatTimesTheRuns) {
  const std::string out = dir_.File("redacted");
  const std::string json = dir_.File("times.json");
  const CommandResult r =
      RunCommand(Cli(Args(out) + " --redact --repeat 2 --json " + json), /*merge_stderr=*/true);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_FALSE(fs::exists(out + "/frames.png"));
  for (const char* term : kTerms) EXPECT_FALSE(fs::exists(out + "/" + term + ".png")) << term;
  EXPECT_TRUE(fs::exists(out + "/pairs.png"));
  EXPECT_EQ(ReadJson(out + "/summary.json")["redacted"], true);
  std::ifstream html(out + "/index.html");
  const std::string page((std::istreambuf_iterator<char>(html)), std::istreambuf_iterator<char>());
  EXPECT_THAT(page, HasSubstr("redacted"));
  EXPECT_EQ(page.find("frames.png"), std::string::npos);
  const nlohmann::json times = ReadJson(json);
  EXPECT_EQ(times["runs_ms"].size(), 2u);
  EXPECT_EQ(times["pairs"], kFrames * (kFrames - 1));
  EXPECT_GT(times["median_ms"].get<double>(), 0.0);
  EXPECT_THAT(r.output, HasSubstr("| cpu | one pass | 4 | 112x84 | 12 | 2 |"));
  EXPECT_EQ(times["pixel_terms"], "one pass");
  // The operator census of one more run: hundreds of ATen operators, no device read on the CPU,
  // the bytes of at least the 12 pairs' maps.
  EXPECT_THAT(r.output, HasSubstr("| census | ATen ops | host syncs | input MB |"));
  EXPECT_GT(times["census"]["ops"].get<int64_t>(), 100);
  EXPECT_EQ(times["census"]["host_syncs"].get<int64_t>(), 0);
  EXPECT_GT(times["census"]["input_mb"].get<double>(), 12 * 112 * 84 * 4 / 1e6);
  EXPECT_FALSE(times["census"]["top"].empty());
}

// What the CLI writes is the owner's only (umask 077), unless COLON3R_UMASK says otherwise; a
// mask that is not octal is refused, naming the variable.
TEST_F(CliReliabilityTest, WrittenFilesAreOwnerOnlyUnlessColon3rUmaskSaysOtherwise) {
  auto mode = [](const std::string& path) {
    return static_cast<unsigned>(fs::status(path).permissions() & fs::perms::all);
  };
  const std::string own = dir_.File("own");
  ASSERT_EQ(RunCommand(Cli(Args(own))).exit_code, 0);
  EXPECT_EQ(mode(own), 0700u);
  EXPECT_EQ(mode(own + "/index.html"), 0600u);
  EXPECT_EQ(mode(own + "/frames.png"), 0600u);
  EXPECT_EQ(mode(data_ + "/seq_a/video.avi"), 0600u);  // the simulator's video (SetUp)
  const std::string shared = dir_.File("shared");
  ASSERT_EQ(RunCommand("COLON3R_UMASK=022 " + Cli(Args(shared))).exit_code, 0);
  EXPECT_EQ(mode(shared), 0755u);
  EXPECT_EQ(mode(shared + "/index.html"), 0644u);
  const CommandResult bad = RunCommand("COLON3R_UMASK=rw " + Cli(Args(dir_.File("bad"))), true);
  EXPECT_EQ(bad.exit_code, 2);
  EXPECT_THAT(bad.output, HasSubstr("COLON3R_UMASK = \"rw\": expected an octal"));
}

}  // namespace
}  // namespace colon3r
