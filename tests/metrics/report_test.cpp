#include "colon3r/metrics/report.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <limits>
#include <nlohmann/json.hpp>

#include "colon3r/testing/status_matchers.hpp"

namespace colon3r::metrics {
namespace {

using ::colon3r::testing::StatusIs;
using ::testing::ElementsAre;
using ::testing::HasSubstr;

MetricValues GtValues(double base) {
  MetricValues v;
  v.abs_rel = base;
  v.delta1 = 1 - base;
  v.pointmap_l2 = 2 * base;
  v.pointmap_p95 = 3 * base;
  v.rpe_rot_deg = 10 * base;
  v.rpe_trans = 0.5 * base;
  return v;
}

// Three windows of "O1" (abs_rel 0.1, 0.2, 0.6) and one of "O2" (0.4).
MetricsTable MakeTable() {
  MetricsTable table;
  EXPECT_OK(table.Add({"0", "O1", GtValues(0.1)}));
  EXPECT_OK(table.Add({"1", "O1", GtValues(0.2)}));
  EXPECT_OK(table.Add({"0", "O2", GtValues(0.4)}));
  EXPECT_OK(table.Add({"2", "O1", GtValues(0.6)}));
  return table;
}

TEST(MetricsTable, AveragesEveryMetricOverWindowsWithEqualWeight) {
  const MetricsTable table = MakeTable();
  EXPECT_EQ(table.size(), 4);
  ASSERT_OK_AND_ASSIGN(MetricValues mean, table.Average());
  // (0.1 + 0.2 + 0.4 + 0.6) / 4 = 0.325 (not the mean of sequence means, (0.3 + 0.4) / 2).
  EXPECT_NEAR(*mean.abs_rel, 0.325, 1e-15);
  EXPECT_NEAR(*mean.delta1, 0.675, 1e-15);
  EXPECT_NEAR(*mean.pointmap_l2, 0.65, 1e-15);
  EXPECT_NEAR(*mean.pointmap_p95, 0.975, 1e-15);
  EXPECT_NEAR(*mean.rpe_rot_deg, 3.25, 1e-14);
  EXPECT_NEAR(*mean.rpe_trans, 0.1625, 1e-15);
  EXPECT_FALSE(mean.cv.has_value());
}

TEST(MetricsTable, GivesPerSequenceRowsInOrderOfFirstAppearance) {
  const std::vector<SequenceRow> rows = MakeTable().PerSequence();
  ASSERT_EQ(rows.size(), 2u);
  EXPECT_EQ(rows[0].sequence, "O1");
  EXPECT_EQ(rows[0].windows, 3);
  EXPECT_NEAR(*rows[0].mean.abs_rel, 0.3, 1e-15);  // (0.1 + 0.2 + 0.6) / 3
  EXPECT_NEAR(*rows[0].mean.rpe_rot_deg, 3.0, 1e-14);
  EXPECT_EQ(rows[1].sequence, "O2");
  EXPECT_EQ(rows[1].windows, 1);
  EXPECT_NEAR(*rows[1].mean.abs_rel, 0.4, 1e-15);
}

TEST(MetricsTable, JsonHasTheMeansTheWindowCountAndPerSequenceRows) {
  const auto json = nlohmann::json::parse(MakeTable().ToJson());
  EXPECT_NEAR(json.at("abs_rel").get<double>(), 0.325, 1e-15);
  EXPECT_NEAR(json.at("delta1").get<double>(), 0.675, 1e-15);
  EXPECT_NEAR(json.at("pointmap_l2").get<double>(), 0.65, 1e-15);
  EXPECT_NEAR(json.at("pointmap_p95").get<double>(), 0.975, 1e-15);
  EXPECT_NEAR(json.at("rpe_rot_deg").get<double>(), 3.25, 1e-14);
  EXPECT_NEAR(json.at("rpe_trans").get<double>(), 0.1625, 1e-15);
  EXPECT_FALSE(json.contains("cv"));  // not computed
  EXPECT_EQ(json.at("windows").get<int>(), 4);
  ASSERT_EQ(json.at("sequences").size(), 2u);
  EXPECT_EQ(json["sequences"][0].at("sequence"), "O1");
  EXPECT_EQ(json["sequences"][0].at("windows").get<int>(), 3);
  EXPECT_NEAR(json["sequences"][0].at("abs_rel").get<double>(), 0.3, 1e-15);
  EXPECT_EQ(json["sequences"][1].at("sequence"), "O2");
  ASSERT_EQ(json.at("per_window").size(), 4u);
  EXPECT_EQ(json["per_window"][2].at("window"), "0");
  EXPECT_EQ(json["per_window"][2].at("sequence"), "O2");
  EXPECT_DOUBLE_EQ(json["per_window"][2].at("abs_rel").get<double>(), 0.4);
}

TEST(MetricsTable, CvAppearsOnlyWhenComputed) {
  MetricsTable table;
  MetricValues a = GtValues(0.1), b = GtValues(0.3);
  a.cv = 0.25;
  b.cv = 0.75;
  ASSERT_OK(table.Add({"a", "s", a}));
  ASSERT_OK(table.Add({"b", "s", b}));
  const auto json = nlohmann::json::parse(table.ToJson());
  EXPECT_NEAR(json.at("cv").get<double>(), 0.5, 1e-15);

  MetricsTable in_vivo;  // no ground truth: cv only
  MetricValues c;
  c.cv = 1.5;
  ASSERT_OK(in_vivo.Add({"w0", "invivo_01", c}));
  const auto vivo = nlohmann::json::parse(in_vivo.ToJson());
  EXPECT_DOUBLE_EQ(vivo.at("cv").get<double>(), 1.5);
  EXPECT_FALSE(vivo.contains("abs_rel"));
}

TEST(MetricsTable, MarkdownHasOneRowPerSequenceAndAnAllRow) {
  const std::string md = MakeTable().ToMarkdown(4);
  EXPECT_THAT(md, HasSubstr("| sequence | windows | AbsRel | delta_1 | L2 | p95 | RPE-rot (deg) | "
                            "RPE-trans |\n|---|---|---|---|---|---|---|---|\n"));
  EXPECT_THAT(md, HasSubstr("| O1 | 3 | 0.3000 | 0.7000 | 0.6000 | 0.9000 | 3.0000 | 0.1500 |\n"));
  EXPECT_THAT(md, HasSubstr("| O2 | 1 | 0.4000 | 0.6000 | 0.8000 | 1.2000 | 4.0000 | 0.2000 |\n"));
  EXPECT_THAT(md, HasSubstr("| all | 4 | 0.3250 | 0.6750 | 0.6500 | 0.9750 | 3.2500 | 0.1625 |\n"));
  EXPECT_THAT(md, ::testing::Not(HasSubstr("CV")));
}

TEST(MetricsTable, RejectsDuplicateEmptyAndInconsistentRows) {
  MetricsTable table = MakeTable();
  EXPECT_THAT(table.Add({"1", "O1", GtValues(0.3)}),
              StatusIs(StatusCode::kInvalidArgument,
                       HasSubstr("window '1' of sequence 'O1' was already added")));
  EXPECT_OK(table.Add({"1", "O3", GtValues(0.3)}));  // same id, other sequence
  EXPECT_THAT(table.Add({"", "O1", GtValues(0.3)}),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("empty window_id")));
  EXPECT_THAT(table.Add({"9", "O1", MetricValues{}}),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("has no metric")));
  MetricValues with_cv = GtValues(0.3);
  with_cv.cv = 1;
  EXPECT_THAT(table.Add({"9", "O1", with_cv}),
              StatusIs(StatusCode::kInvalidArgument,
                       HasSubstr("has metrics {abs_rel,delta1,pointmap_l2,pointmap_p95,"
                                 "rpe_rot_deg,rpe_trans,cv}, expected {abs_rel,delta1,pointmap_l2,"
                                 "pointmap_p95,rpe_rot_deg,rpe_trans}")));
  EXPECT_EQ(table.size(), 5);
}

