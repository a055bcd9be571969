#include "colon3r/service/supervisor.hpp"

#include <fcntl.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstring>
#include <nlohmann/json.hpp>
#include <thread>

#include "colon3r/core/file_util.hpp"
#include "colon3r/core/logging.hpp"

extern char** environ;

namespace colon3r::service {
namespace {

// The supervisor's environment with `overrides` replacing (or adding) variables, built before
// fork: between fork and exec a multi-threaded process may only make async-signal-safe calls.
std::vector<std::string> ChildEnvironment(
    const std::vector<std::pair<std::string, std::string>>& overrides) {
  std::vector<std::string> env;
  for (char** e = environ; *e != nullptr; ++e) {
    const std::string entry(*e);
    const std::string name = entry.substr(0, entry.find('='));
    bool replaced = false;
    for (const auto& [key, value] : overrides) replaced = replaced || key == name;
    if (!replaced) env.push_back(entry);
  }
  for (const auto& [key, value] : overrides) env.push_back(key + "=" + value);
  return env;
}

double Now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

}  // namespace

std::string DescribeExit(int status) {
  if (WIFEXITED(status)) return "exit " + std::to_string(WEXITSTATUS(status));
  if (WIFSIGNALED(status)) {
    return "signal " + std::to_string(WTERMSIG(status)) + " (" + strsignal(WTERMSIG(status)) + ")";
  }
  return "status " + std::to_string(status);
}

Supervisor::Supervisor(std::vector<ChildSpec> children, SupervisorOptions options,
                       std::function<bool(const std::string&, int64_t)> ready)
    : options_(std::move(options)), ready_(std::move(ready)) {
  for (ChildSpec& spec : children) {
    Child c;
    c.spec = std::move(spec);
    children_.push_back(std::move(c));
  }
}

int Supervisor::restarts(const std::string& name) const {
  for (const Child& c : children_) {
    if (c.spec.name == name) return c.restarts;
  }
  return 0;
}

Status Supervisor::Start(Child& c) {
  if (access(c.spec.binary.c_str(), X_OK) != 0) {
    return FailedPreconditionError("service " + c.spec.name + ": cannot execute '" +
                                   c.spec.binary + "': " + std::strerror(errno));
  }
  const int log_fd = open(c.spec.log_path.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
  if (log_fd < 0) return IoError("service " + c.spec.name + ": cannot open log '" + c.spec.log_path + "'", errno);
  std::vector<std::string> argv_storage = {c.spec.binary};
  argv_storage.insert(argv_storage.end(), c.spec.args.begin(), c.spec.args.end());
  std::vector<char*> argv;
  for (std::string& a : argv_storage) argv.push_back(a.data());
  argv.push_back(nullptr);
  std::vector<std::string> env_storage = ChildEnvironment(c.spec.env);
  std::vector<char*> envp;
  for (std::string& e : env_storage) envp.push_back(e.data());
  envp.push_back(nullptr);
  const pid_t parent = getpid();
  const pid_t pid = fork();
  if (pid < 0) {
    close(log_fd);
    return IoError("service " + c.spec.name + ": fork", errno);
  }
  if (pid == 0) {
    // Child: own process group (a terminal's Ctrl-C reaches the supervisor, which stops the
    // children in order), SIGTERM when the supervisor dies, output to the log.
    setpgid(0, 0);
    prctl(PR_SET_PDEATHSIG, SIGTERM);
    if (getppid() != parent) _exit(127);
    dup2(log_fd, STDOUT_FILENO);
    dup2(log_fd, STDERR_FILENO);
    sigset_t none;
    sigemptyset(&none);
    sigprocmask(SIG_SETMASK, &none, nullptr);
    execve(argv[0], argv.data(), envp.data());
    _exit(127);
  }
  close(log_fd);
  c.pid = pid;
  c.state = "starting";
  c.started_at = Now();
  GetLogger("launch")->info("started service={} pid={} restarts={} log={}", c.spec.name, pid,
                            c.restarts, c.spec.log_path);
  return OkStatus();
}

void Supervisor::StopAll() {
  for (Child& c : children_) {
    if (c.pid > 0) kill(static_cast<pid_t>(c.pid), SIGTERM);
  }
  const double deadline = Now() + options_.shutdown_grace_s;
  bool any = true;
  while (any) {
    any = false;
    for (Child& c : children_) {
      if (c.pid <= 0) continue;
      int status = 0;
      const pid_t r = waitpid(static_cast<pid_t>(c.pid), &status, WNOHANG);
      if (r == static_cast<pid_t>(c.pid)) {
        c.pid = 0;
        c.last_status = status;
        if (c.state != "failed" && c.state != "done") c.state = "stopped";
        continue;
      }
      if (Now() > deadline) {
        GetLogger("launch")->warn("service={} did not stop within {} s: SIGKILL", c.spec.name,
                                  options_.shutdown_grace_s);
        kill(static_cast<pid_t>(c.pid), SIGKILL);
        waitpid(static_cast<pid_t>(c.pid), &status, 0);
        c.pid = 0;
        c.state = "killed";
        continue;
      }
      any = true;
    }
    if (any) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  WriteStatus();
}

void Supervisor::WriteStatus() const {
  if (options_.status_path.empty()) return;
  nlohmann::json services = nlohmann::json::array();
  for (const Child& c : children_) {
    services.push_back({{"name", c.spec.name},
                        {"pid", c.pid},
                        {"state", c.state},
                        {"restarts", c.restarts},
                        {"last_exit", c.last_status ? DescribeExit(c.last_status) : ""},
                        {"log", c.spec.log_path}});
  }
  const nlohmann::json j = {{"run_id", options_.run_id}, {"mode", options_.mode},
                            {"supervisor_pid", getpid()}, {"services", services}};
  const Status s = WriteFileAtomically(options_.status_path, j.dump(2) + "\n");
  if (!s.ok()) GetLogger("launch")->warn("cannot write {}: {}", options_.status_path, s.ToString());
}

Status Supervisor::Run(const std::atomic<bool>& stop) {
  auto log = GetLogger("launch");
  for (Child& c : children_) {
    const Status s = Start(c);
    if (!s.ok()) {
      c.state = "failed";
      StopAll();
      return s;
    }
  }
  WriteStatus();
  bool primary_done = false;
  double done_at = 0;
  while (true) {
    if (stop.load()) {
      log->info("stop requested: stopping every service");
      StopAll();
      return UnavailableError("stopped by signal");
    }
    bool changed = false;
    for (Child& c : children_) {
      if (c.pid > 0) {
        int status = 0;
        const pid_t r = waitpid(static_cast<pid_t>(c.pid), &status, WNOHANG);
        if (r == static_cast<pid_t>(c.pid)) {
          c.pid = 0;
          c.last_status = status;
          changed = true;
          const bool ok = WIFEXITED(status) && WEXITSTATUS(status) == 0;
          if (c.spec.name == options_.primary && ok) {
            c.state = "done";
            primary_done = true;
            done_at = Now();
            log->info("service={} finished the run", c.spec.name);
            continue;
          }
          if (ok) {
            // A service exits 0 only when the trainer said "done" (or it was told to stop):
            // its part of the run is over, nothing to restart.
            c.state = "done";
            continue;
          }
          const bool permanent = WIFEXITED(status) && WEXITSTATUS(status) == kPermanentFailureExit;
          if (permanent || c.restarts >= options_.max_restarts) {
            c.state = "failed";
            WriteStatus();
            StopAll();
            return UnavailableError(
                "service " + c.spec.name + " failed: " + DescribeExit(status) +
                (permanent ? " (a configuration or input error; a restart cannot fix it)"
                           : " after " + std::to_string(c.restarts) + " restarts") +
                "; see " + c.spec.log_path);
          }
          const double backoff = options_.restart_backoff_s * std::pow(2.0, c.crash_streak);
          ++c.crash_streak;
          c.state = "restarting";
          c.restart_at = Now() + backoff;
          log->warn("service={} exited ({}); restart {} of {} in {:.1f} s", c.spec.name,
                    DescribeExit(status), c.restarts + 1, options_.max_restarts, backoff);
        }
      }
      if (c.state == "restarting" && Now() >= c.restart_at) {
        ++c.restarts;
        RETURN_IF_ERROR(Start(c));
        changed = true;
      }
      if (c.state == "starting" && c.pid > 0) {
        if (ready_(c.spec.name, c.pid)) {
          c.state = "ready";
          c.crash_streak = 0;
          changed = true;
          log->info("service={} pid={} ready after {:.1f} s", c.spec.name, c.pid,
                    Now() - c.started_at);
        } else if (Now() - c.started_at > options_.startup_timeout_s) {
          c.state = "failed";
          WriteStatus();
          StopAll();
          return UnavailableError("service " + c.spec.name + " did not become ready within " +
                                  std::to_string(static_cast<int>(options_.startup_timeout_s)) +
                                  " s (pipeline.startup_timeout_s); see " + c.spec.log_path);
        }
      }
    }
    if (changed) WriteStatus();
    // On a node without the trainer the run is over when every local service has finished.
    bool has_primary = false, all_done = true;
    for (const Child& c : children_) {
      has_primary = has_primary || c.spec.name == options_.primary;
      all_done = all_done && c.state == "done";
    }
    if (!has_primary && all_done) return OkStatus();
    if (primary_done) {
      bool all = true;
      for (const Child& c : children_) all = all && c.pid == 0;
      if (all) return OkStatus();
      if (Now() - done_at > options_.shutdown_grace_s) {
        StopAll();
        return OkStatus();
      }
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
}

}  // namespace colon3r::service
