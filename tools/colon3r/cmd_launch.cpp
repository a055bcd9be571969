// `colon3r launch --config F [--mode lockstep|pipelined]`: stage 2 as the five services on this
// machine (SERVICES.md §4), supervised; the same configuration, Theta_0 and run directory as
// `colon3r adapt`, and the same files under it, plus services.json and logs/services/<name>.log.
// `colon3r monitor --config F [--once] [--json]`: the live gate table and who is alive.
#include <signal.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <set>
#include <string>
#include <thread>

#include "colon3r/adaptation/mode.hpp"
#include "colon3r/core/config.hpp"
#include "colon3r/core/json_fields.hpp"
#include "colon3r/core/logging.hpp"
#include "colon3r/idl/colon3r_config.pb.h"
#include "colon3r/service/runtime.hpp"
#include "colon3r/service/supervisor.hpp"
#include "colon3r/training/gate.hpp"
#include "colon3r/transport/names.hpp"
#include "colon3r/transport/qos.hpp"
#include "colon3r/transport/topic.hpp"
#include "commands.hpp"

namespace colon3r::cli {
namespace fs = std::filesystem;
namespace {

std::atomic<bool> g_stop{false};
void OnSignal(int) { g_stop.store(true); }

// The folder of the running executable: the services are built next to `colon3r`.
std::string ServiceDir() {
  if (const char* dir = std::getenv("COLON3R_SERVICE_DIR")) return dir;
  std::error_code ec;
  const fs::path self = fs::read_symlink("/proc/self/exe", ec);
  return ec ? std::string("build/bin") : self.parent_path().string();
}

Result<config::Colon3rConfig> LoadWithOverrides(const Flags& flags) {
  config::Colon3rConfig config;
  RETURN_IF_ERROR(LoadConfig(flags.Get("config"), &config));
  if (flags.Has("mode")) {
    const std::string m = flags.Get("mode");
    if (m != "lockstep" && m != "pipelined") {
      return InvalidArgumentError("--mode " + m + ": expected lockstep or pipelined");
    }
    config.mutable_pipeline()->set_mode(m);
  }
  if (flags.Has("adapt-mode")) config.mutable_adaptation()->set_mode(flags.Get("adapt-mode"));
  return config;
}

// The DDS Security identity (deploy/cyclonedds/secure.xml: ${COLON3R_DDS_IDENTITY}, a folder of
// deploy/security/make_test_pki.sh's PKI) of every service process launch starts; a child's value
// replaces an inherited one. Without secure.xml in the profile nothing reads it.
constexpr char kIdentityEnv[] = "COLON3R_DDS_IDENTITY";
// The identity of launch's and monitor's own participant, unless COLON3R_DDS_IDENTITY names
// another: they only read (heartbeats; the gate log and statistics), as its permissions allow.
constexpr char kObserverIdentity[] = "monitor";

// Gives this process the observer identity when the environment names none. Called before any
// participant (Cyclone expands ${COLON3R_DDS_IDENTITY} when the domain is created) and before any
// thread that could read the environment concurrently.
void DefaultObserverIdentity() { setenv(kIdentityEnv, kObserverIdentity, /*overwrite=*/0); }

Result<transport::Participant> Join(const config::Colon3rConfig& config, const std::string& run_id,
                                    const std::string& name) {
  transport::ParticipantOptions po;
  po.domain_id = config.pipeline().domain_id();
  po.profile_xml_path = config.pipeline().profile();
  po.run_id = run_id;
  po.service_name = name;
  return transport::Participant::Create(po);
}

// A data-parallel student (pipeline.data_parallel.ranks > 1): the student service is rank 0;
// ranks 1.. are `colon3r adapt --rank R` on this machine, which only compute and all-reduce
// their source microbatches (no DDS; supervised like the services, "ready" while they run).
// Ranks on other machines: start `colon3r adapt --config F --rank R` there instead and set
// pipeline.student.enabled on this one as usual.
std::vector<service::ChildSpec> DataParallelRanks(const config::Colon3rConfig& config,
                                                  const Flags& flags, const fs::path& log_dir) {
  std::vector<service::ChildSpec> out;
  if (!service::ServiceConfigOf(config.pipeline(), "student").enabled()) return out;
  std::error_code ec;
  const fs::path self = fs::read_symlink("/proc/self/exe", ec);  // this colon3r
  for (int rank = 1; rank < config.pipeline().data_parallel().ranks(); ++rank) {
    const std::string name = "student-rank" + std::to_string(rank);
    std::vector<std::string> args = {"adapt", "--config", flags.Get("config"), "--mode",
                                     config.adaptation().mode(), "--rank", std::to_string(rank)};
    if (flags.Has("init")) args.insert(args.end(), {"--init", flags.Get("init")});
    out.push_back({name, ec ? ServiceDir() + "/colon3r" : self.string(), args,
                   (log_dir / (name + ".log")).string(), {}});
  }
  return out;
}

Status RunLaunch(const Flags& flags) {
  ASSIGN_OR_RETURN(const config::Colon3rConfig config, LoadWithOverrides(flags));
  RETURN_IF_ERROR(InitLogging(config.logging().level()));
  auto log = GetLogger("launch");
  ASSIGN_OR_RETURN(const adaptation::AdaptationMode mode,
                   adaptation::ParseAdaptationMode(config.adaptation().mode()));
  const std::string run_id = service::DefaultRunId(config);
  const fs::path run_dir = config.run().dir();
  const fs::path log_dir = run_dir / "logs" / "services";
  std::error_code ec;
  fs::create_directories(log_dir, ec);
  if (ec) return IoError("cannot create '" + log_dir.string() + "': " + ec.message());

  std::vector<std::string> names = {"ingest"};
  if (!config.pipeline().live().kind().empty()) names.push_back("mapper");  // the live map
  if (adaptation::TraitsOf(mode).target) names.insert(names.end(), {"teacher", "reliability", "gate"});
  names.push_back("student");
  std::vector<std::string> args = {"--config", flags.Get("config"), "--run-id", run_id,
                                   "--adapt-mode", config.adaptation().mode(), "--pipeline-mode",
                                   config.pipeline().mode()};
  if (flags.Has("init")) args.insert(args.end(), {"--init", flags.Get("init")});
  std::vector<service::ChildSpec> children;
  for (const std::string& name : names) {
    if (!service::ServiceConfigOf(config.pipeline(), name).enabled()) {
      log->info("service={} disabled here (pipeline.{}.enabled = false): runs on another node",
                name, name);
      continue;
    }
    children.push_back({name, ServiceDir() + "/colon3r-" + name, args,
                        (log_dir / (name + ".log")).string(), {{kIdentityEnv, name}}});
  }
  const std::vector<service::ChildSpec> ranks = DataParallelRanks(config, flags, log_dir);
  std::set<std::string> peers;
  for (const service::ChildSpec& rank : ranks) {
    peers.insert(rank.name);
    children.push_back(rank);
  }

  // Readiness: the heartbeat of each child's own process.
  DefaultObserverIdentity();
  ASSIGN_OR_RETURN(transport::Participant participant, Join(config, run_id, "colon3r-launch"));
  ASSIGN_OR_RETURN(auto beats, transport::Reader<transport::HeartbeatMsg>::Create(
                                   participant, transport::kHeartbeatTopic,
                                   transport::QosClass::kStatus, run_id));
  std::map<std::string, std::pair<int64_t, std::string>> seen;  // name -> (pid, state)
  auto ready = [&](const std::string& name, int64_t pid) {
    if (peers.count(name)) return true;  // a data-parallel rank has no DDS heartbeat
    auto samples = beats.Take();
    if (samples.ok()) {
      for (const auto& b : *samples) seen[b.service] = {b.pid, b.state};
    }
    auto it = seen.find(name);
    return it != seen.end() && it->second.first == pid &&
           (it->second.second == "ready" || it->second.second == "working");
  };

  service::SupervisorOptions so;
  so.max_restarts = config.pipeline().max_restarts();
  so.restart_backoff_s = config.pipeline().restart_backoff_s();
  so.startup_timeout_s = config.pipeline().startup_timeout_s();
  so.status_path = (run_dir / "services.json").string();
  so.run_id = run_id;
  so.mode = config.pipeline().mode();
  struct sigaction sa {};
  sa.sa_handler = OnSignal;
  sigaction(SIGTERM, &sa, nullptr);
  sigaction(SIGINT, &sa, nullptr);
  log->info("launch run_id={} mode={} adapt_mode={} services={} run_dir={} dds_identity={} "
            "(services: their own names)",
            run_id, config.pipeline().mode(), config.adaptation().mode(), children.size(),
            run_dir.string(), std::getenv(kIdentityEnv));
  const auto t0 = std::chrono::steady_clock::now();
  service::Supervisor supervisor(std::move(children), so, ready);
  RETURN_IF_ERROR(supervisor.Run(g_stop));
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const std::string name = adaptation::AdaptationModeName(mode);
  std::printf("%s: %s run of %d updates through the services in %.1f s\n", name.c_str(),
              config.pipeline().mode().c_str(), config.adaptation().updates(), seconds);
  std::printf("weights: %s\nlog:     %s\nservices: %s (logs under %s)\n",
              (run_dir / "checkpoints" / (name + ".safetensors")).c_str(),
              (run_dir / "logs" / (name + ".jsonl")).c_str(), so.status_path.c_str(),
              log_dir.c_str());
  return OkStatus();
}

std::string Num(double v) {
  if (!std::isfinite(v)) return "-";
  char b[32];
  std::snprintf(b, sizeof(b), "%.4f", v);
  return b;
}

Status RunMonitor(const Flags& flags) {
  ASSIGN_OR_RETURN(const config::Colon3rConfig config, LoadWithOverrides(flags));
  RETURN_IF_ERROR(InitLogging(config.logging().level()));
  const std::string run_id = flags.Has("run-id") ? flags.Get("run-id") : service::DefaultRunId(config);
  const bool once = flags.GetSwitch("once"), json = flags.GetSwitch("json");
  ASSIGN_OR_RETURN(const double wait_s, flags.GetDouble("wait"));
  DefaultObserverIdentity();
  ASSIGN_OR_RETURN(transport::Participant participant, Join(config, run_id, "colon3r-monitor"));
  using transport::QosClass;
  ASSIGN_OR_RETURN(auto beats, transport::Reader<transport::HeartbeatMsg>::Create(
                                   participant, transport::kHeartbeatTopic, QosClass::kStatus,
                                   run_id));
  ASSIGN_OR_RETURN(auto gate_log, transport::Reader<transport::GateDecisionMsg>::Create(
                                      participant, transport::kGateLogTopic, QosClass::kState,
                                      run_id));
  ASSIGN_OR_RETURN(auto stats, transport::Reader<transport::GateStatsMsg>::Create(
                                   participant, transport::kGateStatsTopic, QosClass::kControl,
                                   run_id));
  struct sigaction sa {};
  sa.sa_handler = OnSignal;
  sigaction(SIGTERM, &sa, nullptr);
  sigaction(SIGINT, &sa, nullptr);
  std::map<std::string, transport::HeartbeatMsg> alive;
  std::map<int64_t, int64_t> staleness;  // update -> staleness from GateStats
  std::optional<transport::GateDecisionMsg> last;
  std::map<std::string, int64_t> counts = {{"hold", 0}, {"sync", 0}, {"accept", 0}, {"reject", 0}};
  if (!once && !json) {
    std::printf("%8s %-7s %2s %8s %10s %8s %9s %9s  alive\n", "update", "action", "q", "S_k",
                "D_scale", "version", "acc/rej", "stale");
  }
  const auto t0 = std::chrono::steady_clock::now();
  while (!g_stop.load()) {
    ASSIGN_OR_RETURN(auto b, beats.Take());
    for (auto& m : b) alive[m.service] = m;
    ASSIGN_OR_RETURN(auto s, stats.Take());
    for (auto& m : s) {
      // The staleness is shown when the trainer sent one; a sample without is shown without.
      const auto a = JsonFields::Parse(m.attrs_json, "", StatusCode::kInvalidArgument);
      const Result<int64_t> stale = a.ok() ? a->Int("staleness") : Result<int64_t>(a.status());
      if (stale.ok()) staleness[m.update] = *stale;
    }
    ASSIGN_OR_RETURN(auto d, gate_log.Take());
    for (auto& m : d) {
      const char* action =
          training::GateActionName(static_cast<training::GateAction>(std::clamp(m.action, 0, 3)));
      ++counts[action];
      last = m;
      if (!once && !json) {
        std::string who;
        for (const auto& [name, hb] : alive) who += name + ":" + hb.state + " ";
        std::printf("%8lld %-7s %2d %8s %10s %8lld %4lld/%-4lld %9s  %s\n",
                    static_cast<long long>(m.update), action, m.q ? 1 : 0, Num(m.s_k).c_str(),
                    Num(m.delta_scale).c_str(), static_cast<long long>(m.teacher_version),
                    static_cast<long long>(m.accepted), static_cast<long long>(m.rejected),
                    staleness.count(m.update) ? std::to_string(staleness[m.update]).c_str() : "-",
                    who.c_str());
        std::fflush(stdout);
      } else if (json && !once) {
        std::printf("%s\n", nlohmann::json{{"update", m.update}, {"action", action}, {"q", m.q},
                                           {"s_k", m.s_k}, {"delta_scale", m.delta_scale},
                                           {"teacher_version", m.teacher_version}}
                                .dump()
                                .c_str());
        std::fflush(stdout);
      }
    }
    if (once && std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() > wait_s) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  if (once) {
    nlohmann::json services = nlohmann::json::object();
    for (const auto& [name, hb] : alive) {
      services[name] = {{"pid", hb.pid}, {"state", hb.state}, {"update", hb.update}};
    }
    nlohmann::json out = {{"run_id", run_id}, {"alive", services}};
    if (last) {
      out["last_decision"] = {{"update", last->update},
                              {"action", training::GateActionName(static_cast<training::GateAction>(
                                             std::clamp(last->action, 0, 3)))},
                              {"teacher_version", last->teacher_version},
                              {"accepted", last->accepted},
                              {"rejected", last->rejected}};
    }
    if (json) {
      std::printf("%s\n", out.dump(2).c_str());
    } else {
      std::printf("run %s\n", run_id.c_str());
      for (const auto& [name, hb] : alive) {
        std::printf("  %-12s pid %-8lld %-8s update %lld\n", name.c_str(),
                    static_cast<long long>(hb.pid), hb.state.c_str(),
                    static_cast<long long>(hb.update));
      }
      if (last) {
        std::printf("  last decision: update %lld, teacher version %lld, %lld accepted, %lld rejected\n",
                    static_cast<long long>(last->update),
                    static_cast<long long>(last->teacher_version),
                    static_cast<long long>(last->accepted), static_cast<long long>(last->rejected));
      }
    }
  }
  return OkStatus();
}

}  // namespace

Command LaunchCommand() {
  return {"launch",
          "stage 2 as the five DDS services on this machine, supervised (restart on crash, clean "
          "stop on SIGTERM / SIGINT); same config and files as `colon3r adapt`",
          "colon3r launch --config FILE [--mode lockstep|pipelined] [--adapt-mode M] [--init W]",
          {{"config", "Colon3R configuration with its pipeline { ... } block", false, true, ""},
           {"mode", "override pipeline.mode: lockstep | pipelined", false, false, ""},
           {"adapt-mode", "override adaptation.mode (colon3r, source_only, ema, ...)", false,
            false, ""},
           {"init", "Theta_0 weights (default <run>/checkpoints/theta0.safetensors)", false,
            false, ""}},
          &RunLaunch};
}

Command MonitorCommand() {
  return {"monitor",
          "the live gate table (one line per decision: action, S_k, Delta_scale, version, "
          "staleness) and the services alive, over DDS",
          "colon3r monitor --config FILE [--once] [--json] [--wait S] [--run-id ID]",
          {{"config", "the run's configuration (its pipeline block: domain, profile)", false, true,
            ""},
           {"once", "print who is alive and the last decision, then exit", true, false, ""},
           {"json", "JSON instead of a table", true, false, ""},
           {"wait", "with --once: seconds to listen first", false, false, "2"},
           {"run-id", "the run to watch (default: as colon3r launch derives it)", false, false, ""},
           {"adapt-mode", "override adaptation.mode (part of the derived run id)", false, false,
            ""},
           {"mode", "override pipeline.mode", false, false, ""}},
          &RunMonitor};
}

}  // namespace colon3r::cli
