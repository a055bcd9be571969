// The operators' dashboard of colon3r-gate (services/gate/dashboard.hpp) during a real short
// `colon3r launch`: the URL in <run>/dashboard.url, /metrics accepted by `promtool check metrics`
// (Debian `prometheus`) with the expected families, /api/state with history, the page loaded in
// headless Chromium (Debian `chromium`) with its charts fed (body data-updates) and a screenshot.
// The student is paused (SIGSTOP) while the page is checked, so the run cannot end under the
// browser; resumed, the run still equals the single process bit for bit. Missing tools fail the
// test naming their package: they are part of the CI image (tools/setup.sh).
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <signal.h>

#include <atomic>
#include <chrono>
#include <regex>
#include <string>
#include <thread>

#include "services_fixture.hpp"
// Last: httplib.h includes <resolv.h>, whose `_res` macro breaks Eigen's headers (via ATen).
#include <httplib.h>

namespace colon3r {
namespace {

using ::testing::HasSubstr;

// The path of the first of `names` on PATH, or "".
std::string Tool(const std::string& names) {
  const CommandResult r = RunCommand("for t in " + names + "; do command -v $t && break; done");
  return r.output.substr(0, r.output.find('\n'));
}

// Resumes a stopped process when the test leaves early.
struct ContinueOnExit {
  pid_t pid = 0;
  ~ContinueOnExit() {
    if (pid > 0) kill(pid, SIGCONT);
  }
};

class DashboardTest : public ServicesTest {
 protected:
  // Waits for the gate's dashboard.url and `min_updates` decisions in the update log.
  std::string WaitForDashboard(const std::atomic<bool>& finished, size_t min_updates) {
    const std::string url_file = run_dir_ + "/dashboard.url";
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(90);
    while (!finished && std::chrono::steady_clock::now() < deadline &&
           (!fs::exists(url_file) || Lines(run_dir_ + "/logs/colon3r.gate.jsonl") < min_updates)) {
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    std::string url = ReadFile(url_file);
    while (!url.empty() && (url.back() == '\n' || url.back() == '/')) url.pop_back();
    return url;
  }

  // Runs headless Chromium on `url` with `args`; its stdout.
  CommandResult Chromium(const std::string& chromium, const std::string& args,
                         const std::string& url) const {
    return RunCommand("timeout 60 " + chromium + " --headless=new --no-sandbox --disable-gpu " +
                      "--disable-dev-shm-usage --no-first-run --user-data-dir=" + run_dir_ +
                      "/chromium-profile --virtual-time-budget=4000 " + args + " '" + url + "'");
  }

  void CheckMetrics(httplib::Client& http, const std::string& promtool) {
    const auto res = http.Get("/metrics");
    ASSERT_TRUE(res) << "GET /metrics: " << httplib::to_string(res.error());
    ASSERT_EQ(res->status, 200);
    EXPECT_THAT(res->get_header_value("Content-Type"), HasSubstr("version=0.0.4"));
    const std::string file = run_dir_ + "/metrics.txt";
    std::ofstream(file) << res->body;
    const CommandResult lint = RunCommand(promtool + " check metrics < " + file, true);
    EXPECT_EQ(lint.exit_code, 0) << "promtool check metrics:\n" << lint.output << "\n" << res->body;
    for (const char* name :
         {"colon3r_gate_updates_total ", "colon3r_gate_actions_total{action=\"hold\"} ",
          "colon3r_gate_actions_total{action=\"sync\"} ", "colon3r_gate_accepted_total ",
          "colon3r_gate_rejected_total ", "colon3r_gate_mean_reliability ", "colon3r_gate_delta_scale ",
          "colon3r_gate_tau_sup 0.01", "colon3r_gate_tau_scale ", "colon3r_teacher_version ",
          "colon3r_teacher_staleness_updates ", "colon3r_service_up{service=\"student\"} 1",
          "colon3r_service_up{service=\"teacher\"} 1", "colon3r_service_update_rate{service=",
          "colon3r_gate_messages_received_total{topic=\"colon3r/GateStats\"} ",
          "colon3r_gate_message_rate{topic=\"colon3r/Heartbeat\"} ", "# TYPE colon3r_map_points gauge"}) {
      EXPECT_THAT(res->body, HasSubstr(name));
    }
  }

  void CheckState(httplib::Client& http) {
    const auto res = http.Get("/api/state");
    ASSERT_TRUE(res) << "GET /api/state: " << httplib::to_string(res.error());
    const auto s = nlohmann::json::parse(res->body, nullptr, false);
    ASSERT_TRUE(s.is_object()) << res->body;
    EXPECT_EQ(s["thresholds"]["tau_sup"], 0.01);
    EXPECT_EQ(s["thresholds"]["hold_updates"], 3);
    ASSERT_GE(s["history"].size(), 2u) << res->body;
    EXPECT_EQ(s["history"][0]["k"], 1);
    EXPECT_EQ(s["history"][0]["action"], "hold");
    EXPECT_TRUE(s["history"][0]["s_k"].is_number());
    EXPECT_EQ(s["services"].size(), 5u);
    EXPECT_TRUE(s.contains("map"));
    const auto since = http.Get("/api/state?since=1");
    ASSERT_TRUE(since);
    const auto later = nlohmann::json::parse(since->body, nullptr, false);
    ASSERT_TRUE(later.is_object());
    EXPECT_EQ(later["history"].size(), s["history"].size() - 1);
    // Read-only: no map yet, other methods refused.
    const auto map = http.Get("/map.png");
    ASSERT_TRUE(map);
    EXPECT_EQ(map->status, 404);
    const auto post = http.Post("/api/state", "x", "text/plain");
    ASSERT_TRUE(post);
    EXPECT_EQ(post->status, 405);
  }

  void CheckPage(const std::string& chromium, const std::string& url) {
    const CommandResult dom = Chromium(chromium, "--dump-dom", url + "/");
    std::smatch m;
    ASSERT_TRUE(std::regex_search(dom.output, m, std::regex("data-updates=\"([0-9]+)\"")))
        << "no body data-updates in the DOM Chromium dumped:\n" << dom.output.substr(0, 2000);
    EXPECT_GT(std::stoi(m[1]), 0) << "the charts got no data";
    EXPECT_THAT(dom.output, HasSubstr("data-error=\"\""));
    EXPECT_THAT(dom.output, HasSubstr("data-services=\"5\""));
    const std::string png = run_dir_ + "/dashboard.png";
    Chromium(chromium, "--hide-scrollbars --window-size=1280,900 --screenshot=" + png, url + "/");
    const std::string bytes = ReadFile(png);
    ASSERT_GT(bytes.size(), 8u) << "no screenshot at " << png;
    EXPECT_EQ(bytes.substr(0, 8), std::string("\x89PNG\r\n\x1a\n", 8));
    // Kept beside the fixture for a human look (the run directory is removed with the test).
    std::ofstream(root_ + "/dashboard.png", std::ios::binary) << bytes;
  }
};

TEST_F(DashboardTest, ServesPrometheusMetricsStateAndALivePageDuringARealRun) {
  const std::string promtool = Tool("promtool");
  const std::string chromium = Tool("chromium chromium-browser");
  ASSERT_FALSE(promtool.empty()) << "promtool not found: install the Debian package 'prometheus' "
                                    "(tools/setup.sh)";
  ASSERT_FALSE(chromium.empty()) << "chromium not found: install the Debian package 'chromium' "
                                    "(tools/setup.sh)";
  Prepare("dashboard", 11);  // the fixture sets dashboard { port: 0 }
  std::atomic<bool> finished{false};
  CommandResult r;
  std::thread launch([&] {
    r = RunCommand("COLON3R_LOG_LEVEL=info " + LaunchCommand(), true);  // the gate logs its URL
    finished = true;
  });
  JoinOnExit join_launch{launch};
  const std::string url = WaitForDashboard(finished, 2);
  ASSERT_THAT(url, ::testing::StartsWith("http://127.0.0.1:")) << "no dashboard.url; " << r.output;
  ContinueOnExit resume{static_cast<pid_t>(PidOf("student"))};
  ASSERT_GT(resume.pid, 0);
  ASSERT_EQ(kill(resume.pid, SIGSTOP), 0);  // holds the run at its current update

  httplib::Client http(url);
  http.set_connection_timeout(5);
  http.set_read_timeout(10);
  CheckMetrics(http, promtool);
  CheckState(http);
  CheckPage(chromium, url);

  ASSERT_EQ(kill(resume.pid, SIGCONT), 0);
  resume.pid = 0;
  launch.join();
  ASSERT_EQ(r.exit_code, 0) << r.output;
  ExpectSameAsSingleProcess();
  EXPECT_THAT(ReadFile(run_dir_ + "/logs/services/gate.log"), HasSubstr("dashboard: " + url));
}

}  // namespace
}  // namespace colon3r
