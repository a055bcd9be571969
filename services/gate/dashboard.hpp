// The operators' dashboard of colon3r-gate (issue 11 part 4; config `pipeline.dashboard`): an HTTP
// server in its own thread with three read-only endpoints,
//
//   GET /metrics     Prometheus text format 0.0.4 (service/prometheus.hpp): gate updates and
//                    actions, accepted / rejected, S_k and Delta_scale with their thresholds,
//                    teacher version, staleness, per-service liveness and rates, map size;
//   GET /api/state   JSON: thresholds, the last `history` decisions (k, S_k, Delta_scale, action,
//                    q, counts, staleness), services, topics, the latest MapSummary. `?since=K`
//                    returns only the decisions after update K (the page polls incrementally);
//   GET /            one self-contained page (dashboard_page.hpp: inline CSS and JS, no external
//                    URL) polling /api/state every second and drawing on <canvas>;
//   GET /map.png     <map dir>/map.png (map.dir, default <run.dir>/map) when it exists, else 404.
//
// and the URL written to <run.dir>/dashboard.url (atomically) once it listens.
//
// Security. The server has no authentication and no TLS, so it binds to 127.0.0.1 by default and
// only the host's own users can reach it. Only GET / HEAD are answered (405 otherwise); no part of
// a request becomes a file path. To watch from another machine, keep the localhost binding and
//   * tunnel it over SSH:  ssh -N -L 8765:127.0.0.1:8765 user@gpu-host, then open
//     http://127.0.0.1:8765/ locally; or
//   * put a reverse proxy with TLS and authentication in front of it (nginx / Caddy with client
//     certificates or an auth provider), the proxy alone reachable from the network.
// Never set `bind: "0.0.0.0"` on a network others share: anyone there could read the run's state.
//
// Thread safety: DashboardState is fed by the gate loop and read by the server's threads; every
// member function locks its mutex.
#pragma once

#include <chrono>
#include <cstdint>
#include <deque>
#include <map>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "colon3r/core/status.hpp"
#include "colon3r/service/prometheus.hpp"
#include "colon3r/service/runtime.hpp"
#include "colon3r/training/gate.hpp"
#include "colon3r/transport/messages.hpp"
#include "colon3r/transport/topic.hpp"

namespace colon3r::service {

using DashboardClock = std::chrono::steady_clock;

// The per-second increase of a cumulative value (messages received, a service's update) over
// about the last `window_s` seconds: (latest value - value of the last point at or before
// now - window_s) / the time since that point; 0 once nothing changed for a window.
class RateWindow {
 public:
  explicit RateWindow(double window_s = 10) : window_s_(window_s) {}
  void Add(DashboardClock::time_point t, double cumulative);
  double PerSecond(DashboardClock::time_point now) const;

 private:
  double window_s_;
  std::deque<std::pair<DashboardClock::time_point, double>> points_;
};

struct DashboardOptions {
  training::GateOptions gate;  // thresholds, as the gate decides with them
  std::string run_id;
  std::string mode;           // adaptation mode name (colon3r, ema, ...)
  std::string pipeline_mode;  // lockstep | pipelined
  std::vector<std::string> services;  // expected services (listed, and down, before they appear)
  double heartbeat_timeout_s = 10;    // a service unheard this long is down
  size_t history = 5000;              // decisions kept for /api/state
  std::string map_png;                // <map dir>/map.png
};

// One decision as the dashboard keeps it.
struct DashboardUpdate {
  training::GateDecision decision;
  std::optional<int64_t> staleness;  // k - 1 - weights' update, from GateStats attrs_json
  double unix_s = 0;                 // wall time it was recorded
};

class DashboardState {
 public:
  explicit DashboardState(DashboardOptions options);

  // The gate loop. OnStats counts the message and keeps its staleness for OnDecision(k).
  void OnStats(const transport::GateStatsMsg& m, DashboardClock::time_point now);
  void OnDecision(const training::GateDecision& d, DashboardClock::time_point now);
  void OnHeartbeat(const transport::HeartbeatMsg& m, DashboardClock::time_point now);
  void OnMapSummary(const transport::MapSummaryMsg& m, DashboardClock::time_point now);

