// Shared helpers of the transport tests: a private DDS domain per test over the loopback profile,
// and a bounded wait for a condition.
#pragma once

#include <fcntl.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "colon3r/testing/status_matchers.hpp"
#include "colon3r/transport/participant.hpp"
#include "colon3r/transport/topic.hpp"
#include "colon3r/transport/waitset.hpp"

extern char** environ;

namespace colon3r::transport::testing {

// deploy/cyclonedds/loopback.xml of the source tree: loopback interface, no multicast.
inline std::string LoopbackProfile() {
  return std::string(COLON3R_SOURCE_DIR) + "/deploy/cyclonedds/loopback.xml";
}

// A domain id no other test of this process used, spread by pid so that concurrent ctest
// processes (one per test) rarely meet: [20, 220).
inline uint32_t UniqueDomainId() {
  static std::atomic<uint32_t> counter{0};
  return (static_cast<uint32_t>(::getpid()) * 7 + counter++) % 200 + 20;
}

inline ParticipantOptions TestOptions(uint32_t domain_id, const std::string& service,
                                      const std::string& run_id = "run-a") {
  ParticipantOptions options;
  options.domain_id = domain_id;
  options.profile_xml_path = LoopbackProfile();
  options.run_id = run_id;
  options.service_name = service;
  return options;
}

// Polls `condition` every 5 ms until it holds (true) or `timeout` passes (false): for DDS
// statuses (matching, liveliness) that no waitset of the public API exposes.
inline bool WaitUntil(const std::function<bool()>& condition, std::chrono::milliseconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (!condition()) {
    if (std::chrono::steady_clock::now() >= deadline) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  return true;
}

// This test binary re-executed as a peer process that runs only the (disabled) test `test`, e.g.
// "TransportPeer.DISABLED_Run", with `env` ("NAME=value", replacing inherited variables of the
// same name) on top of this process's environment; its stdout goes to /dev/null (gtest's output
// would interleave with ours), its log (stderr) stays. SIGKILL'ed and reaped by the destructor
// if still running, so a failing test leaves no process behind.
class SelfPeerProcess {
 public:
  SelfPeerProcess(const std::string& test, const std::vector<std::string>& env) {
    char exe[4096];
    const ssize_t n = ::readlink("/proc/self/exe", exe, sizeof(exe) - 1);
    if (n <= 0) return;
    exe[n] = '\0';
    std::vector<std::string> env_strings;
    for (char** e = environ; *e != nullptr; ++e) {
      const std::string entry(*e);
      const bool replaced = std::any_of(env.begin(), env.end(), [&](const std::string& s) {
        return entry.compare(0, s.find('=') + 1, s, 0, s.find('=') + 1) == 0;
      });
      if (!replaced) env_strings.push_back(entry);
    }
    env_strings.insert(env_strings.end(), env.begin(), env.end());
    std::vector<char*> envp;
    for (std::string& s : env_strings) envp.push_back(s.data());
    envp.push_back(nullptr);
    std::string filter = "--gtest_filter=" + test;
    std::string also = "--gtest_also_run_disabled_tests";
    char* argv[] = {exe, filter.data(), also.data(), nullptr};
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_addopen(&actions, STDOUT_FILENO, "/dev/null", O_WRONLY, 0);
    if (posix_spawn(&pid_, exe, &actions, nullptr, argv, envp.data()) != 0) pid_ = -1;
    posix_spawn_file_actions_destroy(&actions);
  }
  ~SelfPeerProcess() { Kill(); }
  SelfPeerProcess(const SelfPeerProcess&) = delete;
  SelfPeerProcess& operator=(const SelfPeerProcess&) = delete;

  bool started() const { return pid_ > 0 || exit_code_.has_value(); }
  void Kill() {
    if (pid_ <= 0) return;
    ::kill(pid_, SIGKILL);
    ::waitpid(pid_, nullptr, 0);
    pid_ = -1;
  }
  // The exit code once it has exited (-1: killed by a signal); nullopt while it runs. Does not
  // block.
  std::optional<int> Exited() {
    if (pid_ <= 0) return exit_code_;
    int status = 0;
    if (::waitpid(pid_, &status, WNOHANG) != pid_) return std::nullopt;
    pid_ = -1;
    exit_code_ = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    return exit_code_;
  }
  // Waits up to `timeout` for the exit code; -1 when it did not exit (or was killed).
  int WaitForExit(std::chrono::milliseconds timeout) {
    if (!WaitUntil([&] { return Exited().has_value(); }, timeout)) return -1;
    return *Exited();
  }

 private:
  pid_t pid_ = -1;
  std::optional<int> exit_code_;
};

// Takes from `reader` until `n` messages arrived or `timeout` passed, waiting on a WaitSet.
template <typename Msg>
std::vector<Msg> TakeAtLeast(Participant& participant, Reader<Msg>& reader, size_t n,
                             std::chrono::milliseconds timeout) {
  std::vector<Msg> got;
  auto waitset = WaitSet::Create(participant);
  EXPECT_OK(waitset);
  if (!waitset.ok()) return got;
  EXPECT_OK(waitset->Attach(reader));
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (got.size() < n) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
        deadline - std::chrono::steady_clock::now());
    if (left.count() <= 0) break;
    auto woke = waitset->Wait(left);
    EXPECT_OK(woke);
    if (!woke.ok()) break;
    auto taken = reader.Take();
    EXPECT_OK(taken);
    if (!taken.ok()) break;
    for (Msg& msg : *taken) got.push_back(std::move(msg));
  }
  return got;
}

}  // namespace colon3r::transport::testing
