// The Prometheus text format 0.0.4 of /metrics (services/common prometheus.hpp): line order,
// escaping, value formatting and the naming rules `promtool check metrics` lints.
#include "colon3r/service/prometheus.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "colon3r/testing/status_matchers.hpp"

namespace colon3r::service {
namespace {

using ::colon3r::testing::StatusIs;
using ::testing::HasSubstr;

TEST(PrometheusText, WritesHelpThenTypeThenSamplesPerFamilyInOrder) {
  const std::vector<MetricFamily> families = {
      {"colon3r_gate_actions_total",
       MetricType::kCounter,
       "Gate decisions by action.",
       {{{{"action", "hold"}}, 3}, {{{"action", "accept"}}, 5}}},
      {"colon3r_gate_mean_reliability", MetricType::kGauge, "S_k of the latest update.", {{{}, 0.25}}},
      {"colon3r_map_points", MetricType::kGauge, "Points in the map.", {}}};
  ASSERT_OK_AND_ASSIGN(const std::string text, RenderPrometheusText(families));
  EXPECT_EQ(text,
            "# HELP colon3r_gate_actions_total Gate decisions by action.\n"
            "# TYPE colon3r_gate_actions_total counter\n"
            "colon3r_gate_actions_total{action=\"hold\"} 3\n"
            "colon3r_gate_actions_total{action=\"accept\"} 5\n"
            "# HELP colon3r_gate_mean_reliability S_k of the latest update.\n"
            "# TYPE colon3r_gate_mean_reliability gauge\n"
            "colon3r_gate_mean_reliability 0.25\n"
            "# HELP colon3r_map_points Points in the map.\n"
            "# TYPE colon3r_map_points gauge\n");
}

TEST(PrometheusText, EscapesLabelValuesAndHelpText) {
  EXPECT_EQ(EscapeLabelValue("a\"b\\c\nd"), "a\\\"b\\\\c\\nd");
  EXPECT_EQ(EscapeLabelValue("colon3r/GateStats"), "colon3r/GateStats");
  const std::vector<MetricFamily> families = {
      {"colon3r_service_up",
       MetricType::kGauge,
       "Line one\nline \\two",
       {{{{"service", "te\"acher\n"}, {"host", "a\\b"}}, 1}}}};
  ASSERT_OK_AND_ASSIGN(const std::string text, RenderPrometheusText(families));
  EXPECT_THAT(text, HasSubstr("# HELP colon3r_service_up Line one\\nline \\\\two\n"));
  EXPECT_THAT(text, HasSubstr("colon3r_service_up{service=\"te\\\"acher\\n\",host=\"a\\\\b\"} 1\n"));
}

TEST(PrometheusText, FormatsIntegersExactlyAndSpecialValuesByName) {
  EXPECT_EQ(FormatMetricValue(0), "0");
  EXPECT_EQ(FormatMetricValue(-3), "-3");
  EXPECT_EQ(FormatMetricValue(6000), "6000");
  EXPECT_EQ(FormatMetricValue(9007199254740991.0), "9007199254740991");
  EXPECT_EQ(FormatMetricValue(0.1), "0.10000000000000001");  // 17 digits: round-trips
  EXPECT_EQ(std::stod(FormatMetricValue(0.1)), 0.1);
  EXPECT_EQ(FormatMetricValue(std::nan("")), "NaN");
  EXPECT_EQ(FormatMetricValue(std::numeric_limits<double>::infinity()), "+Inf");
  EXPECT_EQ(FormatMetricValue(-std::numeric_limits<double>::infinity()), "-Inf");
}

TEST(PrometheusText, RefusesNamesPromtoolWouldReject) {
  auto render = [](MetricFamily f) { return RenderPrometheusText({std::move(f)}).status(); };
  EXPECT_THAT(render({"colon3r_updates", MetricType::kCounter, "h", {}}),
              StatusIs(StatusCode::kInvalidArgument,
                       HasSubstr("metric colon3r_updates: a counter's name must end in _total")));
  EXPECT_THAT(render({"colon3r_up_total", MetricType::kGauge, "h", {}}),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("only counters end in _total")));
  EXPECT_THAT(render({"colon3rGateSk", MetricType::kGauge, "h", {}}),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("expected a snake_case name")));
  EXPECT_THAT(render({"colon3r:gate", MetricType::kGauge, "h", {}}),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("'colon3r:gate'")));
  EXPECT_THAT(render({"9lives", MetricType::kGauge, "h", {}}),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("snake_case")));
  EXPECT_THAT(render({"colon3r_x", MetricType::kGauge, "", {}}),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("help text is empty")));
  EXPECT_THAT(render({"colon3r_x", MetricType::kGauge, "h", {{{{"__name", "v"}}, 1}}}),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("label name '__name'")));
  EXPECT_THAT(render({"colon3r_x", MetricType::kGauge, "h", {{{{"le", "1"}}, 1}}}),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("label name 'le'")));
  EXPECT_THAT(render({"colon3r_x", MetricType::kGauge, "h", {{{{"Service", "v"}}, 1}}}),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("label name 'Service'")));
}

TEST(PrometheusText, RefusesDuplicatesAndNegativeCounters) {
  const MetricFamily up{"colon3r_up", MetricType::kGauge, "h", {{{}, 1}}};
  EXPECT_THAT(RenderPrometheusText({up, up}).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("colon3r_up: declared twice")));
  EXPECT_THAT(RenderPrometheusText({{"colon3r_up", MetricType::kGauge, "h",
                                     {{{{"service", "a"}}, 1}, {{{"service", "a"}}, 0}}}})
                  .status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("two samples with the same labels")));
  EXPECT_THAT(RenderPrometheusText(
                  {{"colon3r_up", MetricType::kGauge, "h", {{{{"a", "1"}, {"a", "2"}}, 1}}}})
                  .status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("label 'a' given twice")));
  EXPECT_THAT(
      RenderPrometheusText({{"colon3r_n_total", MetricType::kCounter, "h", {{{}, -1}}}}).status(),
      StatusIs(StatusCode::kInvalidArgument, HasSubstr("a counter must be >= 0, got -1")));
  EXPECT_THAT(RenderPrometheusText({{"colon3r_n_total", MetricType::kCounter, "h",
                                     {{{}, std::nan("")}}}})
                  .status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("got NaN")));
}

}  // namespace
}  // namespace colon3r::service