  // The server. InvalidArgument only for a programmer error in a metric's declaration.
  Result<std::string> Metrics(DashboardClock::time_point now) const;
  nlohmann::json State(DashboardClock::time_point now, int64_t since = 0) const;
  const DashboardOptions& options() const { return options_; }

 private:
  struct ServiceSeen {
    transport::HeartbeatMsg last;
    DashboardClock::time_point seen{};
    bool heard = false;
    int64_t beats = 0;
    RateWindow updates{30};
  };
  struct TopicSeen {
    int64_t received = 0;
    RateWindow rate;
  };
  void CountLocked(const std::string& topic, DashboardClock::time_point now);
  bool AliveLocked(const ServiceSeen& s, DashboardClock::time_point now) const;
  std::vector<MetricFamily> GateFamiliesLocked() const;
  std::vector<MetricFamily> ServiceFamiliesLocked(DashboardClock::time_point now) const;
  std::vector<MetricFamily> MapFamiliesLocked() const;

  const DashboardOptions options_;
  const DashboardClock::time_point start_;
  mutable std::mutex mu_;
  std::deque<DashboardUpdate> history_;
  int64_t decisions_ = 0;  // recorded by this process (restored ones included)
  std::optional<training::GateDecision> last_;
  std::optional<int64_t> last_staleness_;
  std::map<int64_t, int64_t> pending_staleness_;  // update -> staleness, until decided
  std::map<std::string, ServiceSeen> services_;
  std::map<std::string, TopicSeen> topics_;
  std::optional<transport::MapSummaryMsg> map_;
  DashboardClock::time_point map_seen_{};
};

// The HTTP server over a DashboardState (the endpoints above).
class DashboardServer {
 public:
  // Binds `bind`:`port` (0: any free port) and serves from a thread of its own; returns once it
  // accepts connections. Unavailable naming the address when it cannot bind.
  static Result<std::unique_ptr<DashboardServer>> Start(std::shared_ptr<const DashboardState> state,
                                                        const std::string& bind, int port,
                                                        std::shared_ptr<spdlog::logger> log);
  ~DashboardServer();  // Stop()
  DashboardServer(const DashboardServer&) = delete;
  DashboardServer& operator=(const DashboardServer&) = delete;

  // Closes the listening socket and joins the server thread (open connections end within 1 s).
  void Stop();
  int port() const { return port_; }
  const std::string& url() const { return url_; }  // "http://127.0.0.1:8765/"

 private:
  struct Impl;
  explicit DashboardServer(std::unique_ptr<Impl> impl, int port, std::string url);
  std::unique_ptr<Impl> impl_;
  int port_;
  std::string url_;
};

// The gate's dashboard: its state, the readers of the topics it shows beside the gate's own
// (colon3r/Heartbeat, status QoS; colon3r/MapSummary, state QoS) and, when
// pipeline.dashboard.enabled, its server, with <run.dir>/dashboard.url written and
// "dashboard: http://..." logged. Destruction stops the server first.
class Dashboard {
 public:
  static Result<Dashboard> Start(ServiceContext& context, const training::GateOptions& gate);

  // Takes every new heartbeat and map summary into the state (call it from the gate loop).
  Status Poll();
  DashboardState& state() { return *state_; }
  const DashboardServer* server() const { return server_.get(); }

 private:
  Dashboard(std::shared_ptr<DashboardState> state,
            transport::Reader<transport::HeartbeatMsg> heartbeats,
            transport::Reader<transport::MapSummaryMsg> maps,
            std::unique_ptr<DashboardServer> server)
      : state_(std::move(state)),
        heartbeats_(std::move(heartbeats)),
        maps_(std::move(maps)),
        server_(std::move(server)) {}
  std::shared_ptr<DashboardState> state_;
  transport::Reader<transport::HeartbeatMsg> heartbeats_;
  transport::Reader<transport::MapSummaryMsg> maps_;
  std::unique_ptr<DashboardServer> server_;
};

}  // namespace colon3r::service
