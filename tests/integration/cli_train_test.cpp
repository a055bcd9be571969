// `colon3r train-source` killed with SIGKILL mid-run and started again reproduces the
// uninterrupted run (log lines and final weights, bit for bit: one thread, CPU); `colon3r adapt`
// with a bad --mode fails naming adaptation.mode.
#include <ATen/ATen.h>
#include <fcntl.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <map>
#include <regex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "colon3r/tensor/tensor_io.hpp"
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

constexpr int kUpdates = 8;

std::vector<std::string> ReadLines(const std::string& path) {
  std::vector<std::string> lines;
  std::ifstream in(path);
  std::string line;
  while (std::getline(in, line)) lines.push_back(line);
  return lines;
}

// Complete lines (ending in '\n') of a file another process is appending to.
size_t CompleteLines(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  size_t n = 0;
  char c;
  while (in.get(c)) n += (c == '\n');
  return n;
}

class CliTrainTest : public ::testing::Test {
 protected:
  void SetUp() override {
    if (RunCommand(Cli("help train-source")).exit_code != 0) {
      GTEST_SKIP() << "this build has no `colon3r train-source` (colon3r::pipeline not built)";
    }
    std::ofstream config(config_);
    config << "logging { level: \"info\" }\n"
           << "seed: 3\n"
           << "window { frames: 4 }\n"
           << "model { preset: \"tiny\" image_size: 112 }\n"
           << "source { updates: " << kUpdates
           << " optimizer { peak_lr: 1e-3 warmup_updates: 2 } }\n"
           << "data {\n"
           << "  source { format: \"c3vd\" root: \"" << data_ << "/phantom\" }\n"
           << "  source { format: \"simcol3d\" root: \"" << data_ << "/synthetic\" }\n"
           << "}\n"
           << "run { dir: \"" << dir_.File("unused") << "\" checkpoint_every: 2 threads: 1 }\n";
    ASSERT_TRUE(config.good());
  }

  // 12 frames of the phantom (C3VD layout) and synthetic (SimCol3D layout) domains at the tiny
  // model's input size: 3 + 3 windows of 4 frames.
  void Simulate() {
    for (const char* spec : {"phantom c3vd 1", "synthetic simcol3d 2"}) {
      std::istringstream in(spec);
      std::string domain, format, seed;
      in >> domain >> format >> seed;
      const CommandResult sim =
          RunCommand(Cli("simulate --domain " + domain + " --format " + format +
                         " --frames 12 --seed " + seed + " --size 112x84 --out " + data_ + "/" +
                         domain),
                     /*merge_stderr=*/true);
      ASSERT_EQ(sim.exit_code, 0) << sim.output;
    }
  }

  TempDir dir_;
  std::string data_ = dir_.File("data");
  std::string config_ = dir_.File("train.pbtxt");
};

