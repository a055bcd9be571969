// The data-parallel student (pipeline.data_parallel, LibTorch c10d over Gloo on loopback): two
// `colon3r adapt --rank R` processes reproduce the single-process run of the same configuration
// and global batch to float32 tolerance; a rank killed mid-run makes the other fail within the
// collective timeout, naming itself, and the two started again resume from the last state file to
// the uninterrupted two-rank result, byte for byte; `colon3r launch` runs the student service as
// rank 0 of such a run.
#include <arpa/inet.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <sstream>
#include <string>
#include <thread>

#include "services_fixture.hpp"

namespace colon3r {
namespace {

using ::testing::HasSubstr;

// A TCP port nothing listens on now (the kernel's choice for port 0).
int FreePort() {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = 0;
  bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof(a));
  socklen_t n = sizeof(a);
  getsockname(fd, reinterpret_cast<sockaddr*>(&a), &n);
  close(fd);
  return ntohs(a.sin_port);
}

// SIGKILLs and reaps the rank processes a test started, whatever way the test leaves (a failed
// ASSERT included), so that no rank outlives it.
struct KillOnExit {
  std::vector<pid_t> pids;
  ~KillOnExit() {
    for (pid_t pid : pids) {
      if (pid > 0 && waitpid(pid, nullptr, WNOHANG) == 0) {
        kill(pid, SIGKILL);
        waitpid(pid, nullptr, 0);
      }
    }
  }
};

class DataParallelTest : public ServicesTest {
 protected:
  void SetUp() override {
    if (RunCommand(Cli("help adapt")).output.find("--rank") == std::string::npos) {
      GTEST_SKIP() << "this build's colon3r adapt has no --rank";
    }
  }

  // A two-rank configuration of the fixture's run (same data, Theta_0, schedule, global batch).
  std::string Prepare2(const std::string& name) {
    return Prepare(name, 11, "data_parallel { ranks: 2 store: \"127.0.0.1:" +
                                 std::to_string(FreePort()) + "\" timeout_s: 10 }");
  }

  pid_t Start(int rank, const std::string& log) const {
    const pid_t pid = fork();
    if (pid == 0) {
      const std::string command = "exec " + Cli("adapt --config " + config_ + " --init " +
                                                Theta0() + " --rank " + std::to_string(rank)) +
                                  " > " + log + " 2>&1";
      execl("/bin/sh", "sh", "-c", command.c_str(), static_cast<char*>(nullptr));
      _exit(127);
    }
    return pid;
  }

