// `colon3r study`: a two-seed, two-mode, few-update study on simulated data writes Tables I and
// II, study.json (means, intervals, paired differences, the validation choice) and the plots; the
// same study killed with SIGKILL mid-run and started again ends with the same study.json, byte for
// byte (one thread, CPU).
#include <gmock/gmock.h>
#include <fcntl.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <thread>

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
using ::testing::HasSubstr;

std::string Read(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

class CliStudyTest : public ::testing::Test {
 protected:
  void SetUp() override {
    if (RunCommand(Cli("help study")).exit_code != 0) {
      GTEST_SKIP() << "this build has no `colon3r study` (colon3r::report not built)";
    }
    const std::string data = dir_.File("data");
    struct Set {
      const char* domain;
      const char* format;
      const char* name;
      int seed;
    };
    for (const Set& s : {Set{"phantom", "c3vd", "train/phantom", 1},
                         Set{"invivo", "video", "train/invivo", 3},
                         Set{"phantom", "c3vd", "heldout/phantom", 101},
                         Set{"invivo", "video", "heldout/invivo", 102},
                         Set{"invivo", "video", "validation/invivo", 201}}) {
      const CommandResult r = RunCommand(
          Cli(std::string("simulate --domain ") + s.domain + " --format " + s.format +
              " --frames 8 --seed " + std::to_string(s.seed) + " --size 56x42 --out " + data +
              "/" + s.name),
          true);
      ASSERT_EQ(r.exit_code, 0) << r.output;
    }
    std::ofstream c(config_);
    c << "logging { level: \"info\" }\nwindow { frames: 4 }\n"
      << "model { preset: \"tiny\" image_size: 56 }\n"
      << "source { updates: 6 optimizer { peak_lr: 1e-3 warmup_updates: 1 } }\n"
      << "optimizer { peak_lr: 3e-4 warmup_updates: 1 }\n"
      << "lora { rank: 4 alpha: 4 last_global_blocks: 4 }\n"
      << "adaptation { updates: 4 source_microbatches: 1 mode: \"colon3r\"\n"
      << "  gate { hold_updates: 1 ema_momentum: 0.9 tau_sup: 0.01 } }\n"
      << "data {\n  source { format: \"c3vd\" root: \"" << data << "/train/phantom\" }\n"
      << "  target { format: \"video\" root: \"" << data << "/train/invivo\" }\n}\n"
      << "run { dir: \"unused\" checkpoint_every: 1 threads: 1 }\n"
      << "study {\n"
      << "  eval { name: \"phantom\" role: \"source\" data { format: \"c3vd\" root: \"" << data
      << "/heldout/phantom\" } }\n"
      << "  eval { name: \"invivo\" role: \"target\" data { format: \"video\" root: \"" << data
      << "/heldout/invivo\" } }\n"
      << "  validation { format: \"video\" root: \"" << data << "/validation/invivo\" }\n"
      << "  select { field: \"adaptation.lambda_t_end\" values: \"0.25\" values: \"1.0\" }\n"
      << "  bootstrap_resamples: 200\n}\n";
    ASSERT_TRUE(c.good());
  }

  // At info level whatever COLON3R_LOG_LEVEL says (ctest sets warn): the progress lines are
  // part of what is checked.
  std::string Study(const std::string& out) const {
    return "env COLON3R_LOG_LEVEL=info " +
           Cli("study --config " + config_ + " --seeds 0,1 --modes colon3r,source_only --out " + out);
  }

  TempDir dir_;
  std::string config_ = dir_.File("study.pbtxt");
};

TEST_F(CliStudyTest, ATwoSeedStudyWritesBothTablesAndSurvivesAKill) {
  const std::string a = dir_.File("a");
  const CommandResult r = RunCommand(Study(a), true);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_THAT(r.output, HasSubstr("Table I."));
  EXPECT_THAT(r.output, HasSubstr("Table II."));
  EXPECT_THAT(r.output, HasSubstr("study step"));  // the progress lines
  EXPECT_THAT(r.output, HasSubstr("ETA"));
  const std::string json_a = Read(a + "/study.json");
  const nlohmann::json j = nlohmann::json::parse(json_a);
  EXPECT_EQ(j["seeds"], nlohmann::json({0, 1}));
  EXPECT_EQ(j["modes"], nlohmann::json({"source_only", "colon3r"}));
  ASSERT_TRUE(j["selection"].is_object());
  EXPECT_THAT(j["selection"]["chosen_on"].get<std::string>(), HasSubstr("validation/invivo"));
  const std::string chosen = j["selection"]["chosen"];
  EXPECT_TRUE(chosen == "0.25" || chosen == "1.0") << chosen;
  EXPECT_EQ(j["selection"]["validation_cv_rel"].size(), 2u);
  for (const char* set : {"phantom", "invivo"}) {
    const auto& res = j["results"][set];
    for (const char* arm : {"theta0", "source_only", "colon3r"}) {
      ASSERT_TRUE(res.contains(arm)) << set << " " << arm;
      const auto& m = res[arm]["abs_rel"];
      EXPECT_EQ(m["n"], 2);
      EXPECT_EQ(m["per_seed"].size(), 2u);
      EXPECT_TRUE(m["mean"].is_number());
      EXPECT_TRUE(m["ci95"].is_number());
    }
    const auto& p = res["colon3r"]["abs_rel"];
    ASSERT_TRUE(p.contains("paired_diff")) << set;
    EXPECT_EQ(p["paired_ci95"].size(), 2u);
    EXPECT_LE(p["paired_ci95"][0].get<double>(), p["paired_ci95"][1].get<double>());
    EXPECT_GE(p["seeds_better"].get<int>(), 0);
    EXPECT_LE(p["seeds_better"].get<int>(), 2);
    EXPECT_FALSE(res["source_only"]["abs_rel"].contains("paired_diff"));
  }
  for (const char* f : {"table1.md", "table2.md", "study.html", "plots/invivo_abs_rel.png",
                        "plots/phantom_delta1.png", "plots/gate_seed0.png",
                        "plots/gate_seed1.png"}) {
    EXPECT_TRUE(fs::exists(a + "/" + f)) << f;
  }
  EXPECT_THAT(Read(a + "/table1.md"), HasSubstr("Theta_0 (stage 1)"));
  EXPECT_THAT(Read(a + "/table2.md"), HasSubstr("Delta AbsRel [95 % CI]"));

  // The same study killed as soon as the second seed's stage 2 began, then started again.
  const std::string b = dir_.File("b");
  const pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    const int null = open("/dev/null", O_WRONLY);
    dup2(null, 1);
    dup2(null, 2);
    const std::string command = "exec " + Study(b);  // the shell becomes colon3r (same pid)
    execl("/bin/sh", "sh", "-c", command.c_str(), static_cast<char*>(nullptr));
    _exit(127);
  }
  const std::string marker = b + "/seed1/checkpoints/source_only.state.safetensors";
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::minutes(5);
  int status = 0;
  bool exited = false;
  while (!fs::exists(marker) && std::chrono::steady_clock::now() < deadline) {
    if (waitpid(pid, &status, WNOHANG) == pid) {
      exited = true;
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  if (!exited) {
    kill(pid, SIGKILL);
    waitpid(pid, &status, 0);
  }
  ASSERT_FALSE(exited) << "the study ended before the kill point";
  ASSERT_FALSE(fs::exists(b + "/study.json"));
  const CommandResult again = RunCommand(Study(b), true);
  ASSERT_EQ(again.exit_code, 0) << again.output;
  EXPECT_THAT(again.output, HasSubstr("reused"));
  EXPECT_EQ(Read(b + "/study.json"), json_a) << "a killed and resumed study differs";
}

TEST_F(CliStudyTest, AStudyWithoutTheBaselineOrWithABadSeedListIsRefused) {
  CommandResult r = RunCommand(Cli("study --config " + config_ + " --modes colon3r --out " +
                                   dir_.File("x")),
                               true);
  EXPECT_NE(r.exit_code, 0);
  EXPECT_THAT(r.output, HasSubstr("must include source_only"));
  r = RunCommand(Cli("study --config " + config_ + " --seeds 0,x --out " + dir_.File("y")), true);
  EXPECT_NE(r.exit_code, 0);
  EXPECT_THAT(r.output, HasSubstr("--seeds '0,x'"));
}

}  // namespace
}  // namespace colon3r
