#include "colon3r/core/config.hpp"

#include <fstream>

#include "colon3r/idl/colon3r_config.pb.h"
#include "colon3r/testing/paths.hpp"
#include "colon3r/testing/status_matchers.hpp"

namespace colon3r {
namespace {

using ::colon3r::testing::StatusIs;
using ::colon3r::testing::TempDir;
using ::testing::AllOf;
using ::testing::HasSubstr;

Status LoadText(const TempDir& dir, const std::string& text, config::Colon3rConfig* config) {
  const std::string path = dir.File("c.pbtxt");
  std::ofstream(path) << text;
  return LoadConfig(path, config);
}

TEST(Config, DefaultsAreThePapersValues) {
  const config::Colon3rConfig c;
  EXPECT_EQ(c.window().frames(), 8);
  EXPECT_EQ(c.lora().rank(), 16);
  EXPECT_EQ(c.lora().last_global_blocks(), 12);
  EXPECT_EQ(c.source().updates(), 4000);
  EXPECT_EQ(c.adaptation().updates(), 6000);
  EXPECT_EQ(c.adaptation().source_microbatches(), 3);
  EXPECT_DOUBLE_EQ(c.optimizer().peak_lr(), 2e-5);
  EXPECT_EQ(c.adaptation().gate().hold_updates(), 500);
  EXPECT_DOUBLE_EQ(c.adaptation().gate().ema_momentum(), 0.996);
  EXPECT_DOUBLE_EQ(c.adaptation().lambda_t_start(), 0.025);
  EXPECT_DOUBLE_EQ(c.adaptation().lambda_t_end(), 0.5);
  EXPECT_DOUBLE_EQ(c.adaptation().lambda_anc(), 0.05);
  EXPECT_DOUBLE_EQ(c.reliability().beta(), 0.1);
  EXPECT_DOUBLE_EQ(c.reliability().rho_min(), 0.5);
  EXPECT_DOUBLE_EQ(c.reliability().rho_max(), 2.0);
  EXPECT_DOUBLE_EQ(c.adaptation().gate().tau_sup(), 0.05);
  EXPECT_DOUBLE_EQ(c.adaptation().gate().tau_scale(), 0.15);
  EXPECT_TRUE(ValidateConfig(c).empty());
}

TEST(Config, ShippedConfigurationsLoad) {
  for (const char* name : {"defaults.pbtxt", "demo.pbtxt", "demo_gpu.pbtxt", "paper.pbtxt"}) {
    config::Colon3rConfig c;
    EXPECT_OK(LoadConfig(std::string(COLON3R_SOURCE_DIR) + "/configs/" + name, &c)) << name;
  }
}

TEST(Config, ThePapersConfigurationIsThePaperAndEveryOtherDefault) {
  config::Colon3rConfig paper, defaults;
  ASSERT_OK(LoadConfig(std::string(COLON3R_SOURCE_DIR) + "/configs/paper.pbtxt", &paper));
  ASSERT_OK(LoadConfig(std::string(COLON3R_SOURCE_DIR) + "/configs/defaults.pbtxt", &defaults));
  EXPECT_EQ(paper.model().preset(), "vggt_1b");
  EXPECT_FALSE(paper.model().weights().empty());
  EXPECT_EQ(paper.lora().rank(), 16);
  EXPECT_EQ(paper.lora().last_global_blocks(), 12);
  EXPECT_EQ(paper.source().updates(), 4000);
  EXPECT_EQ(paper.adaptation().updates(), 6000);
  EXPECT_EQ(paper.adaptation().source_microbatches(), 3);
  EXPECT_EQ(paper.adaptation().gate().hold_updates(), 500);
  EXPECT_DOUBLE_EQ(paper.adaptation().gate().ema_momentum(), 0.996);
  // Everything else at the paper's defaults: the same stage-2, LoRA, optimiser and reliability
  // settings as configs/defaults.pbtxt.
  EXPECT_EQ(paper.adaptation().gate().SerializeAsString(),
            defaults.adaptation().gate().SerializeAsString());
  EXPECT_DOUBLE_EQ(paper.adaptation().lambda_t_start(), defaults.adaptation().lambda_t_start());
  EXPECT_DOUBLE_EQ(paper.adaptation().lambda_t_end(), defaults.adaptation().lambda_t_end());
  EXPECT_DOUBLE_EQ(paper.adaptation().lambda_anc(), defaults.adaptation().lambda_anc());
  EXPECT_DOUBLE_EQ(paper.optimizer().peak_lr(), defaults.optimizer().peak_lr());
  EXPECT_EQ(paper.lora().SerializeAsString(), defaults.lora().SerializeAsString());
  config::ReliabilityConfig r = paper.reliability(), d = defaults.reliability();
  EXPECT_EQ(r.beta(), d.beta());
  EXPECT_EQ(r.rho_min(), d.rho_min());
  EXPECT_EQ(r.geo_fb_px(), d.geo_fb_px());
  EXPECT_EQ(r.eta_app_scale(), d.eta_app_scale());
  EXPECT_EQ(paper.study().eval_size(), 3);
  EXPECT_TRUE(paper.study().has_validation());
}

TEST(Config, ReadsValuesAndKeepsDefaultsForTheRest) {
  TempDir dir;
  config::Colon3rConfig c;
  ASSERT_OK(LoadText(dir, "# comment\nadaptation {\n  gate { tau_sup: 0.2 }\n  updates: 10\n}\n", &c));
  EXPECT_DOUBLE_EQ(c.adaptation().gate().tau_sup(), 0.2);
  EXPECT_EQ(c.adaptation().updates(), 10);
  EXPECT_DOUBLE_EQ(c.adaptation().gate().ema_momentum(), 0.996);
}

TEST(Config, UnknownFieldNamesFileLineAndField) {
  TempDir dir;
  config::Colon3rConfig c;
  EXPECT_THAT(LoadText(dir, "window { frames: 8 }\nadaptation {\n  gate { tau: 0.2 }\n}\n", &c),
              StatusIs(StatusCode::kInvalidArgument,
                       AllOf(HasSubstr("c.pbtxt:3:"), HasSubstr("\"tau\""))));
}

TEST(Config, DeviceNamesAreCheckedWhenTheFileIsRead) {
  TempDir dir;
  config::Colon3rConfig c;
  EXPECT_THAT(LoadText(dir, "run { device: \"cuda:99999999999\" }\n", &c),
              StatusIs(StatusCode::kInvalidArgument,
                       HasSubstr("c.pbtxt:1: run.device = \"cuda:99999999999\": must be cpu")));
  EXPECT_THAT(LoadText(dir, "pipeline {\n  teacher { device: \"gpu0\" }\n}\n", &c),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("c.pbtxt:2: pipeline.teacher.device")));
  for (const char* ok : {"cpu", "cuda", "cuda:0", "cuda:63"}) {
    EXPECT_TRUE(LoadText(dir, std::string("run { device: \"") + ok + "\" }\n", &c).ok()) << ok;
  }
  EXPECT_FALSE(LoadText(dir, "run { device: \"cuda:64\" }\n", &c).ok());
  EXPECT_FALSE(LoadText(dir, "run { device: \"cuda:\" }\n", &c).ok());
  ASSERT_OK_AND_ASSIGN(const DeviceName card, ParseDeviceName("cuda:7", "--device"));
  EXPECT_TRUE(card.cuda);
  EXPECT_EQ(card.index, 7);
  EXPECT_THAT(ParseDeviceName("cuda:-1", "--device").status(),
              StatusIs(StatusCode::kInvalidArgument,
                       HasSubstr("--device = \"cuda:-1\": expected cpu, cuda or cuda:N")));
}

TEST(Config, WrongTypeNamesTheLine) {
  TempDir dir;
  config::Colon3rConfig c;
  EXPECT_THAT(LoadText(dir, "window {\n  frames: \"eight\"\n}\n", &c),
              StatusIs(StatusCode::kInvalidArgument, AllOf(HasSubstr("c.pbtxt:2:"),
                                                           HasSubstr("frames"))));
}

TEST(Config, BadValueNamesFileLineFieldValueAndConstraint) {
  TempDir dir;
  config::Colon3rConfig c;
  EXPECT_THAT(
      LoadText(dir, "seed: 3\nadaptation {\n  updates: 5\n  gate {\n    ema_momentum: 1.5\n  }\n}\n",
               &c),
      StatusIs(StatusCode::kInvalidArgument,
               AllOf(HasSubstr("c.pbtxt:5: adaptation.gate.ema_momentum = 1.5"),
                     HasSubstr("must be in [0, 1)"))));
  EXPECT_THAT(LoadText(dir, "reliability { rho_min: 3 rho_max: 2 }\n", &c),
              StatusIs(StatusCode::kInvalidArgument,
                       HasSubstr("c.pbtxt:1: reliability.rho_max = 2: must be >= reliability.rho_min")));
  EXPECT_THAT(LoadText(dir, "logging { level: \"loud\" }\n", &c),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("logging.level = \"loud\"")));
}

TEST(Config, MissingFileIsNotFound) {
  config::Colon3rConfig c;
  EXPECT_THAT(LoadConfig("/nonexistent/x.pbtxt", &c),
              StatusIs(StatusCode::kNotFound, HasSubstr("/nonexistent/x.pbtxt")));
}

}  // namespace
}  // namespace colon3r
