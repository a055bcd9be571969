// configs/paper.pbtxt on the GPU (device tool; skipped without CUDA): three stage-2 updates of the
// paper's configuration at 518 x 518 — VGGT-1B, LoRA r16 on the last 12 global blocks, 3 source +
// 1 target microbatch of 8 frames, Colon3R mode — from random VGGT-1B weights written in the
// official checkpoint format (official key names, no metadata: loaded as `model.weights` of a
// user's download would be), through `colon3r bench-update`, which reports the time and the peak
// memory per update. The only changes to the file are the data roots (simulated data in the same
// three layouts), the run folder and the weights path.
#include <gmock/gmock.h>
#include <google/protobuf/text_format.h>
#include <gtest/gtest.h>

#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>

#include "colon3r/core/config.hpp"
#include "colon3r/idl/colon3r_config.pb.h"
#include "colon3r/tensor/tensor_io.hpp"
#include "colon3r/tensor/torch_compat.hpp"
#include "colon3r/testing/command.hpp"
#include "colon3r/testing/paths.hpp"
#include "cli_test_util.hpp"

namespace colon3r {
namespace {

using ::colon3r::testing::Cli;
using ::colon3r::testing::CommandResult;
using ::colon3r::testing::RunCommand;
using ::colon3r::testing::TempDir;

TEST(PaperConfigGpu, ThreeUpdatesOfThePapersConfigurationFromOfficialFormatWeights) {
  if (!CudaAvailable()) GTEST_SKIP() << "no CUDA device (run through the device tool)";
  TempDir dir;
  const std::string data = dir.File("data");
  for (const auto& [domain, format, seed] :
       {std::tuple<const char*, const char*, int>{"phantom", "c3vd", 1},
        {"synthetic", "simcol3d", 2},
        {"invivo", "video", 3}}) {
    const CommandResult r = RunCommand(
        Cli(std::string("simulate --domain ") + domain + " --format " + format +
            " --frames 16 --seed " + std::to_string(seed) + " --size 518x518 --out " + data + "/" +
            domain),
        true);
    ASSERT_EQ(r.exit_code, 0) << r.output;
  }
  // Random VGGT-1B weights in the official format: the CLI's random Theta_0, its metadata dropped.
  config::Colon3rConfig paper;
  ASSERT_TRUE(LoadConfig(std::string(COLON3R_SOURCE_DIR) + "/configs/paper.pbtxt", &paper).ok());
  const std::string run_dir = dir.File("run");
  paper.mutable_run()->set_dir(run_dir);
  paper.mutable_data()->clear_source();
  for (const auto& [domain, format] : {std::pair<const char*, const char*>{"phantom", "c3vd"},
                                       {"synthetic", "simcol3d"}}) {
    auto* s = paper.mutable_data()->add_source();
    s->set_format(format);
    s->set_root(data + "/" + domain);
  }
  paper.mutable_data()->mutable_target()->set_root(data + "/invivo");
  paper.mutable_data()->mutable_target()->set_format("video");
  const std::string official = dir.File("model.safetensors");
  paper.mutable_model()->set_weights(official);
  std::string text;
  ASSERT_TRUE(google::protobuf::TextFormat::PrintToString(paper, &text));
  const std::string config = dir.File("paper.pbtxt");
  std::ofstream(config) << text;
  const CommandResult w = RunCommand(
      Cli("bench-update --config " + config + " --random-theta0 --updates 1 --warmup 0"), true);
  ASSERT_EQ(w.exit_code, 0) << w.output;
  const std::string random = run_dir + "/bench/theta0-random-vggt_1b.safetensors";
  {
    auto tensors = ReadSafetensorsFile(random);
    ASSERT_TRUE(tensors.ok()) << tensors.status().ToString();
    std::vector<std::pair<std::string, at::Tensor>> list(tensors->begin(), tensors->end());
    ASSERT_TRUE(WriteSafetensorsFile(official, list, {}).ok());
  }
  const std::string json = dir.File("bench.json");
  const CommandResult r = RunCommand(Cli("bench-update --config " + config + " --init " + official +
                                         " --updates 3 --warmup 1 --json " + json),
                                     true);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  std::cout << r.output;
  std::ifstream in(json);
  const nlohmann::json j = nlohmann::json::parse(in);
  EXPECT_EQ(j["image_size"], 518);
  EXPECT_EQ(j["source_microbatches"], 3);
  EXPECT_EQ(j["updates"], 3);
  const double ms = j["phases"]["update"]["median_ms"];
  const double peak = j["student_step_peak_gib"];
  RecordProperty("update_median_ms", std::to_string(ms));
  RecordProperty("student_step_peak_gib", std::to_string(peak));
  std::cout << "paper configuration: " << ms << " ms per update (median of 3), peak "
            << peak << " GiB during the student step, student card "
            << j["student_card_peak_gib"].get<double>() << " GiB\n";
  EXPECT_GT(ms, 0);
  EXPECT_GT(peak, 0);
}

}  // namespace
}  // namespace colon3r
