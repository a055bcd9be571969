// The process supervisor of `colon3r launch` (SERVICES.md §4): starts each service as a child
// process (its stdout and stderr appended to its own log file; SIGTERM to it if the supervisor
// dies), restarts a child that crashes with exponential back-off up to `max_restarts` times, fails
// the launch naming the service when a child does not become ready within `startup_timeout_s`,
// exhausts its restarts or exits with a permanent error (exit status 3: bad configuration or
// input, which a restart cannot fix), stops every child cleanly (SIGTERM, then SIGKILL after
// `shutdown_grace_s`) on request, and finishes when the primary child (the trainer) exits 0.
// Every change is written atomically to `status_path` (services.json: name, pid, state,
// restarts, exit status, log).
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "colon3r/core/status.hpp"

namespace colon3r::service {

struct ChildSpec {
  std::string name;              // "teacher"
  std::string binary;            // path of colon3r-teacher
  std::vector<std::string> args; // argv[1..]
  std::string log_path;          // appended to
  // Set in the child's environment on top of the supervisor's, replacing an inherited variable of
  // the same name (e.g. COLON3R_DDS_IDENTITY, the DDS Security identity of the service).
  std::vector<std::pair<std::string, std::string>> env;
};

struct SupervisorOptions {
  int max_restarts = 5;
  // Back-off before a restart: doubled for each exit of a child that has not become ready since
  // its previous restart (a crash loop), back to this value once it came up ready again (a
  // service that ran and was killed is restarted at once, however often that happens).
  double restart_backoff_s = 0.5;
  double startup_timeout_s = 120;
  double shutdown_grace_s = 10;
  std::string primary = "student";  // the run is over when this child exits 0
  std::string status_path;          // services.json ("" = none)
  std::string run_id, mode;         // recorded in services.json
};

// Exit status of a service for an error a restart cannot fix.
inline constexpr int kPermanentFailureExit = 3;

class Supervisor {
 public:
  // `ready(name, pid)`: whether the child `name` with process id `pid` has reported ready
  // (the launch reads heartbeats); called every poll until it says so.
  Supervisor(std::vector<ChildSpec> children, SupervisorOptions options,
             std::function<bool(const std::string&, int64_t)> ready);

  // Runs until the primary child exits 0 (OK), a child fails for good (Unavailable /
  // FailedPrecondition naming the service, its exit status and log), or `stop` becomes true
  // (Cancelled-like Unavailable "stopped by signal"). Every child has exited when it returns.
  Status Run(const std::atomic<bool>& stop);

  // The restarts of each child so far.
  int restarts(const std::string& name) const;

 private:
  struct Child {
    ChildSpec spec;
    int64_t pid = 0;
    std::string state = "pending";  // starting, ready, restarting, exited, failed, stopped, done
    int restarts = 0;
    int crash_streak = 0;          // exits since it was last ready (the back-off's exponent)
    int last_status = 0;           // raw waitpid status of the last exit
    double started_at = 0, restart_at = 0;
  };
  Status Start(Child& child);
  void StopAll();
  void WriteStatus() const;

  std::vector<Child> children_;
  SupervisorOptions options_;
  std::function<bool(const std::string&, int64_t)> ready_;
};

// "exit 1", "signal 9 (Killed)" for a waitpid status.
std::string DescribeExit(int status);

}  // namespace colon3r::service
