// DashboardServer (cpp-httplib) and the gate's Dashboard wiring (dashboard.hpp).
#include <spdlog/spdlog.h>

#include <filesystem>
#include <thread>

#include "colon3r/adaptation/mode.hpp"
#include "colon3r/core/file_util.hpp"
#include "colon3r/transport/names.hpp"
#include "colon3r/transport/qos.hpp"
#include "dashboard.hpp"
#include "dashboard_page.hpp"
// Last: httplib.h includes <resolv.h>, whose `_res` macro breaks Eigen's headers (a parameter name).
#include <httplib.h>

namespace colon3r::service {
namespace fs = std::filesystem;
namespace {

// Headers of every response: nothing is cached, sniffed or loaded from elsewhere (the page is
// self-contained; the policy makes a stray external URL fail loudly in the browser).
const httplib::Headers& SafeHeaders() {
  static const httplib::Headers h = {
      {"Cache-Control", "no-store"},
      {"X-Content-Type-Options", "nosniff"},
      {"Content-Security-Policy",
       "default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; "
       "img-src 'self'; connect-src 'self'"}};
  return h;
}

std::string HostForUrl(const std::string& bind) {
  return bind.find(':') != std::string::npos ? "[" + bind + "]" : bind;
}

int64_t SinceParam(const httplib::Request& req) {
  if (!req.has_param("since")) return 0;
  const std::string v = req.get_param_value("since");
  char* end = nullptr;
  const long long k = std::strtoll(v.c_str(), &end, 10);
  return (end != nullptr && *end == '\0' && !v.empty()) ? static_cast<int64_t>(k) : 0;
}

void Route(httplib::Server& server, const std::shared_ptr<const DashboardState>& state,
           const std::shared_ptr<spdlog::logger>& log) {
  server.set_pre_routing_handler([](const httplib::Request& req, httplib::Response& res) {
    if (req.method == "GET" || req.method == "HEAD") return httplib::Server::HandlerResponse::Unhandled;
    res.status = 405;
    res.set_header("Allow", "GET, HEAD");
    res.set_content("only GET\n", "text/plain");
    return httplib::Server::HandlerResponse::Handled;
  });
  server.Get("/", [](const httplib::Request&, httplib::Response& res) {
    res.set_content(kDashboardPage, "text/html; charset=utf-8");
  });
  server.Get("/metrics", [state, log](const httplib::Request&, httplib::Response& res) {
    const Result<std::string> text = state->Metrics(DashboardClock::now());
    if (!text.ok()) {
      log->error("dashboard /metrics: {}", text.status().ToString());
      res.status = 500;
      res.set_content(text.status().ToString() + "\n", "text/plain");
      return;
    }
    res.set_content(*text, kPrometheusContentType);
  });
  server.Get("/api/state", [state](const httplib::Request& req, httplib::Response& res) {
    // Names off the wire may be invalid UTF-8: replaced, never thrown on.
    res.set_content(state->State(DashboardClock::now(), SinceParam(req))
                        .dump(-1, ' ', false, nlohmann::json::error_handler_t::replace),
                    "application/json");
  });
  // The one file served: a fixed path from the configuration, never one from the request.
  server.Get("/map.png", [state](const httplib::Request&, httplib::Response& res) {
    Result<std::string> png = state->options().map_png.empty()
                                  ? Result<std::string>(NotFoundError("no map dir"))
                                  : ReadFileToString(state->options().map_png);
    if (!png.ok()) {
      res.status = 404;
      res.set_content("no map preview yet\n", "text/plain");
      return;
    }
    res.set_content(std::move(png).value(), "image/png");
  });
}

void WarnIfExposed(spdlog::logger& log, const std::string& bind) {
  if (bind == "127.0.0.1" || bind == "::1" || bind == "localhost") return;
  log.warn("dashboard bound to {}: reachable from the network without authentication; prefer "
           "127.0.0.1 with an SSH tunnel or an authenticating TLS proxy (dashboard.hpp)",
           bind);
}

}  // namespace

struct DashboardServer::Impl {
  httplib::Server server;
  std::thread thread;
};

DashboardServer::DashboardServer(std::unique_ptr<Impl> impl, int port, std::string url)
    : impl_(std::move(impl)), port_(port), url_(std::move(url)) {}

DashboardServer::~DashboardServer() { Stop(); }

Result<std::unique_ptr<DashboardServer>> DashboardServer::Start(
    std::shared_ptr<const DashboardState> state, const std::string& bind, int port,
    std::shared_ptr<spdlog::logger> log) {
  auto impl = std::make_unique<Impl>();
  httplib::Server& s = impl->server;
  s.set_default_headers(SafeHeaders());
  s.set_keep_alive_timeout(1);  // bounds Stop(): an idle keep-alive connection ends within 1 s
  s.set_read_timeout(2);
  s.set_payload_max_length(1 << 16);
  // httplib's default sets SO_REUSEPORT, which lets a second gate (a parallel run) bind the same
  // port and silently share it; SO_REUSEADDR alone only allows rebinding over TIME_WAIT (a
  // restarted gate).
  s.set_socket_options([](socket_t sock) {
    int yes = 1;
    setsockopt(sock, SOL_SOCKET, SO_REUSEADDR, &yes, sizeof(yes));
  });
  Route(s, state, log);
  const int bound = port == 0 ? s.bind_to_any_port(bind) : (s.bind_to_port(bind, port) ? port : -1);
  if (bound <= 0) {
    return UnavailableError("pipeline.dashboard: cannot listen on " + bind + ":" +
                            std::to_string(port) + " (address in use or not local)");
  }
  impl->thread = std::thread([server = &impl->server] { server->listen_after_bind(); });
  // stop() before the loop runs would be lost (httplib checks is_running()): wait for it.
  for (int i = 0; i < 5000 && !s.is_running(); ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  const std::string url = "http://" + HostForUrl(bind) + ":" + std::to_string(bound) + "/";
  return std::unique_ptr<DashboardServer>(new DashboardServer(std::move(impl), bound, url));
}

void DashboardServer::Stop() {
  if (!impl_ || !impl_->thread.joinable()) return;
  impl_->server.stop();
  impl_->thread.join();
}

Result<Dashboard> Dashboard::Start(ServiceContext& c, const training::GateOptions& gate) {
  const config::PipelineConfig& p = c.config.pipeline();
  DashboardOptions o;
  o.gate = gate;
  o.run_id = c.run_id;
  o.mode = c.config.adaptation().mode();
  o.pipeline_mode = p.mode();
  o.services = {"ingest", "teacher", "reliability", "student", "gate"};
  if (!p.live().kind().empty()) o.services.push_back("mapper");
  o.heartbeat_timeout_s = p.heartbeat_timeout_s();
  const fs::path run_dir = c.config.run().dir();
  const fs::path map_dir = LiveMapDir(c.config);
  o.map_png = (map_dir / "map.png").string();
  auto state = std::make_shared<DashboardState>(std::move(o));

  ASSIGN_OR_RETURN(auto beats, transport::Reader<transport::HeartbeatMsg>::Create(
                                   *c.participant, transport::kHeartbeatTopic,
                                   transport::QosClass::kStatus, c.run_id));
  ASSIGN_OR_RETURN(auto maps, transport::Reader<transport::MapSummaryMsg>::Create(
                                  *c.participant, transport::kMapSummaryTopic,
                                  transport::QosClass::kState, c.run_id));
  std::unique_ptr<DashboardServer> server;
  if (p.dashboard().enabled()) {
    const std::string url_file = (run_dir / "dashboard.url").string();
    auto started = DashboardServer::Start(state, p.dashboard().bind(), p.dashboard().port(), c.log);
    if (!started.ok()) {
      // The gate decides with or without its dashboard; a taken port must not stop training.
      c.log->error("dashboard: {}; the gate runs without it", started.status().ToString());
      std::error_code ec;
      fs::remove(url_file, ec);  // an older incarnation's URL would point elsewhere
    } else {
      server = std::move(started).value();
      RETURN_IF_ERROR(WriteFileAtomically(url_file, server->url() + "\n"));
      c.log->info("dashboard: {} (Prometheus: {}metrics; URL in {})", server->url(), server->url(),
                  url_file);
      WarnIfExposed(*c.log, p.dashboard().bind());
    }
  }
  return Dashboard(std::move(state), std::move(beats), std::move(maps), std::move(server));
}

Status Dashboard::Poll() {
  const auto now = DashboardClock::now();
  ASSIGN_OR_RETURN(auto beats, heartbeats_.Take());
  for (const transport::HeartbeatMsg& b : beats) state_->OnHeartbeat(b, now);
  ASSIGN_OR_RETURN(auto maps, maps_.Take());
  for (const transport::MapSummaryMsg& m : maps) state_->OnMapSummary(m, now);
  return OkStatus();
}

}  // namespace colon3r::service
