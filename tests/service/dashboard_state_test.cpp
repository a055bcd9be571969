// The gate dashboard's state (services/gate/dashboard.hpp) fed as the gate loop feeds it, with
// decisions of a real TeacherGate: action counts, liveness, rates, bounded history, staleness and
// the map summary, as /metrics and /api/state show them.
#include "dashboard.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "colon3r/testing/status_matchers.hpp"

namespace colon3r::service {
namespace {

using std::chrono::seconds;
using ::testing::HasSubstr;
using ::testing::Not;

DashboardOptions Options(size_t history = 5000) {
  DashboardOptions o;
  o.gate.hold_updates = 3;
  o.gate.tau_sup = 0.05;
  o.gate.tau_scale = 0.15;
  o.run_id = "run-a";
  o.mode = "colon3r";
  o.pipeline_mode = "lockstep";
  o.services = {"gate", "student", "teacher"};
  o.heartbeat_timeout_s = 10;
  o.history = history;
  return o;
}

// Updates 1..n decided by a real gate: S_k alternates above and below tau_sup after K_h = 3.
void Decide(DashboardState& state, int n, DashboardClock::time_point t) {
  training::TeacherGate gate(state.options().gate);
  for (int k = 1; k <= n; ++k) {
    transport::GateStatsMsg stats;
    stats.update = k;
    stats.s_k = k % 2 == 0 ? 0.2 : 0.01;
    stats.delta_scale = 0.1;
    stats.attrs_json = "{\"staleness\": " + std::to_string(k % 3) + "}";
    state.OnStats(stats, t);
    state.OnDecision(gate.Decide(k, stats.s_k, stats.delta_scale), t);
  }
}

transport::HeartbeatMsg Beat(const std::string& service, const std::string& st, int64_t update) {
  transport::HeartbeatMsg b;
  b.run_id = "run-a";
  b.service = service;
  b.pid = 42;
  b.state = st;
  b.update = update;
  return b;
}

TEST(RateWindow, IsTheIncreaseOverTheLastWindowPerSecond) {
  const auto t0 = DashboardClock::now();
  RateWindow rate(10);
  EXPECT_EQ(rate.PerSecond(t0), 0);
  rate.Add(t0, 0);
  rate.Add(t0 + seconds(5), 10);
  EXPECT_DOUBLE_EQ(rate.PerSecond(t0 + seconds(5)), 2.0);  // younger than the window: 10 / 5 s
  rate.Add(t0 + seconds(20), 40);
  EXPECT_DOUBLE_EQ(rate.PerSecond(t0 + seconds(20)), 2.0);  // from t0 + 5 s: (40 - 10) / 15 s
  rate.Add(t0 + seconds(25), 70);
  EXPECT_DOUBLE_EQ(rate.PerSecond(t0 + seconds(25)), 3.0);  // (70 - 10) / 20 s
  rate.Add(t0 + seconds(40), 100);
  EXPECT_DOUBLE_EQ(rate.PerSecond(t0 + seconds(40)), 2.0);  // from t0 + 25 s: 30 / 15 s
  EXPECT_DOUBLE_EQ(rate.PerSecond(t0 + seconds(80)), 0.0);  // silent for longer than the window
}

TEST(DashboardState, CountsActionsAsTheGateDecidedThem) {
  DashboardState state(Options());
  Decide(state, 8, DashboardClock::now());
  ASSERT_OK_AND_ASSIGN(const std::string m, state.Metrics(DashboardClock::now()));
  // k = 1, 2 held; k = 3 synced; k = 4, 6, 8 accepted (S_k 0.2); k = 5, 7 rejected (S_k 0.01).
  EXPECT_THAT(m, HasSubstr("colon3r_gate_updates_total 8\n"));
  EXPECT_THAT(m, HasSubstr("colon3r_gate_actions_total{action=\"hold\"} 2\n"));
  EXPECT_THAT(m, HasSubstr("colon3r_gate_actions_total{action=\"sync\"} 1\n"));
  EXPECT_THAT(m, HasSubstr("colon3r_gate_actions_total{action=\"accept\"} 3\n"));
  EXPECT_THAT(m, HasSubstr("colon3r_gate_actions_total{action=\"reject\"} 2\n"));
  EXPECT_THAT(m, HasSubstr("colon3r_gate_accepted_total 3\n"));
  EXPECT_THAT(m, HasSubstr("colon3r_gate_rejected_total 2\n"));
  EXPECT_THAT(m, HasSubstr("colon3r_gate_mean_reliability 0.20000000000000001\n"));
  EXPECT_THAT(m, HasSubstr("colon3r_gate_tau_sup 0.050000000000000003\n"));
  EXPECT_THAT(m, HasSubstr("colon3r_teacher_version 4\n"));  // sync + 3 accepts
  EXPECT_THAT(m, HasSubstr("colon3r_teacher_staleness_updates 2\n"));  // 8 % 3
  EXPECT_THAT(m, HasSubstr("colon3r_gate_messages_received_total{topic=\"colon3r/GateStats\"} 8\n"));
}

TEST(DashboardState, AServiceIsUpWhileItsHeartbeatIsRecentAndItIsNotDone) {
  DashboardState state(Options());
  const auto t0 = DashboardClock::now();
  state.OnHeartbeat(Beat("student", "working", 4), t0);
  state.OnHeartbeat(Beat("teacher", "done", 9), t0);
  state.OnHeartbeat(Beat("student", "working", 10), t0 + seconds(3));
  ASSERT_OK_AND_ASSIGN(std::string m, state.Metrics(t0 + seconds(3)));
  EXPECT_THAT(m, HasSubstr("colon3r_service_up{service=\"student\"} 1\n"));
  EXPECT_THAT(m, HasSubstr("colon3r_service_up{service=\"teacher\"} 0\n"));  // done
  EXPECT_THAT(m, HasSubstr("colon3r_service_up{service=\"gate\"} 0\n"));     // never heard
  EXPECT_THAT(m, Not(HasSubstr("colon3r_service_update{service=\"gate\"}")));
  EXPECT_THAT(m, HasSubstr("colon3r_service_update{service=\"student\"} 10\n"));
  EXPECT_THAT(m, HasSubstr("colon3r_service_update_rate{service=\"student\"} 2\n"));  // 6 / 3 s
  ASSERT_OK_AND_ASSIGN(m, state.Metrics(t0 + seconds(14)));  // 11 s without a heartbeat
  EXPECT_THAT(m, HasSubstr("colon3r_service_up{service=\"student\"} 0\n"));
  const nlohmann::json s = state.State(t0 + seconds(14));
  ASSERT_EQ(s["services"].size(), 3u);
  EXPECT_EQ(s["services"][1]["name"], "student");
  EXPECT_EQ(s["services"][1]["alive"], false);
  EXPECT_EQ(s["services"][1]["state"], "working");
  EXPECT_EQ(s["services"][0]["state"], "unseen");
}

TEST(DashboardState, KeepsTheLastDecisionsAndServesThoseAfterSince) {
  DashboardState state(Options(/*history=*/4));
  Decide(state, 6, DashboardClock::now());
  const nlohmann::json all = state.State(DashboardClock::now());
  ASSERT_EQ(all["history"].size(), 4u);
  EXPECT_EQ(all["history"][0]["k"], 3);
  EXPECT_EQ(all["history"][0]["action"], "sync");
  EXPECT_EQ(all["history"][3]["k"], 6);
  EXPECT_EQ(all["history"][3]["action"], "accept");
  EXPECT_EQ(all["history"][3]["staleness"], 0);
  EXPECT_EQ(all["history"][2]["action"], "reject");
  EXPECT_EQ(all["thresholds"]["tau_scale"], 0.15);
  EXPECT_EQ(all["gate"]["actions"]["hold"], 2);
  const nlohmann::json since = state.State(DashboardClock::now(), 5);
  ASSERT_EQ(since["history"].size(), 1u);
  EXPECT_EQ(since["history"][0]["k"], 6);
  // An update sent again (a restarted trainer) adds nothing.
  training::GateDecision again;
  again.update = 6;
  state.OnDecision(again, DashboardClock::now());
  EXPECT_EQ(state.State(DashboardClock::now(), 5)["history"].size(), 1u);
}

TEST(DashboardState, MapFamiliesHaveSamplesOnceASummaryArrived) {
  DashboardState state(Options());
  ASSERT_OK_AND_ASSIGN(std::string m, state.Metrics(DashboardClock::now()));
  EXPECT_THAT(m, HasSubstr("# TYPE colon3r_map_points gauge\n"));
  EXPECT_THAT(m, Not(HasSubstr("\ncolon3r_map_points ")));
  EXPECT_TRUE(state.State(DashboardClock::now())["map"].is_null());
  transport::MapSummaryMsg map;
  map.points = 1234;
  map.windows = 5;
  map.extent_min = {-2, -1, 0};
  map.extent_max = {2, 1, 50};
  map.latency_ms = 250;
  state.OnMapSummary(map, DashboardClock::now());
  ASSERT_OK_AND_ASSIGN(m, state.Metrics(DashboardClock::now()));
  EXPECT_THAT(m, HasSubstr("colon3r_map_points 1234\n"));
  EXPECT_THAT(m, HasSubstr("colon3r_map_extent_meters{axis=\"z\",bound=\"max\"} 0.5\n"));
  EXPECT_THAT(m, HasSubstr("colon3r_map_latency_seconds 0.25\n"));
  EXPECT_EQ(state.State(DashboardClock::now())["map"]["points"], 1234);
}

}  // namespace
}  // namespace colon3r::service
