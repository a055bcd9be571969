// The JSON records services take from other processes (update requests, run manifests) and from
// their own files after a restart (gate log lines, the gate metadata of state files): what their
// writers write reads back exactly, and what a hostile or damaged peer sends is an error naming
// the topic or file and the field, never an exception (tests/fuzz/service_inputs_fuzz.cpp and
// state_file_fuzz.cpp mutate the same readers).
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>

#include "colon3r/adaptation/checkpointer.hpp"
#include "colon3r/service/runtime.hpp"
#include "colon3r/service/wire.hpp"
#include "colon3r/testing/status_matchers.hpp"

namespace colon3r::service {
namespace {

using ::colon3r::testing::StatusIs;
using ::testing::AllOf;
using ::testing::HasSubstr;

TEST(UpdateRequest, RoundTripsAndRefusesAttributesOfAnotherType) {
  ControlState s;
  s.update = 41;
  s.attempt = 2;
  s.teacher_version = 17;
  s.incarnation = 987654321012;
  s.prefetch = 3;
  const transport::ControlMsg m = ToUpdateRequest("run-a", s);
  EXPECT_EQ(m.command, "update");
  const Result<ControlState> back = FromUpdateRequest(m);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->update, 41);
  EXPECT_EQ(back->attempt, 2);
  EXPECT_EQ(back->teacher_version, 17);
  EXPECT_EQ(back->incarnation, 987654321012);
  EXPECT_EQ(back->prefetch, 3);

  transport::ControlMsg bad = m;
  bad.attrs_json = R"({"attempt": "2"})";  // nlohmann's value() threw type_error here
  EXPECT_THAT(FromUpdateRequest(bad).status(),
              StatusIs(StatusCode::kInvalidArgument,
                       AllOf(HasSubstr("topic colon3r/Control field attrs_json"),
                             HasSubstr("field 'attempt'"))));
  bad.attrs_json = R"({"prefetch": 1e300})";  // was a float-to-int64 cast out of range
  EXPECT_THAT(FromUpdateRequest(bad).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("field 'prefetch'")));
  bad.attrs_json = "{}";  // every attribute may be left out
  EXPECT_EQ(FromUpdateRequest(bad)->attempt, 0);
  bad.command = "stop";
  EXPECT_THAT(FromUpdateRequest(bad).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("field command: \"stop\"")));
}

TEST(RunManifest, RoundTripsAndNamesAMissingField) {
  const Result<RunManifest> back = FromRunManifestMsg(ToRunManifestMsg("run-a", {12, 4, 8, 84, 112}));
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->source_windows, 12);
  EXPECT_EQ(back->target_windows, 4);
  EXPECT_EQ(back->frames, 8);
  EXPECT_EQ(back->height, 84);
  EXPECT_EQ(back->width, 112);
  transport::ControlMsg m;
  m.attrs_json = R"({"source_windows": 12, "target_windows": 4, "height": 84, "width": 112})";
  EXPECT_THAT(FromRunManifestMsg(m).status(),
              StatusIs(StatusCode::kInvalidArgument,
                       AllOf(HasSubstr("colon3r/RunManifest"), HasSubstr("'frames' is missing"))));
}

TEST(GateDecisionLine, RoundTripsBitForBitAndRefusesAnActionThatIsNone) {
  training::GateDecision d;
  d.update = 9;
  d.action = training::GateAction::kReject;
  d.q = false;
  d.s_k = std::nan("0x7");  // a NaN payload survives through the bits
  d.delta_scale = 0.1 + 0.2;
  d.teacher_version = 4;
  d.accepted = 3;
  d.rejected = 2;
  d.sup_ok = false;
  d.scale_ok = true;
  const nlohmann::json line = GateDecisionLine(d);
  const Result<training::GateDecision> back =
      ParseGateDecisionLine(JsonFields(line, "gate.jsonl:1", StatusCode::kDataLoss));
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(DoubleBits(back->s_k), DoubleBits(d.s_k));
  EXPECT_EQ(DoubleBits(back->delta_scale), DoubleBits(d.delta_scale));
  EXPECT_EQ(back->action, d.action);
  EXPECT_EQ(back->update, 9);
  EXPECT_EQ(back->rejected, 2);
  EXPECT_FALSE(back->sup_ok);

  nlohmann::json bad = line;
  bad["action_code"] = 7;  // was cast to GateAction unchecked
  EXPECT_THAT(ParseGateDecisionLine(JsonFields(bad, "gate.jsonl:1", StatusCode::kDataLoss)).status(),
              StatusIs(StatusCode::kDataLoss,
                       AllOf(HasSubstr("gate.jsonl:1"), HasSubstr("'action_code' = 7"))));
  bad = line;
  bad["q"] = "yes";
  EXPECT_THAT(ParseGateDecisionLine(JsonFields(bad, "gate.jsonl:1", StatusCode::kDataLoss)).status(),
              StatusIs(StatusCode::kDataLoss, HasSubstr("field 'q'")));
}

TEST(GateMetadata, RoundTripsAndRefusesCountersOfAnotherTypeOrSign) {
  adaptation::StateFile state;
  state.metadata["gate"] = adaptation::GateMetadataJson({{12, 3, 2, 0}, 11});
  const Result<adaptation::GateMetadata> back = adaptation::ParseGateMetadata(state, "s.safetensors");
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->gate.last_update, 12);
  EXPECT_EQ(back->gate.teacher_version, 3);
  EXPECT_EQ(back->gate.accepted, 2);
  EXPECT_EQ(back->gate.rejected, 0);
  EXPECT_EQ(back->teacher_weights_update, 11);

  state.metadata["gate"] =
      R"({"last_update": 12, "teacher_version": 3, "accepted": "2", "rejected": 0})";
  EXPECT_THAT(adaptation::ParseGateMetadata(state, "s.safetensors").status(),
              StatusIs(StatusCode::kDataLoss,
                       AllOf(HasSubstr("s.safetensors: metadata 'gate'"), HasSubstr("'accepted'"))));
  state.metadata["gate"] =
      R"({"last_update": 12, "teacher_version": -3, "accepted": 2, "rejected": 0})";
  EXPECT_THAT(adaptation::ParseGateMetadata(state, "s.safetensors").status(),
              StatusIs(StatusCode::kDataLoss, HasSubstr("'teacher_version' = -3: expected >= 0")));
  state.metadata.erase("gate");
  EXPECT_THAT(adaptation::ParseGateMetadata(state, "s.safetensors").status(),
              StatusIs(StatusCode::kDataLoss, HasSubstr("no 'gate' metadata")));
}

}  // namespace
}  // namespace colon3r::service
