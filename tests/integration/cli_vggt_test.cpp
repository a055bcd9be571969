// `colon3r predict` and `colon3r vggt-loss` end to end on the official-implementation fixture:
// the real binary, real files, numbers compared with the fixture's stored outputs.
#include <ATen/ATen.h>

#include <sys/wait.h>

#include <array>
#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <string>

#include "colon3r/tensor/tensor_io.hpp"
#include "colon3r/testing/command.hpp"
#include "colon3r/testing/paths.hpp"
#include "colon3r/testing/status_matchers.hpp"

namespace colon3r {
namespace {

using ::colon3r::testing::TempDir;

std::string Fixture(const std::string& name) {
  return colon3r::testing::FixturesDir() + "/vggt-tiny/" + name;
}

// Runs a command line; returns (exit code, stdout).
std::pair<int, std::string> RunCommand(const std::string& command) {
  const colon3r::testing::CommandResult r = colon3r::testing::RunCommand(command);
  return {r.exit_code, r.output};
}

double RelativeError(const at::Tensor& a, const at::Tensor& reference) {
  return ((a.to(at::kDouble) - reference.to(at::kDouble)).abs().max() /
          reference.to(at::kDouble).abs().max())
      .item<double>();
}

TEST(CliPredict, ReproducesTheOfficialOutputsInFloat64) {
  TempDir dir;
  const std::string images = dir.File("images.safetensors");
  ASSERT_OK_AND_ASSIGN(SafetensorsFile fixture, SafetensorsFile::Open(Fixture("tiny_case_rect.safetensors")));
  ASSERT_OK_AND_ASSIGN(at::Tensor input, ReadTensor(fixture, "images"));
  ASSERT_OK(WriteSafetensorsFile(images, {{"images", input}}));
  const std::string out = dir.File("out.safetensors");
  const auto [code, stdout_text] =
      RunCommand(std::string(COLON3R_CLI) + " predict --weights " + Fixture("tiny_weights.safetensors") +
          " --images " + images + " --out " + out + " --dtype f64");
  ASSERT_EQ(code, 0) << stdout_text;
  ASSERT_OK_AND_ASSIGN(SafetensorsFile predicted, SafetensorsFile::Open(out));
  for (const std::string key : {"pose_enc", "pose_enc_list.0", "pose_enc_list.3", "depth",
                                "depth_conf", "world_points", "world_points_conf"}) {
    ASSERT_OK_AND_ASSIGN(at::Tensor got, ReadTensor(predicted, key));
    ASSERT_OK_AND_ASSIGN(at::Tensor want, ReadTensor(fixture, "f64." + key));
    ASSERT_EQ(got.sizes(), want.sizes()) << key;
    EXPECT_LT(RelativeError(got, want), 2e-7) << key;  // fixture README: rect f64 ~1e-7
  }
  ASSERT_OK_AND_ASSIGN(at::Tensor extrinsics, ReadTensor(predicted, "extrinsics"));
  EXPECT_EQ(extrinsics.sizes(), (std::vector<int64_t>{1, 2, 3, 4}));
}

TEST(CliPredict, MissingImagesTensorIsNamed) {
  TempDir dir;
  const std::string images = dir.File("images.safetensors");
  ASSERT_OK(WriteSafetensorsFile(images, {{"frames", at::zeros({2, 3, 14, 14})}}));
  const colon3r::testing::CommandResult r = colon3r::testing::RunCommand(
      std::string(COLON3R_CLI) + " predict --weights " + Fixture("tiny_weights.safetensors") +
          " --images " + images + " --out " + dir.File("o.safetensors"),
      /*merge_stderr=*/true);
  EXPECT_NE(r.exit_code, 0);
  const std::string& text = r.output;
  EXPECT_NE(text.find("'images'"), std::string::npos) << text;
}

TEST(CliVggtLoss, GivesTheOfficialLossDictionary) {
  TempDir dir;
  ASSERT_OK_AND_ASSIGN(SafetensorsFile fixture, SafetensorsFile::Open(Fixture("tiny_case_square.safetensors")));
  std::vector<std::pair<std::string, at::Tensor>> pred, gt;
  for (const std::string& name : fixture.names()) {
    ASSERT_OK_AND_ASSIGN(at::Tensor t, ReadTensor(fixture, name));
    if (name.rfind("f64.", 0) == 0 && name.find("loss") == std::string::npos) {
      pred.emplace_back(name.substr(4), t);
    } else if (name.rfind("gt.", 0) == 0) {
      gt.emplace_back(name.substr(3), t);
    }
  }
  ASSERT_OK(WriteSafetensorsFile(dir.File("pred.safetensors"), pred));
  ASSERT_OK(WriteSafetensorsFile(dir.File("gt.safetensors"), gt));
  const auto [code, text] = RunCommand(std::string(COLON3R_CLI) + " vggt-loss --pred " +
                                dir.File("pred.safetensors") + " --gt " +
                                dir.File("gt.safetensors") + " --json");
  ASSERT_EQ(code, 0);
  const nlohmann::json json = nlohmann::json::parse(text);
  EXPECT_EQ(json.size(), 11u);
  for (auto it = json.begin(); it != json.end(); ++it) {
    ASSERT_OK_AND_ASSIGN(at::Tensor want, ReadTensor(fixture, "f64.loss." + it.key()));
    const double expected = want.item<double>();
    EXPECT_NEAR(it.value().get<double>(), expected, 1e-10 * std::abs(expected)) << it.key();
  }
}

}  // namespace
}  // namespace colon3r