  // Exit code of `pid`, or -1 when it is still running after `seconds` (it is then killed).
  static int Wait(pid_t pid, double seconds) {
    const auto deadline = std::chrono::steady_clock::now() +
                          std::chrono::milliseconds(static_cast<int64_t>(seconds * 1000));
    int status = 0;
    while (std::chrono::steady_clock::now() < deadline) {
      if (waitpid(pid, &status, WNOHANG) == pid) return WIFEXITED(status) ? WEXITSTATUS(status) : 128;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    kill(pid, SIGKILL);
    waitpid(pid, &status, 0);
    return -1;
  }

  void RunBoth(const std::string& tag) {
    const pid_t r0 = Start(0, run_dir_ + "." + tag + ".rank0.log");
    const pid_t r1 = Start(1, run_dir_ + "." + tag + ".rank1.log");
    KillOnExit guard{{r0, r1}};
    const int e1 = Wait(r1, 300), e0 = Wait(r0, 300);
    ASSERT_EQ(e0, 0) << ReadFile(run_dir_ + "." + tag + ".rank0.log");
    ASSERT_EQ(e1, 0) << ReadFile(run_dir_ + "." + tag + ".rank1.log");
  }
};

// Largest |a - b| / max |b| over the tensors of two weights files.
double MaxRelativeDifference(const std::string& a, const std::string& b) {
  auto ta = ReadSafetensorsFile(a);
  auto tb = ReadSafetensorsFile(b);
  EXPECT_TRUE(ta.ok() && tb.ok());
  if (!ta.ok() || !tb.ok()) return INFINITY;
  EXPECT_EQ(ta->size(), tb->size());
  double worst = 0;
  for (const auto& [name, t] : *tb) {
    auto it = ta->find(name);
    EXPECT_NE(it, ta->end()) << name;
    if (it == ta->end()) return INFINITY;
    const double scale = t.abs().max().item<double>() + 1e-12;
    worst = std::max(worst, (it->second.to(at::kDouble) - t.to(at::kDouble)).abs().max().item<double>() / scale);
  }
  return worst;
}

TEST_F(DataParallelTest, TwoGlooRanksReproduceTheSingleRankRunToFloatTolerance) {
  // M_s = 2 over 2 ranks: each rank has one source microbatch and the sum of two gradients does
  // not depend on their order, so the result is the single process's, byte for byte.
  Prepare2("dp2");
  ASSERT_NO_FATAL_FAILURE(RunBoth("a"));
  const std::string single = root_ + "/single";
  EXPECT_TRUE(ReadFile(run_dir_ + "/checkpoints/colon3r.safetensors") ==
              ReadFile(single + "/checkpoints/colon3r.safetensors"))
      << "two ranks of one source microbatch each differ from the single process";
  EXPECT_EQ(Lines(run_dir_ + "/logs/colon3r.jsonl"), static_cast<size_t>(kUpdates));

  // M_s = 3: rank 1 sums microbatches 0 and 2, rank 0 adds microbatch 1 to that, the single
  // process sums 0, 1, 2 in order: the same terms in another float32 order. Update 1's source
  // loss (before any step) then agrees to 1e-6 (a microbatch missing or counted twice would be a
  // third off); after that, AdamW turns rounding-level gradients into full-size steps of either
  // sign (its first steps are about lr * sign(g)), so the runs drift apart slowly and the bound
  // for the later updates is 1e-3 (measured: 1.4e-4 by update 10). The weights are compared the
  // same way only for the record (LoRA's B starts at 0, so a flipped step is a large relative
  // difference of a small tensor).
  const std::string three = dir_.File("three.pbtxt");
  auto with_three = [&](const std::string& from) {
    std::string text = ReadFile(from);
    const std::string key = "source_microbatches: 2";
    text.replace(text.find(key), key.size(), "source_microbatches: 3");
    return text;
  };
  const std::string one_dir = dir_.File("one3"), two_config = config_;
  {
    std::string text = with_three(two_config);
    std::ofstream(two_config) << text;
    Prepare("one3", 12, "");
    std::string one = with_three(config_);
    std::ofstream(config_) << one;
  }
  const CommandResult r = RunCommand(Cli("adapt --config " + config_ + " --init " + Theta0()), true);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const std::string one_weights = run_dir_ + "/checkpoints/colon3r.safetensors";
  const std::vector<std::string> one_log = [&] {
    std::vector<std::string> out;
    std::istringstream in(ReadFile(run_dir_ + "/logs/colon3r.jsonl"));
    for (std::string l; std::getline(in, l);) out.push_back(l);
    return out;
  }();
  config_ = two_config;
  run_dir_ = dir_.File("dp2");
  (void)RemoveTree(run_dir_);
  ASSERT_NO_FATAL_FAILURE(RunBoth("three"));
  const double d = MaxRelativeDifference(run_dir_ + "/checkpoints/colon3r.safetensors", one_weights);
  char shown[32];
  std::snprintf(shown, sizeof(shown), "%.3g", d);
  RecordProperty("max_relative_difference_ms3", shown);
  std::printf("M_s = 3, 2 ranks vs 1: largest relative weight difference %s\n", shown);
  // The gate saw the same statistics to that tolerance and took the same decisions.
  std::istringstream in(ReadFile(run_dir_ + "/logs/colon3r.jsonl"));
  size_t i = 0;
  for (std::string l; std::getline(in, l); ++i) {
    ASSERT_LT(i, one_log.size());
    const auto two = nlohmann::json::parse(l), one = nlohmann::json::parse(one_log[i]);
    EXPECT_EQ(two["action"], one["action"]) << "update " << i + 1;
    EXPECT_EQ(two["source_windows"], one["source_windows"]) << "update " << i + 1;
    const double bound = (i == 0 ? 1e-6 : 1e-3) * std::abs(one["l_src"].get<double>());
    EXPECT_NEAR(two["l_src"].get<double>(), one["l_src"].get<double>(), bound) << "update " << i + 1;
  }
  EXPECT_EQ(i, one_log.size());
}

TEST_F(DataParallelTest, ARankKilledMidRunFailsThePeerCleanlyAndBothResumeExactly) {
  // The uninterrupted two-rank result first.
  Prepare2("dp_ref");
  ASSERT_NO_FATAL_FAILURE(RunBoth("ref"));
  const std::string reference = ReadFile(run_dir_ + "/checkpoints/colon3r.safetensors");
  ASSERT_FALSE(reference.empty());

  Prepare2("dp_kill");
  const std::string log0 = run_dir_ + ".kill.rank0.log";
  const pid_t r0 = Start(0, log0);
  const pid_t r1 = Start(1, run_dir_ + ".kill.rank1.log");
  KillOnExit guard{{r0, r1}};
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::minutes(4);
  while (Lines(run_dir_ + "/logs/colon3r.jsonl") < 4 && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  ASSERT_GE(Lines(run_dir_ + "/logs/colon3r.jsonl"), 4u) << ReadFile(log0);
  kill(r1, SIGKILL);
  waitpid(r1, nullptr, 0);
  const auto killed = std::chrono::steady_clock::now();
  const int e0 = Wait(r0, 120);
  const double took = std::chrono::duration<double>(std::chrono::steady_clock::now() - killed).count();
  EXPECT_NE(e0, -1) << "rank 0 hung after its peer was killed";
  EXPECT_NE(e0, 0) << "rank 0 finished without its peer";
  EXPECT_LT(took, 60) << "rank 0 took " << took << " s to notice (timeout_s 10)";
  EXPECT_THAT(ReadFile(log0), HasSubstr("rank 0 of 2"));
  // Both started again: they resume from rank 0's last state file and end where the
  // uninterrupted run ended.
  ASSERT_NO_FATAL_FAILURE(RunBoth("resume"));
  EXPECT_THAT(ReadFile(run_dir_ + ".resume.rank0.log"), HasSubstr("(resumed from "));
  EXPECT_TRUE(ReadFile(run_dir_ + "/checkpoints/colon3r.safetensors") == reference)
      << "the resumed two-rank run differs from the uninterrupted one";
}

// The distributed run with a data-parallel student: `colon3r launch` starts the student service as
// rank 0 (it talks to ingest, teacher, reliability and gate) and `colon3r adapt --rank 1` beside
// it as a supervised child. With one source microbatch per rank the result is the single
// process's: the checkpoint byte for byte, and the update log too but for the gradient record,
// whose target norms are measured on the all-reduced target gradient (rank 0's plus rank 1's
// zeros, a flattened sum) and so agree to the rounding of the whole gradient (1e-6 of the
// group's source norm; measured about 1e-9), not bit for bit.
TEST_F(DataParallelTest, TheStudentServiceAsRankZeroOfTwoEqualsTheSingleProcessRun) {
  Prepare2("dp_launch");
  const CommandResult r = RunCommand(LaunchCommand(), true);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const std::string single = root_ + "/single";
  EXPECT_TRUE(ReadFile(run_dir_ + "/checkpoints/colon3r.safetensors") ==
              ReadFile(single + "/checkpoints/colon3r.safetensors"))
      << "the two-rank student service differs from colon3r adapt";
  std::istringstream got(ReadFile(run_dir_ + "/logs/colon3r.jsonl"));
  std::istringstream want(ReadFile(single + "/logs/colon3r.jsonl"));
  int lines = 0;
  for (std::string a, b; std::getline(want, b); ++lines) {
    ASSERT_TRUE(std::getline(got, a)) << "update " << lines + 1 << " missing";
    nlohmann::json ja = nlohmann::json::parse(a), jb = nlohmann::json::parse(b);
    for (const char* part : {"source", "target"}) {
      for (const auto& [group, norm] : jb["grad"][part].items()) {
        const double scale = std::abs(jb["grad"]["source"][group].get<double>()) +
                             std::abs(norm.get<double>());
        EXPECT_NEAR(ja["grad"][part][group].get<double>(), norm.get<double>(), 1e-6 * scale)
            << "update " << lines + 1 << " grad." << part << "." << group;
      }
    }
    ja.erase("grad");
    jb.erase("grad");
    EXPECT_EQ(ja.dump(), jb.dump()) << "update " << lines + 1;
  }
  EXPECT_EQ(lines, kUpdates);
  const nlohmann::json services = Services();
  ASSERT_TRUE(services.is_object());
  EXPECT_EQ(services["services"].size(), 6u) << services.dump();
  bool rank1 = false;
  for (const auto& s : services["services"]) {
    EXPECT_EQ(s["state"], "done") << s.dump();
    EXPECT_EQ(s["restarts"], 0) << s.dump();
    rank1 = rank1 || s["name"] == "student-rank1";
  }
  EXPECT_TRUE(rank1) << services.dump();
}

}  // namespace
}  // namespace colon3r
