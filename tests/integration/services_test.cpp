// The distributed run (SERVICES.md §5), real processes over real DDS on loopback (a private domain
// per test, no multicast): `colon3r launch` in lockstep mode equals `colon3r adapt` bit for bit
// (final checkpoint bytes and the update log); SIGKILL of each service in turn mid-run changes
// nothing; foreign and malformed messages are rejected with a log line naming topic and field; a
// service that never comes up fails the launch naming it within its timeout; SIGTERM stops every
// process; the pipelined mode finishes with its staleness bounded.
#include <ATen/ATen.h>
#include <fcntl.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/file.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "cli_test_util.hpp"
#include "colon3r/core/safetensors.hpp"
#include "colon3r/tensor/tensor_io.hpp"
#include "colon3r/testing/command.hpp"
#include "colon3r/testing/paths.hpp"
#include "colon3r/transport/messages.hpp"
#include "colon3r/transport/names.hpp"
#include "colon3r/transport/participant.hpp"
#include "colon3r/transport/qos.hpp"
#include "colon3r/transport/topic.hpp"
#include "services_fixture.hpp"

namespace colon3r {
namespace {

using ::testing::HasSubstr;

TEST_F(ServicesTest, LockstepLaunchEqualsTheSingleProcessRunBitForBit) {
  Prepare("lockstep", 1);
  const CommandResult r = RunCommand(LaunchCommand(), true);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  ExpectSameAsSingleProcess();
  const nlohmann::json s = Services();
  ASSERT_TRUE(s.is_object());
  EXPECT_EQ(s["services"].size(), 5u);
  for (const auto& service : s["services"]) {
    EXPECT_EQ(service["state"], "done") << service.dump();
    EXPECT_EQ(service["restarts"], 0) << service.dump();
    EXPECT_TRUE(fs::exists(service["log"].get<std::string>()));
  }
  EXPECT_TRUE(fs::exists(run_dir_ + "/logs/colon3r.gate.jsonl"));
  EXPECT_EQ(Lines(run_dir_ + "/logs/colon3r.gate.jsonl"), static_cast<size_t>(kUpdates));
}

TEST_F(ServicesTest, EveryServiceKilledInTurnMidRunLeavesTheResultBitIdentical) {
  Prepare("killed", 2);
  const std::string log = run_dir_ + "/logs/colon3r.jsonl";
  std::atomic<bool> finished{false};
  CommandResult r;
  std::thread launch([&] {
    r = RunCommand(LaunchCommand(), true);
    finished = true;
  });
  JoinOnExit join_launch{launch};
  const std::vector<std::pair<std::string, size_t>> kills = {
      {"ingest", 1}, {"teacher", 3}, {"reliability", 5}, {"gate", 7}, {"student", 8}};
  std::vector<std::string> killed;
  for (const auto& [service, after] : kills) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(120);
    while (!finished && Lines(log) < after && std::chrono::steady_clock::now() < deadline) {
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    const int64_t pid = PidOf(service);
    if (finished || pid <= 0) break;
    ASSERT_EQ(kill(static_cast<pid_t>(pid), SIGKILL), 0) << service;
    killed.push_back(service);
  }
  launch.join();
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_EQ(killed.size(), kills.size()) << "the run ended before every kill";
  ExpectSameAsSingleProcess();
  const nlohmann::json s = Services();
  for (const auto& service : s["services"]) {
    EXPECT_GE(service["restarts"].get<int>(), 1) << service.dump();
  }
}

// The gate, the single writer of decisions with persisted state, SIGKILL'ed 20 times in a row as
// soon as it is ready again: its state files are never torn (atomic writes), each restart
// resumes from them, and the run's result is bit-identical to the uninterrupted one.
TEST_F(ServicesTest, AServiceKilledTwentyTimesInARowLeavesItsStateAndTheResultIntact) {
  Prepare("killed20", 7, "max_restarts: 25");
  std::atomic<bool> finished{false};
  CommandResult r;
  std::thread launch([&] {
    r = RunCommand(LaunchCommand(), true);
    finished = true;
  });
  JoinOnExit join_launch{launch};
  auto ready_pid = [&]() -> int64_t {  // the gate's pid once services.json says it is ready
    const nlohmann::json j = Services();
    if (!j.is_object()) return 0;
    for (const auto& s : j["services"]) {
      if (s["name"] == "gate" && s["state"] == "ready") return s["pid"].get<int64_t>();
    }
    return 0;
  };
  int killed = 0;
  int64_t last = 0;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(240);
  while (killed < 20 && !finished && std::chrono::steady_clock::now() < deadline) {
    const int64_t pid = ready_pid();
    if (pid > 0 && pid != last && kill(static_cast<pid_t>(pid), SIGKILL) == 0) {
      last = pid;
      ++killed;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  launch.join();
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_EQ(killed, 20) << "the run ended (or timed out) before 20 kills";
  ExpectSameAsSingleProcess();
  const nlohmann::json s = Services();
  for (const auto& service : s["services"]) {
    if (service["name"] == "gate") {
      EXPECT_EQ(service["restarts"].get<int>(), killed);
    }
  }
}

TEST_F(ServicesTest, ForeignAndMalformedMessagesAreRejectedNamingTopicAndField) {
  Prepare("hostile", 3);
  std::atomic<bool> finished{false};
  CommandResult r;
  std::thread launch([&] {
    r = RunCommand(LaunchCommand(), true);
    finished = true;
  });
  JoinOnExit join_launch{launch};
  // An intruder on the run's domain: a window of the wrong shape and dtype for this run, one of
  // another run, a reliability map of a stale teacher version, gate statistics of another run.
  transport::ParticipantOptions po;
  po.domain_id = Domain(3);
  po.profile_xml_path = std::string(COLON3R_SOURCE_DIR) + "/deploy/cyclonedds/loopback.xml";
  po.service_name = "intruder";
  auto participant = transport::Participant::Create(po);
  ASSERT_TRUE(participant.ok()) << participant.status().ToString();
  auto windows = transport::Writer<transport::WindowMsg>::Create(
      *participant, transport::kTargetWindowTopic, transport::QosClass::kWork);
  auto maps = transport::Writer<transport::ReliabilityMsg>::Create(
      *participant, transport::kReliabilityMapTopic, transport::QosClass::kWork);
  ASSERT_TRUE(windows.ok() && maps.ok());
  const std::string run_id = "colon3r@" + [&] {
    // DefaultRunId: mode @ FNV-1a 64 of run.dir.
    uint64_t h = 0xcbf29ce484222325ULL;
    for (unsigned char ch : run_dir_) h = (h ^ ch) * 0x100000001b3ULL;
    char b[17];
    std::snprintf(b, sizeof(b), "%016llx", static_cast<unsigned long long>(h));
    return std::string(b);
  }();
  const auto t0 = std::chrono::steady_clock::now();
  while (!finished && Lines(run_dir_ + "/logs/colon3r.jsonl") < 2 &&
         std::chrono::steady_clock::now() - t0 < std::chrono::seconds(120)) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  // The intruder's writers must be matched by the services' readers first: a sample written
  // before discovery completes is never delivered (volatile), and under load discovery can take
  // longer than the three writes below.
  ASSERT_TRUE(windows->WaitForReaders(1, std::chrono::seconds(30)).ok());
  ASSERT_TRUE(maps->WaitForReaders(1, std::chrono::seconds(30)).ok());
  for (int update = 3; update <= 5; ++update) {
    transport::WindowMsg bad;
    bad.run_id = run_id;
    bad.update = update;
    bad.window_index = 0;
    bad.tensors = {{"images", at::zeros({4, 3, 84, 100}, at::kDouble)}};
    ASSERT_TRUE(windows->Write(bad).ok());
    transport::WindowMsg foreign = bad;
    foreign.run_id = "someone-else";
    ASSERT_TRUE(windows->Write(foreign).ok());
    transport::ReliabilityMsg stale;
    stale.run_id = run_id;
    stale.update = update;
    stale.window_index = 0;
    stale.teacher_version = 99;
    stale.teacher_valid = false;
    stale.attrs_json = "{}";
    ASSERT_TRUE(maps->Write(stale).ok());
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
  }
  // An operator's view of the same run: every service alive, the gate's last decision.
  const CommandResult monitor =
      RunCommand(Cli("monitor --config " + config_ + " --once --json --wait 5"));
  const bool still_running = !finished;  // then every service was alive while it listened
  launch.join();
  ASSERT_EQ(r.exit_code, 0) << r.output;
  ExpectSameAsSingleProcess();
  const auto view = nlohmann::json::parse(monitor.output, nullptr, false);
  ASSERT_TRUE(view.is_object()) << monitor.output;
  if (still_running) {
    for (const char* s : {"ingest", "teacher", "reliability", "student", "gate"}) {
      EXPECT_TRUE(view["alive"].contains(s)) << s << " missing in " << monitor.output;
    }
    EXPECT_TRUE(view.contains("last_decision")) << monitor.output;
  }
  const std::string logs = run_dir_ + "/logs/services/";
  const std::string teacher = ReadFile(logs + "teacher.log");
  const std::string student = ReadFile(logs + "student.log");
  EXPECT_THAT(teacher, HasSubstr("topic colon3r/TargetWindow field tensors[images]"));
  EXPECT_THAT(teacher, HasSubstr("field run_id"));
  EXPECT_THAT(student, HasSubstr("topic colon3r/ReliabilityMap field"));
}

TEST_F(ServicesTest, AServiceThatNeverComesUpFailsTheLaunchNamingItWithinItsTimeout) {
  // 15 s: the real services must come up within it on a loaded 2-core CI machine (4 s was seen
  // to fail for ingest there); the hung gate never does.
  Prepare("hung", 4, "startup_timeout_s: 15");
  // The real services, but a gate that never answers.
  const std::string bin = dir_.File("bin");
  fs::create_directories(bin);
  const fs::path real = fs::path(COLON3R_CLI).parent_path();
  for (const char* s : {"ingest", "teacher", "reliability", "student"}) {
    fs::create_symlink(real / ("colon3r-" + std::string(s)), bin + "/colon3r-" + s);
  }
  {
    std::ofstream gate(bin + "/colon3r-gate");
    gate << "#!/bin/sh\nexec sleep 599." << getpid() << "\n";
  }
  fs::permissions(bin + "/colon3r-gate", fs::perms::owner_all);
  const auto t0 = std::chrono::steady_clock::now();
  const CommandResult r = RunCommand("COLON3R_SERVICE_DIR=" + bin + " " + LaunchCommand(), true);
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_NE(r.exit_code, 0);
  EXPECT_THAT(r.output, HasSubstr("service gate did not become ready within 15 s"));
  EXPECT_LT(seconds, 40.0);
  // Nothing is left behind.
  const nlohmann::json services = Services();
  ASSERT_TRUE(services.is_object());
  ASSERT_EQ(services["services"].size(), 5u);
  for (const auto& service : services["services"]) {
    const int64_t pid = service["pid"].get<int64_t>();
    EXPECT_EQ(pid, 0) << service.dump();
  }
  EXPECT_THAT(RunCommand("pgrep -f 'slee[p] 599." + std::to_string(getpid()) + "' || true").output,
              ::testing::IsEmpty());
}

TEST_F(ServicesTest, SigtermStopsEveryServiceAndLeavesNoProcessBehind) {
  Prepare("sigterm", 5);
  const std::string log = run_dir_ + "/logs/colon3r.jsonl";
  const pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    const std::string cmd = LaunchCommand() + " > " + dir_.File("launch.out") + " 2>&1";
    execl("/bin/sh", "sh", "-c", ("exec " + cmd).c_str(), nullptr);
    _exit(127);
  }
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(120);
  while (Lines(log) < 2 && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  std::vector<int64_t> pids;
  const nlohmann::json services = Services();
  for (const auto& s : services["services"]) pids.push_back(s["pid"].get<int64_t>());
  ASSERT_EQ(pids.size(), 5u) << ReadFile(run_dir_ + "/services.json") << "\n"
                             << ReadFile(dir_.File("launch.out"));
  ASSERT_EQ(kill(pid, SIGTERM), 0);
  int status = 0;
  ASSERT_EQ(waitpid(pid, &status, 0), pid);
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) != 0) << "a stopped run is not a success";
  EXPECT_THAT(ReadFile(dir_.File("launch.out")), HasSubstr("stopped by signal"));
  for (int64_t p : pids) {
    EXPECT_NE(kill(static_cast<pid_t>(p), 0), 0) << "pid " << p << " still alive";
  }
  // What was written stays usable: a second launch resumes from the state file and finishes.
  const CommandResult again = RunCommand(LaunchCommand(), true);
  ASSERT_EQ(again.exit_code, 0) << again.output;
  ExpectSameAsSingleProcess();
}

TEST_F(ServicesTest, PipelinedRunFinishesWithItsStalenessBounded) {
  Prepare("pipelined", 6, "prefetch: 2 max_staleness: 3 teacher_sync_every: 2");
  const CommandResult r = RunCommand(LaunchCommand("--mode pipelined"), true);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  std::ifstream in(run_dir_ + "/logs/colon3r.jsonl");
  std::string line;
  int lines = 0;
  while (std::getline(in, line)) {
    const auto j = nlohmann::json::parse(line);
    ASSERT_TRUE(j.contains("staleness")) << line;
    EXPECT_GE(j["staleness"].get<int64_t>(), 0);
    EXPECT_LE(j["staleness"].get<int64_t>(), 3);
    ++lines;
  }
  EXPECT_EQ(lines, kUpdates);
  EXPECT_TRUE(fs::exists(run_dir_ + "/checkpoints/colon3r.safetensors"));
}

}  // namespace
}  // namespace colon3r