TEST(MetricsTable, EmptyTableHasNoAverage) {
  MetricsTable table;
  EXPECT_THAT(table.Average().status(),
              StatusIs(StatusCode::kFailedPrecondition, HasSubstr("no window")));
  const auto json = nlohmann::json::parse(table.ToJson());
  EXPECT_EQ(json.at("windows").get<int>(), 0);
  EXPECT_TRUE(json.at("sequences").empty());
}

TEST(MetricValues, JsonHasExactlyThePresentKeysAtFullPrecision) {
  DepthMetrics depth{0.1 + 1e-16 * 3, 2.0 / 3.0, 10};
  PointmapMetrics pointmap{1.0 / 7.0, 0.123456789012345678, 1, 1, 10};
  PoseMetrics pose{std::acos(-1.0), 1e-300, 2};
  const MetricValues values = MetricValues::FromGroundTruth(depth, pointmap, pose);
  const auto json = nlohmann::json::parse(ToJson(values));
  std::vector<std::string> keys;
  for (const auto& item : json.items()) keys.push_back(item.key());
  EXPECT_THAT(keys, ElementsAre("abs_rel", "delta1", "pointmap_l2", "pointmap_p95", "rpe_rot_deg",
                                "rpe_trans"));
  // Bit-exact round trip.
  EXPECT_EQ(json["abs_rel"].get<double>(), depth.abs_rel);
  EXPECT_EQ(json["delta1"].get<double>(), 2.0 / 3.0);
  EXPECT_EQ(json["pointmap_l2"].get<double>(), 1.0 / 7.0);
  EXPECT_EQ(json["pointmap_p95"].get<double>(), pointmap.l2_p95);
  EXPECT_EQ(json["rpe_rot_deg"].get<double>(), std::acos(-1.0));
  EXPECT_EQ(json["rpe_trans"].get<double>(), 1e-300);
}

TEST(MetricValues, NonFiniteValuesAreNullInJsonAndNanInMarkdown) {
  MetricValues v;
  v.abs_rel = std::numeric_limits<double>::quiet_NaN();
  v.delta1 = 0.5;
  EXPECT_EQ(ToJson(v), R"({"abs_rel":null,"delta1":0.5})");
  EXPECT_EQ(ToMarkdown(v, 2), "| AbsRel | delta_1 |\n|---|---|\n| nan | 0.50 |\n");
}

}  // namespace
}  // namespace colon3r::metrics