TEST_F(CliTrainTest, SigkillThenRestartReproducesTheUninterruptedRun) {
  Simulate();
  ASSERT_FALSE(HasFatalFailure());
  const std::string a = dir_.File("a"), b = dir_.File("b");
  const CommandResult ra =
      RunCommand(Cli("train-source --config " + config_ + " --run-dir " + a), true);
  ASSERT_EQ(ra.exit_code, 0) << ra.output;
  EXPECT_THAT(ra.output, HasSubstr("theta0: " + std::to_string(kUpdates) + " updates"));
  const std::string log_a = a + "/logs/theta0.jsonl";
  ASSERT_EQ(ReadLines(log_a).size(), static_cast<size_t>(kUpdates));

  // The run to kill: the real binary as a child process, its output to a file.
  const std::string log_b = b + "/logs/theta0.jsonl";
  const std::string state_b = b + "/checkpoints/theta0.state.safetensors";
  const std::string child_out = dir_.File("child.out");
  const std::string cli = COLON3R_CLI;
  std::vector<std::string> args = {cli, "train-source", "--config", config_, "--run-dir", b};
  std::vector<char*> argv;
  for (std::string& s : args) argv.push_back(s.data());
  argv.push_back(nullptr);
  const pid_t pid = ::fork();
  ASSERT_GE(pid, 0) << "fork failed";
  if (pid == 0) {
    const int fd = ::open(child_out.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    if (fd >= 0) {
      ::dup2(fd, 1);
      ::dup2(fd, 2);
    }
    ::execv(argv[0], argv.data());
    ::_exit(127);
  }
  // Until the state file of update 2 exists (written right after the log line of update 2), then
  // SIGKILL: no chance to clean up, possibly in the middle of a log line.
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(120);
  bool exited = false;
  int status = 0;
  while (std::chrono::steady_clock::now() < deadline) {
    if (fs::exists(state_b) && CompleteLines(log_b) >= 2) break;
    if (::waitpid(pid, &status, WNOHANG) == pid) {
      exited = true;
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  if (!exited) {
    ::kill(pid, SIGKILL);
    ASSERT_EQ(::waitpid(pid, &status, 0), pid);
  }
  {
    std::ifstream in(child_out);
    const std::string out((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    ASSERT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL)
        << "the child was not killed mid-run (it ended first, or the state file never came):\n"
        << out;
  }
  const size_t lines_at_kill = CompleteLines(log_b);
  ASSERT_GE(lines_at_kill, 2u);
  ASSERT_LT(lines_at_kill, static_cast<size_t>(kUpdates)) << "killed before the end";
  EXPECT_FALSE(fs::exists(b + "/checkpoints/theta0.safetensors"));

  // Started again with the same configuration: it resumes from the state file (update >= 2).
  const CommandResult rb =
      RunCommand(Cli("train-source --config " + config_ + " --run-dir " + b), true);
  ASSERT_EQ(rb.exit_code, 0) << rb.output;
  EXPECT_THAT(rb.output, HasSubstr("theta0: " + std::to_string(kUpdates) + " updates"));
  std::smatch m;
  ASSERT_TRUE(std::regex_search(rb.output, m, std::regex("resumed from ([0-9]+)"))) << rb.output;
  const int resumed = std::stoi(m[1].str());
  EXPECT_GE(resumed, 2) << rb.output;
  EXPECT_LE(resumed, static_cast<int>(lines_at_kill)) << "the state file follows the log";
  EXPECT_EQ(resumed % 2, 0) << "state files every 2 updates";

  const std::vector<std::string> expected = ReadLines(log_a);
  const std::vector<std::string> actual = ReadLines(log_b);
  ASSERT_EQ(actual.size(), expected.size());
  for (size_t i = 0; i < expected.size(); ++i) {
    EXPECT_EQ(actual[i], expected[i]) << "line " << i + 1;
  }

  auto wa = ReadSafetensorsFile(a + "/checkpoints/theta0.safetensors");
  auto wb = ReadSafetensorsFile(b + "/checkpoints/theta0.safetensors");
  ASSERT_TRUE(wa.ok()) << wa.status().ToString();
  ASSERT_TRUE(wb.ok()) << wb.status().ToString();
  ASSERT_EQ(wa->size(), wb->size());
  for (const auto& [k, t] : *wa) {
    ASSERT_TRUE(wb->count(k)) << k;
    EXPECT_TRUE(at::equal(t, wb->at(k))) << k;
  }
}

// The CPU kernels are pinned to AVX2 (core/cpu_kernels.hpp): a run with nothing set equals one
// with ATEN_CPU_CAPABILITY=avx2 ONEDNN_MAX_CPU_ISA=AVX2 set by hand, byte for byte, and on a CPU
// with AVX-512 a run with this CPU's own kernels (COLON3R_CPU_KERNELS=native) differs, which is
// why the pin exists: an AVX2-only machine runs the pinned kernels and gets the pinned bytes.
TEST_F(CliTrainTest, CpuKernelsArePinnedSoThatMachinesWithAndWithoutAvx512Agree) {
  Simulate();
  auto run = [&](const std::string& env, const std::string& dir) {
    const CommandResult r = RunCommand(env + " " + Cli("train-source --config " + config_ +
                                                       " --run-dir " + dir),
                                       true);
    EXPECT_EQ(r.exit_code, 0) << r.output;
    std::ifstream in(dir + "/checkpoints/theta0.safetensors", std::ios::binary);
    return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  };
  const std::string pinned = run("env -u ATEN_CPU_CAPABILITY -u ONEDNN_MAX_CPU_ISA", dir_.File("p"));
  const std::string by_hand =
      run("env ATEN_CPU_CAPABILITY=avx2 ONEDNN_MAX_CPU_ISA=AVX2", dir_.File("h"));
  ASSERT_FALSE(pinned.empty());
  EXPECT_TRUE(pinned == by_hand) << "the default is not the AVX2 kernels";
  std::ifstream cpuinfo("/proc/cpuinfo");
  const std::string flags((std::istreambuf_iterator<char>(cpuinfo)), std::istreambuf_iterator<char>());
  if (flags.find(" avx512f") == std::string::npos) {
    GTEST_SKIP() << "no AVX-512 on this CPU: its own kernels are the pinned ones";
  }
  const std::string native = run("env -u ATEN_CPU_CAPABILITY -u ONEDNN_MAX_CPU_ISA "
                                 "COLON3R_CPU_KERNELS=native",
                                 dir_.File("n"));
  ASSERT_FALSE(native.empty());
  EXPECT_FALSE(native == pinned) << "AVX-512 kernels gave the AVX2 bytes: is the pin still needed?";
}

TEST_F(CliTrainTest, AdaptWithAnUnknownModeFailsNamingTheField) {
  const CommandResult r = RunCommand(
      Cli("adapt --config " + config_ + " --run-dir " + dir_.File("a") + " --mode nonsense"),
      true);
  EXPECT_NE(r.exit_code, 0);
  EXPECT_THAT(r.output, HasSubstr("adaptation.mode"));
  EXPECT_THAT(r.output, HasSubstr("nonsense"));
}

}  // namespace
}  // namespace colon3r
