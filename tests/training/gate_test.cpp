#include "colon3r/training/gate.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <vector>

#include "colon3r/idl/colon3r_config.pb.h"
#include "colon3r/testing/status_matchers.hpp"

namespace colon3r::training {
namespace {

using ::colon3r::testing::IsOk;
using ::colon3r::testing::StatusIs;
using ::testing::HasSubstr;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

GateOptions SmallHold(int64_t hold) {
  GateOptions options;
  options.hold_updates = hold;
  return options;  // tau_sup 0.05, tau_scale 0.15
}

// Runs updates 1..hold (all hold/sync) so that the next update is gated.
TeacherGate PastHold(int64_t hold) {
  TeacherGate gate(SmallHold(hold));
  for (int64_t k = 1; k <= hold; ++k) (void)gate.Decide(k, 1.0, 0.0);
  return gate;
}

TEST(GateOptions, DefaultsAreMethodValuesAndMatchTheConfigSchema) {
  const GateOptions defaults;
  EXPECT_EQ(defaults.hold_updates, 500);
  EXPECT_EQ(defaults.tau_sup, 0.05);
  EXPECT_EQ(defaults.tau_scale, 0.15);
  EXPECT_EQ(defaults.ema_momentum, 0.996);
  EXPECT_TRUE(defaults.apply_gate);
  const GateOptions from_config = GateOptions::FromConfig(config::GateConfig());
  EXPECT_EQ(from_config.hold_updates, defaults.hold_updates);
  EXPECT_EQ(from_config.tau_sup, defaults.tau_sup);
  EXPECT_EQ(from_config.tau_scale, defaults.tau_scale);
  EXPECT_EQ(from_config.ema_momentum, defaults.ema_momentum);
  EXPECT_THAT(defaults.Validate(), IsOk());
}

TEST(GateOptions, FromConfigCopiesEveryField) {
  config::GateConfig c;
  c.set_hold_updates(7);
  c.set_tau_sup(0.2);
  c.set_tau_scale(0.3);
  c.set_ema_momentum(0.9);
  const GateOptions o = GateOptions::FromConfig(c);
  EXPECT_EQ(o.hold_updates, 7);
  EXPECT_EQ(o.tau_sup, 0.2);
  EXPECT_EQ(o.tau_scale, 0.3);
  EXPECT_EQ(o.ema_momentum, 0.9);
}

TEST(GateOptions, ValidateNamesTheViolatedField) {
  GateOptions o;
  o.hold_updates = -1;
  EXPECT_THAT(o.Validate(), StatusIs(StatusCode::kInvalidArgument,
                                     HasSubstr("gate.hold_updates: expected >= 0, got -1")));
  o = GateOptions();
  o.tau_sup = 1.5;
  EXPECT_THAT(o.Validate(), StatusIs(StatusCode::kInvalidArgument, HasSubstr("gate.tau_sup")));
  o = GateOptions();
  o.tau_scale = -0.1;
  EXPECT_THAT(o.Validate(), StatusIs(StatusCode::kInvalidArgument, HasSubstr("gate.tau_scale")));
  o = GateOptions();
  o.ema_momentum = kNaN;
  EXPECT_THAT(o.Validate(), StatusIs(StatusCode::kInvalidArgument, HasSubstr("gate.ema_momentum")));
}

TEST(GateAction, Names) {
  EXPECT_STREQ(GateActionName(GateAction::kHold), "hold");
  EXPECT_STREQ(GateActionName(GateAction::kSync), "sync");
  EXPECT_STREQ(GateActionName(GateAction::kAccept), "accept");
  EXPECT_STREQ(GateActionName(GateAction::kReject), "reject");
}

TEST(TeacherGate, HoldsBeforeKhRegardlessOfStatistics) {
  TeacherGate gate(SmallHold(5));
  const std::vector<std::pair<double, double>> stats = {
      {1.0, 0.0}, {0.0, 10.0}, {kNaN, kNaN}, {0.05, 0.15}};
  for (int64_t k = 1; k <= 4; ++k) {
    const auto [s, d] = stats[static_cast<size_t>(k - 1)];
    const GateDecision decision = gate.Decide(k, s, d);
    EXPECT_EQ(decision.action, GateAction::kHold) << k;
    EXPECT_FALSE(decision.q) << k;
    EXPECT_EQ(decision.teacher_version, 0) << k;
    EXPECT_EQ(decision.accepted, 0);
    EXPECT_EQ(decision.rejected, 0);
    EXPECT_EQ(decision.update, k);
  }
  EXPECT_EQ(gate.teacher_version(), 0);
}

TEST(TeacherGate, SyncsExactlyAtKhEvenWithFailingStatistics) {
  TeacherGate gate(SmallHold(3));
  EXPECT_EQ(gate.Decide(1, 1.0, 0.0).action, GateAction::kHold);
  EXPECT_EQ(gate.Decide(2, 1.0, 0.0).action, GateAction::kHold);
  const GateDecision sync = gate.Decide(3, 0.0, 5.0);
  EXPECT_EQ(sync.action, GateAction::kSync);
  EXPECT_FALSE(sync.q);
  EXPECT_EQ(sync.teacher_version, 1);
  EXPECT_EQ(sync.accepted, 0);
  EXPECT_EQ(sync.rejected, 0);
  EXPECT_EQ(gate.Decide(4, 1.0, 0.0).action, GateAction::kAccept);
}

TEST(TeacherGate, AcceptsWhenBothStatisticsEqualTheirThresholds) {
  TeacherGate gate = PastHold(2);
  const GateDecision d = gate.Decide(3, 0.05, 0.15);
  EXPECT_EQ(d.action, GateAction::kAccept);
  EXPECT_TRUE(d.q);
  EXPECT_TRUE(d.sup_ok);
  EXPECT_TRUE(d.scale_ok);
  EXPECT_EQ(d.s_k, 0.05);
  EXPECT_EQ(d.delta_scale, 0.15);
  EXPECT_EQ(d.teacher_version, 2);
  EXPECT_EQ(d.accepted, 1);
  EXPECT_EQ(d.rejected, 0);
}

TEST(TeacherGate, RejectsWhenSupportIsJustBelowTauSup) {
  TeacherGate gate = PastHold(2);
  const GateDecision d = gate.Decide(3, std::nextafter(0.05, 0.0), 0.0);
  EXPECT_EQ(d.action, GateAction::kReject);
  EXPECT_FALSE(d.q);
  EXPECT_FALSE(d.sup_ok);
  EXPECT_TRUE(d.scale_ok);
  EXPECT_EQ(d.teacher_version, 1);
  EXPECT_EQ(d.accepted, 0);
  EXPECT_EQ(d.rejected, 1);
}

TEST(TeacherGate, RejectsUpdateWhenScaleDriftExceedsTau) {
  TeacherGate gate = PastHold(2);
  const GateDecision d = gate.Decide(3, 1.0, std::nextafter(0.15, 1.0));
  EXPECT_EQ(d.action, GateAction::kReject);
  EXPECT_TRUE(d.sup_ok);
  EXPECT_FALSE(d.scale_ok);
  EXPECT_EQ(d.teacher_version, 1);
}

TEST(TeacherGate, RejectsNaNStatistics) {
  TeacherGate gate = PastHold(1);
  GateDecision d = gate.Decide(2, kNaN, 0.0);
  EXPECT_EQ(d.action, GateAction::kReject);
  EXPECT_FALSE(d.sup_ok);
  d = gate.Decide(3, 1.0, kNaN);
  EXPECT_EQ(d.action, GateAction::kReject);
  EXPECT_FALSE(d.scale_ok);
  d = gate.Decide(4, std::numeric_limits<double>::infinity(), 0.0);
  EXPECT_EQ(d.action, GateAction::kAccept);  // S_k = +inf >= tau_sup (not NaN)
  EXPECT_EQ(gate.rejected(), 2);
  EXPECT_EQ(gate.accepted(), 1);
}

TEST(TeacherGate, VersionCountsSyncAndAcceptsOnly) {
  TeacherGate gate(SmallHold(2));
  // k:        1     2     3       4       5       6       7
  // expected: hold  sync  accept  reject  accept  reject  reject
  const std::vector<std::pair<double, double>> stats = {
      {0, 0}, {0, 0}, {0.5, 0.1}, {0.01, 0.1}, {0.9, 0.0}, {0.9, 0.2}, {kNaN, 0.0}};
  const std::vector<GateAction> actions = {
      GateAction::kHold,   GateAction::kSync,   GateAction::kAccept, GateAction::kReject,
      GateAction::kAccept, GateAction::kReject, GateAction::kReject};
  const std::vector<int64_t> versions = {0, 1, 2, 2, 3, 3, 3};
  for (size_t i = 0; i < stats.size(); ++i) {
    const GateDecision d =
        gate.Decide(static_cast<int64_t>(i) + 1, stats[i].first, stats[i].second);
    EXPECT_EQ(d.action, actions[i]) << "update " << i + 1;
    EXPECT_EQ(d.teacher_version, versions[i]) << "update " << i + 1;
  }
  EXPECT_EQ(gate.accepted(), 2);
  EXPECT_EQ(gate.rejected(), 3);
  EXPECT_EQ(gate.teacher_version(), 3);
  EXPECT_EQ(gate.last_update(), 7);
}

TEST(TeacherGate, ZeroHoldGatesFromTheFirstUpdateAndNeverSyncs) {
  TeacherGate gate(SmallHold(0));
  EXPECT_EQ(gate.Decide(1, 1.0, 0.0).action, GateAction::kAccept);
  EXPECT_EQ(gate.Decide(2, 0.0, 0.0).action, GateAction::kReject);
  EXPECT_EQ(gate.teacher_version(), 1);
  EXPECT_EQ(gate.accepted() + gate.rejected(), 2);
}

TEST(TeacherGate, HoldOfOneSyncsAfterTheFirstUpdate) {
  TeacherGate gate(SmallHold(1));
  EXPECT_EQ(gate.Decide(1, kNaN, kNaN).action, GateAction::kSync);
  EXPECT_EQ(gate.Decide(2, 1.0, 0.0).action, GateAction::kAccept);
  EXPECT_EQ(gate.teacher_version(), 2);
}

TEST(TeacherGate, UngatedAcceptsEveryUpdateAfterKh) {
  GateOptions options = SmallHold(1);
  options.apply_gate = false;
  TeacherGate gate(options);
  EXPECT_EQ(gate.Decide(1, 0.0, 9.0).action, GateAction::kSync);
  const GateDecision d = gate.Decide(2, kNaN, 9.0);
  EXPECT_EQ(d.action, GateAction::kAccept);
  EXPECT_TRUE(d.q);
  EXPECT_FALSE(d.sup_ok);
  EXPECT_FALSE(d.scale_ok);
}

TEST(TeacherGateDeathTest, RefusesOutOfOrderUpdates) {
  EXPECT_DEATH(
      {
        TeacherGate gate(SmallHold(2));
        (void)gate.Decide(0, 1.0, 0.0);
      },
      "expected update 1, got 0");
  EXPECT_DEATH(
      {
        TeacherGate gate(SmallHold(2));
        (void)gate.Decide(1, 1.0, 0.0);
        (void)gate.Decide(3, 1.0, 0.0);
      },
      "expected update 2, got 3");
  EXPECT_DEATH(
      {
        TeacherGate gate(SmallHold(2));
        (void)gate.Decide(1, 1.0, 0.0);
        (void)gate.Decide(1, 1.0, 0.0);
      },
      "expected update 2, got 1");
}

TEST(TeacherGateDeathTest, RefusesInvalidOptions) {
  EXPECT_DEATH({ TeacherGate gate(SmallHold(-3)); }, "gate.hold_updates");
}

TEST(TeacherGate, RestoredStateContinuesIdentically) {
  const std::vector<std::pair<double, double>> stats = {
      {0.5, 0.1}, {0.5, 0.1},   {0.5, 0.1},  {0.01, 0.1}, {0.9, 0.0},
      {0.9, 0.2}, {0.06, 0.14}, {kNaN, 0.0}, {0.5, 0.5},  {0.5, 0.01}};
  TeacherGate reference(SmallHold(3));
  std::vector<GateDecision> expected;
  for (size_t i = 0; i < stats.size(); ++i) {
    expected.push_back(
        reference.Decide(static_cast<int64_t>(i) + 1, stats[i].first, stats[i].second));
  }
  for (size_t cut : {size_t{0}, size_t{2}, size_t{3}, size_t{6}}) {
    TeacherGate first(SmallHold(3));
    for (size_t i = 0; i < cut; ++i) {
      (void)first.Decide(static_cast<int64_t>(i) + 1, stats[i].first, stats[i].second);
    }
    const GateState saved = first.State();
    TeacherGate resumed(SmallHold(3));
    ASSERT_THAT(resumed.Restore(saved), IsOk()) << "cut " << cut;
    EXPECT_EQ(resumed.last_update(), static_cast<int64_t>(cut));
    for (size_t i = cut; i < stats.size(); ++i) {
      const GateDecision d =
          resumed.Decide(static_cast<int64_t>(i) + 1, stats[i].first, stats[i].second);
      EXPECT_EQ(d.action, expected[i].action) << "cut " << cut << " update " << i + 1;
      EXPECT_EQ(d.teacher_version, expected[i].teacher_version);
      EXPECT_EQ(d.accepted, expected[i].accepted);
      EXPECT_EQ(d.rejected, expected[i].rejected);
    }
  }
}

TEST(TeacherGate, RestoreRefusesStatesTheScheduleCannotReach) {
  TeacherGate gate(SmallHold(3));
  // After 5 updates with K_h = 3: 2 decided, version = 1 + accepted.
  EXPECT_THAT(gate.Restore(GateState{5, 2, 1, 1}), IsOk());
  EXPECT_THAT(gate.Restore(GateState{5, 2, 1, 0}),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("accepted + rejected = 2")));
  EXPECT_THAT(gate.Restore(GateState{5, 1, 1, 1}),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("teacher_version = accepted + 1")));
  EXPECT_THAT(gate.Restore(GateState{2, 1, 0, 0}),  // no sync before K_h
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("teacher_version")));
  EXPECT_THAT(gate.Restore(GateState{-1, 0, 0, 0}),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr(">= 0")));
  // The refused restores left the accepted state in place.
  EXPECT_EQ(gate.last_update(), 5);
  EXPECT_EQ(gate.Decide(6, 1.0, 0.0).teacher_version, 3);
}

}  // namespace
}  // namespace colon3r::training
