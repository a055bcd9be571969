// DashboardState and its two views, /metrics and /api/state (dashboard.hpp).
#include <chrono>
#include <cmath>
#include <filesystem>

#include "dashboard.hpp"
#include "colon3r/transport/names.hpp"

namespace colon3r::service {
namespace {

using training::GateAction;

double Seconds(DashboardClock::duration d) { return std::chrono::duration<double>(d).count(); }

double UnixNow() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

nlohmann::json Number(double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(); }

MetricFamily Gauge(std::string name, std::string help, double value) {
  return {std::move(name), MetricType::kGauge, std::move(help), {{{}, value}}};
}

MetricFamily Counter(std::string name, std::string help, double value) {
  return {std::move(name), MetricType::kCounter, std::move(help), {{{}, value}}};
}

// Decisions per action, from the counters the gate persists (exact after a restart): updates
// k < K_h held, k == K_h synced (K_h >= 1), every later one accepted or rejected.
std::map<std::string, int64_t> ActionCounts(const training::GateDecision& d, int64_t hold_updates) {
  const int64_t k = d.update;
  return {{"hold", hold_updates >= 1 ? std::min(k, hold_updates - 1) : 0},
          {"sync", hold_updates >= 1 && k >= hold_updates ? 1 : 0},
          {"accept", d.accepted},
          {"reject", d.rejected}};
}

nlohmann::json UpdateJson(const DashboardUpdate& u) {
  const training::GateDecision& d = u.decision;
  return {{"k", d.update},
          {"s_k", Number(d.s_k)},
          {"delta_scale", Number(d.delta_scale)},
          {"action", training::GateActionName(d.action)},
          {"q", d.q},
          {"teacher_version", d.teacher_version},
          {"accepted", d.accepted},
          {"rejected", d.rejected},
          {"staleness", u.staleness ? nlohmann::json(*u.staleness) : nlohmann::json()},
          {"time", u.unix_s}};
}

nlohmann::json MapJson(const transport::MapSummaryMsg& m, double age_s) {
  return {{"frames", m.frames},
          {"windows", m.windows},
          {"points", m.points},
          {"fragments", m.fragments},
          {"extent_min_cm", {m.extent_min[0], m.extent_min[1], m.extent_min[2]}},
          {"extent_max_cm", {m.extent_max[0], m.extent_max[1], m.extent_max[2]}},
          {"drift_cm", Number(m.drift_cm)},
          {"teacher_version", m.teacher_version},
          {"dropped_frames", m.dropped_frames},
          {"latency_ms", Number(m.latency_ms)},
          {"age_s", age_s}};
}

}  // namespace

void RateWindow::Add(DashboardClock::time_point t, double cumulative) {
  points_.emplace_back(t, cumulative);
  // Keep one point older than the window: the value at the window's start.
  const auto horizon = t - std::chrono::duration_cast<DashboardClock::duration>(
                               std::chrono::duration<double>(window_s_));
  while (points_.size() > 2 && points_[1].first <= horizon) points_.pop_front();
}

double RateWindow::PerSecond(DashboardClock::time_point now) const {
  if (points_.empty()) return 0;
  const auto horizon = now - std::chrono::duration_cast<DashboardClock::duration>(
                                 std::chrono::duration<double>(window_s_));
  // From the last point at or before the window's start (else the first point) to now.
  auto base = points_.front();
  for (const auto& p : points_) {
    if (p.first > horizon) break;
    base = p;
  }
  const double span = Seconds(now - base.first);
  return span > 0 ? (points_.back().second - base.second) / span : 0;
}

DashboardState::DashboardState(DashboardOptions options)
    : options_(std::move(options)), start_(DashboardClock::now()) {
  for (const std::string& s : options_.services) services_[s];
  for (const char* t : {transport::kGateStatsTopic, transport::kHeartbeatTopic,
                        transport::kMapSummaryTopic}) {
    topics_[t].rate.Add(start_, 0);
  }
}

void DashboardState::CountLocked(const std::string& topic, DashboardClock::time_point now) {
  TopicSeen& t = topics_[topic];
  ++t.received;
  t.rate.Add(now, static_cast<double>(t.received));
}

void DashboardState::OnStats(const transport::GateStatsMsg& m, DashboardClock::time_point now) {
  std::lock_guard<std::mutex> lock(mu_);
  CountLocked(transport::kGateStatsTopic, now);
  const auto a = nlohmann::json::parse(m.attrs_json, nullptr, false);
  if (a.is_object() && a.contains("staleness") && a["staleness"].is_number_integer()) {
    pending_staleness_[m.update] = a["staleness"].get<int64_t>();
    last_staleness_ = a["staleness"].get<int64_t>();
  }
}

void DashboardState::OnDecision(const training::GateDecision& d, DashboardClock::time_point) {
  std::lock_guard<std::mutex> lock(mu_);
  DashboardUpdate u{d, std::nullopt, UnixNow()};
  auto it = pending_staleness_.find(d.update);
  if (it != pending_staleness_.end()) u.staleness = it->second;
  pending_staleness_.erase(pending_staleness_.begin(), pending_staleness_.upper_bound(d.update));
  // A restarted trainer may send an update again: its decision replaces none, it is known.
  if (!history_.empty() && d.update <= history_.back().decision.update) return;
  history_.push_back(u);
  while (history_.size() > options_.history) history_.pop_front();
  ++decisions_;
  last_ = d;
}

void DashboardState::OnHeartbeat(const transport::HeartbeatMsg& m, DashboardClock::time_point now) {
  std::lock_guard<std::mutex> lock(mu_);
  CountLocked(transport::kHeartbeatTopic, now);
  ServiceSeen& s = services_[m.service];
  s.last = m;
  s.seen = now;
  s.heard = true;
  ++s.beats;
  s.updates.Add(now, static_cast<double>(m.update));
}

void DashboardState::OnMapSummary(const transport::MapSummaryMsg& m,
                                  DashboardClock::time_point now) {
  std::lock_guard<std::mutex> lock(mu_);
  CountLocked(transport::kMapSummaryTopic, now);
  map_ = m;
  map_seen_ = now;
}

bool DashboardState::AliveLocked(const ServiceSeen& s, DashboardClock::time_point now) const {
  return s.heard && Seconds(now - s.seen) <= options_.heartbeat_timeout_s &&
         s.last.state != "done" && s.last.state != "failed";
}

std::vector<MetricFamily> DashboardState::GateFamiliesLocked() const {
  const training::GateOptions& g = options_.gate;
  const training::GateDecision d = last_.value_or(training::GateDecision{});
  const double nan = std::nan("");
  MetricFamily actions{"colon3r_gate_actions_total", MetricType::kCounter,
                       "Gate decisions by action (hold, sync, accept, reject).", {}};
  const std::map<std::string, int64_t> counts = ActionCounts(d, g.hold_updates);
  for (const char* action : {"hold", "sync", "accept", "reject"}) {
    actions.samples.push_back({{{"action", action}}, static_cast<double>(counts.at(action))});
  }
  std::vector<MetricFamily> f = {
      Counter("colon3r_gate_updates_total", "Updates the gate has decided.",
              static_cast<double>(d.update)),
      actions,
      Counter("colon3r_gate_accepted_total", "Gated updates accepted (q_k = 1, EMA step).",
              static_cast<double>(d.accepted)),
      Counter("colon3r_gate_rejected_total", "Gated updates rejected (q_k = 0).",
              static_cast<double>(d.rejected)),
      Gauge("colon3r_gate_update", "k of the latest decision.", static_cast<double>(d.update)),
      Gauge("colon3r_gate_q", "q_k of the latest decision (1 accept, 0 otherwise).", d.q ? 1 : 0),
      // S_k; "_s_k" would read as an abbreviated unit (seconds) to promtool's lint.
      Gauge("colon3r_gate_mean_reliability",
            "S_k of the latest update: mean reliability weight of the target batch.",
            last_ ? d.s_k : nan),
      Gauge("colon3r_gate_delta_scale", "Delta_scale of the latest update: scale drift.",
            last_ ? d.delta_scale : nan),
      Gauge("colon3r_gate_tau_sup", "Threshold tau_sup: S_k must be at least this.", g.tau_sup),
      Gauge("colon3r_gate_tau_scale", "Threshold tau_scale: Delta_scale must be at most this.",
            g.tau_scale),
      Gauge("colon3r_gate_hold_updates", "K_h: updates the teacher is held before the sync.",
            static_cast<double>(g.hold_updates)),
      Gauge("colon3r_gate_ema_momentum", "EMA momentum mu of an accepted teacher step.",
            g.ema_momentum),
      Gauge("colon3r_teacher_version", "Teacher version after the latest decision.",
            static_cast<double>(d.teacher_version)),
      Gauge("colon3r_teacher_staleness_updates",
            "Staleness of the latest GateStats: k - 1 - update of the teacher weights used.",
            last_staleness_ ? static_cast<double>(*last_staleness_) : nan)};
  return f;
}

std::vector<MetricFamily> DashboardState::ServiceFamiliesLocked(
    DashboardClock::time_point now) const {
  MetricFamily up{"colon3r_service_up", MetricType::kGauge,
                  "1 when the service's heartbeat is recent and it is not done or failed.", {}};
  MetricFamily update{"colon3r_service_update", MetricType::kGauge,
                      "The update the service last reported in its heartbeat.", {}};
  MetricFamily rate{"colon3r_service_update_rate", MetricType::kGauge,
                    "Updates per second the service reported over the last 30 s.", {}};
  MetricFamily age{"colon3r_service_heartbeat_age_seconds", MetricType::kGauge,
                   "Seconds since the service's last heartbeat.", {}};
  MetricFamily beats{"colon3r_service_heartbeats_total", MetricType::kCounter,
                     "Heartbeats the gate received from the service.", {}};
  for (const auto& [name, s] : services_) {
    const std::vector<std::pair<std::string, std::string>> l = {{"service", name}};
    up.samples.push_back({l, AliveLocked(s, now) ? 1.0 : 0.0});
    beats.samples.push_back({l, static_cast<double>(s.beats)});
    if (!s.heard) continue;
    update.samples.push_back({l, static_cast<double>(s.last.update)});
    rate.samples.push_back({l, s.updates.PerSecond(now)});
    age.samples.push_back({l, Seconds(now - s.seen)});
  }
  MetricFamily received{"colon3r_gate_messages_received_total", MetricType::kCounter,
                        "Messages the gate received, by topic.", {}};
  MetricFamily topic_rate{"colon3r_gate_message_rate", MetricType::kGauge,
                          "Messages per second the gate received over the last 10 s, by topic.",
                          {}};
  for (const auto& [topic, t] : topics_) {
    received.samples.push_back({{{"topic", topic}}, static_cast<double>(t.received)});
    topic_rate.samples.push_back({{{"topic", topic}}, t.rate.PerSecond(now)});
  }
  return {up, update, rate, age, beats, received, topic_rate};
}

std::vector<MetricFamily> DashboardState::MapFamiliesLocked() const {
  const bool have = map_.has_value();
  const transport::MapSummaryMsg m = map_.value_or(transport::MapSummaryMsg{});
  auto gauge = [&](std::string name, std::string help, double v) {
    MetricFamily f{std::move(name), MetricType::kGauge, std::move(help), {}};
    if (have) f.samples.push_back({{}, v});
    return f;
  };
  MetricFamily extent{"colon3r_map_extent_meters", MetricType::kGauge,
                      "Bounds of the fused cloud in the map frame, by axis and bound.", {}};
  for (int i = 0; have && i < 3; ++i) {
    const std::string axis(1, static_cast<char>('x' + i));
    extent.samples.push_back({{{"axis", axis}, {"bound", "min"}}, m.extent_min[i] / 100});
    extent.samples.push_back({{{"axis", axis}, {"bound", "max"}}, m.extent_max[i] / 100});
  }
  MetricFamily dropped{"colon3r_map_dropped_frames_total", MetricType::kCounter,
                       "Frames the live source dropped (its bounded queue was full).", {}};
  if (have) dropped.samples.push_back({{}, static_cast<double>(std::max<int64_t>(0, m.dropped_frames))});
  return {gauge("colon3r_map_available", "1 once a MapSummary was received.", have ? 1 : 0),
          gauge("colon3r_map_points", "Points in the fused map.", static_cast<double>(m.points)),
          gauge("colon3r_map_frames", "Frames in the map.", static_cast<double>(m.frames)),
          gauge("colon3r_map_windows", "Windows chained into the map.",
                static_cast<double>(m.windows)),
          gauge("colon3r_map_fragments", "Chain breaks (windows without enough shared frames).",
                static_cast<double>(m.fragments)),
          gauge("colon3r_map_drift_meters", "Drift estimate: sum of the links' inlier RMS.",
                m.drift_cm / 100),
          gauge("colon3r_map_latency_seconds", "Capture to map update of the latest window.",
                m.latency_ms / 1000),
          extent, dropped};
}

Result<std::string> DashboardState::Metrics(DashboardClock::time_point now) const {
  std::lock_guard<std::mutex> lock(mu_);
  std::vector<MetricFamily> all = GateFamiliesLocked();
  const std::vector<MetricFamily> services = ServiceFamiliesLocked(now), map = MapFamiliesLocked();
  all.insert(all.end(), services.begin(), services.end());
  all.insert(all.end(), map.begin(), map.end());
  return RenderPrometheusText(all);
}

nlohmann::json DashboardState::State(DashboardClock::time_point now, int64_t since) const {
  std::lock_guard<std::mutex> lock(mu_);
  const training::GateOptions& g = options_.gate;
  nlohmann::json history = nlohmann::json::array();
  for (const DashboardUpdate& u : history_) {
    if (u.decision.update > since) history.push_back(UpdateJson(u));
  }
  nlohmann::json services = nlohmann::json::array();
  for (const auto& [name, s] : services_) {
    services.push_back({{"name", name},
                        {"alive", AliveLocked(s, now)},
                        {"state", s.heard ? s.last.state : "unseen"},
                        {"update", s.last.update},
                        {"pid", s.last.pid},
                        {"last_seen_s", s.heard ? nlohmann::json(Seconds(now - s.seen)) : nlohmann::json()},
                        {"update_rate", s.updates.PerSecond(now)}});
  }
  nlohmann::json topics = nlohmann::json::array();
  for (const auto& [topic, t] : topics_) {
    topics.push_back({{"topic", topic}, {"received", t.received}, {"rate", t.rate.PerSecond(now)}});
  }
  const training::GateDecision d = last_.value_or(training::GateDecision{});
  std::error_code ec;
  return {{"run_id", options_.run_id},
          {"mode", options_.mode},
          {"pipeline_mode", options_.pipeline_mode},
          {"time", UnixNow()},
          {"uptime_s", Seconds(now - start_)},
          {"thresholds",
           {{"tau_sup", g.tau_sup}, {"tau_scale", g.tau_scale}, {"hold_updates", g.hold_updates},
            {"ema_momentum", g.ema_momentum}, {"apply_gate", g.apply_gate}}},
          {"gate",
           {{"update", d.update}, {"teacher_version", d.teacher_version},
            {"accepted", d.accepted}, {"rejected", d.rejected},
            {"actions", ActionCounts(d, g.hold_updates)},
            {"staleness", last_staleness_ ? nlohmann::json(*last_staleness_) : nlohmann::json()}}},
          {"history_limit", options_.history},
          {"history", history},
          {"services", services},
          {"topics", topics},
          {"map", map_ ? MapJson(*map_, Seconds(now - map_seen_)) : nlohmann::json()},
          {"map_png", !options_.map_png.empty() && std::filesystem::is_regular_file(options_.map_png, ec)}};
}

}  // namespace colon3r::service
