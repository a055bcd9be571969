// The small pieces of stage 2: stateless sampling, mode and camera enums, the versioned teacher
// state, the stable digest of fingerprints, the update log line and run.precision.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "colon3r/adaptation/checkpointer.hpp"
#include "colon3r/adaptation/mode.hpp"
#include "colon3r/adaptation/run.hpp"
#include "colon3r/adaptation/sampler.hpp"
#include "colon3r/adaptation/teacher.hpp"
#include "colon3r/adaptation/update_log.hpp"
#include "colon3r/idl/colon3r_config.pb.h"
#include "colon3r/tensor/torch_compat.hpp"
#include "colon3r/tensor/tensor_io.hpp"
#include "colon3r/testing/paths.hpp"
#include "colon3r/testing/status_matchers.hpp"

namespace colon3r::adaptation {
namespace {

using ::colon3r::testing::StatusIs;
using ::testing::HasSubstr;

TEST(WindowSampler, DrawsAPureFunctionOfSeedUpdateAndSlotWithinRange) {
  const WindowSampler a(7, 13, 5, 3), b(7, 13, 5, 3), c(8, 13, 5, 3);
  int differ = 0;
  for (int64_t k = 1; k <= 50; ++k) {
    EXPECT_EQ(a.SourceWindows(k), b.SourceWindows(k));
    EXPECT_EQ(a.Target(k), b.Target(k));
    for (int64_t v = 0; v < 3; ++v) {
      EXPECT_GE(a.Source(k, v), 0);
      EXPECT_LT(a.Source(k, v), 13);
    }
    EXPECT_LT(a.Target(k), 5);
    differ += a.Target(k) != c.Target(k);
  }
  EXPECT_GT(differ, 10) << "another seed draws other windows";
  // The stage-1 stream of update k, slot 0 is the stage-2 source slot 0 (one sampler for both).
  EXPECT_EQ(SampleIndex(7, SampleStream::kSource, 4, 0, 13), a.Source(4, 0));
}

TEST(AdaptationMode, ParsesEveryModeAndNamesTheFieldOtherwise) {
  for (const char* m : {"source_only", "ema", "gated_ema", "sequence", "pair", "colon3r"}) {
    ASSERT_OK_AND_ASSIGN(const AdaptationMode mode, ParseAdaptationMode(m));
    EXPECT_STREQ(AdaptationModeName(mode), m);
  }
  ASSERT_OK_AND_ASSIGN(const AdaptationMode pixel, ParseAdaptationMode("pixel"));
  EXPECT_EQ(pixel, AdaptationMode::kColon3r);
  EXPECT_FALSE(TraitsOf(AdaptationMode::kSourceOnly).target);
  EXPECT_FALSE(TraitsOf(AdaptationMode::kEma).gate);
  EXPECT_TRUE(TraitsOf(AdaptationMode::kPair).w_pair && !TraitsOf(AdaptationMode::kPair).w_pix);
  EXPECT_THAT(ParseAdaptationMode("fancy").status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("adaptation.mode")));
  EXPECT_THAT(ParseTargetCamera("fisheye").status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("adaptation.target_camera")));
}

TEST(TeacherState, AppliesDecisionsInOrderAndVersionsTheWeights) {
  const at::Tensor t = at::zeros({3});
  const at::Tensor s = at::ones({3});
  TeacherState teacher({{"w", t}}, 0.5);
  training::GateDecision d;
  d.update = 2;
  EXPECT_THAT(teacher.Apply(d, {{"w", s}}),
              StatusIs(StatusCode::kFailedPrecondition, HasSubstr("expected update 1")));
  d.update = 1;
  d.action = training::GateAction::kSync;
  d.teacher_version = 1;
  ASSERT_OK(teacher.Apply(d, {{"w", s}}));
  EXPECT_TRUE(at::equal(t, s));
  EXPECT_EQ(teacher.version(), 1);
  EXPECT_EQ(teacher.weights_update(), 1);
  d.update = 2;
  d.action = training::GateAction::kReject;
  ASSERT_OK(teacher.Apply(d, {{"w", s * 3}}));
  EXPECT_TRUE(at::equal(t, s)) << "a rejected update leaves the teacher";
  EXPECT_EQ(teacher.weights_update(), 1);
  d.update = 3;
  d.action = training::GateAction::kAccept;
  d.teacher_version = 3;  // should be 2
  EXPECT_THAT(teacher.Apply(d, {{"w", s * 3}}),
              StatusIs(StatusCode::kFailedPrecondition, HasSubstr("expected 2")));
  d.teacher_version = 2;
  ASSERT_OK(teacher.Apply(d, {{"w", s * 3}}));
  EXPECT_TRUE(at::allclose(t, s * 2)) << "0.5 * 1 + 0.5 * 3 (Eq. 5)";
  EXPECT_EQ(teacher.weights_update(), 3);
}

TEST(StableDigest, IsFnv1a64) {
  EXPECT_EQ(StableDigest(""), "cbf29ce484222325");
  EXPECT_EQ(StableDigest("a"), "af63dc4c8601ec8c");
  config::Colon3rConfig a, b;
  a.mutable_run()->set_dir("x");
  b.mutable_run()->set_dir("x");
  b.mutable_pipeline()->set_domain_id(7);  // placement does not change results
  b.mutable_logging()->set_level("debug");
  b.mutable_study()->add_seeds(4);  // nor does the study around the run
  EXPECT_EQ(ConfigFingerprint(a, "colon3r"), ConfigFingerprint(b, "colon3r"));
  b.set_seed(3);
  EXPECT_NE(ConfigFingerprint(a, "colon3r"), ConfigFingerprint(b, "colon3r"));
}

// A state file is read back only as what its writer meant: the update as plain digits, the
// fingerprint of the same configuration; anything else names the file.
TEST(StateCheckpointer, ReadsWhatItWroteAndRefusesUpdatesThatAreNotPlainDigits) {
  const colon3r::testing::TempDir dir;
  const StateCheckpointer checkpointer(dir.File("s.safetensors"), "ema:00000000000000aa");
  const auto absent = checkpointer.Read();
  ASSERT_TRUE(absent.ok()) << absent.status();
  EXPECT_FALSE(absent->has_value());
  ASSERT_TRUE(checkpointer.Write(12, {{"w", at::arange(3, at::kFloat)}}, {{"gate", "{}"}}).ok());
  const auto read = checkpointer.Read();
  ASSERT_TRUE(read.ok() && read->has_value()) << read.status();
  EXPECT_EQ((*read)->update, 12);
  EXPECT_EQ((*read)->metadata.at("gate"), "{}");
  EXPECT_TRUE((*read)->tensors.at("w").equal(at::arange(3, at::kFloat)));

  EXPECT_THAT(StateCheckpointer(checkpointer.path(), "ema:00000000000000bb").Read().status(),
              StatusIs(StatusCode::kFailedPrecondition, HasSubstr("another configuration")));
  // strtoll took " +3" and saturated 20 digits to INT64_MAX.
  for (const char* update : {" +3", "+3", "-1", "99999999999999999999", "3x", ""}) {
    ASSERT_TRUE(WriteSafetensorsFile(checkpointer.path(), {},
                                     {{"update", update}, {"fingerprint", checkpointer.fingerprint()}})
                    .ok());
    EXPECT_THAT(checkpointer.Read().status(),
                StatusIs(StatusCode::kDataLoss, HasSubstr("expected a non-negative integer")))
        << '"' << update << '"';
  }
}

TEST(UpdateLogLine, HoldsTheStatisticsAndTheDecisionWithNaNAsNull) {
  GateStats s;
  s.update = 4;
  s.target = true;
  s.source_windows = {1, 2};
  s.delta_scale = std::numeric_limits<double>::quiet_NaN();
  s.rho_n = 1.25;
  training::GateDecision d;
  d.update = 4;
  d.action = training::GateAction::kHold;
  const nlohmann::json j = UpdateLogLine("colon3r", s, d);
  EXPECT_TRUE(j["delta_scale"].is_null());
  EXPECT_EQ(j["rho_n"].get<double>(), 1.25);
  EXPECT_EQ(j["action"], "hold");
  EXPECT_FALSE(j.contains("staleness"));
  EXPECT_EQ(UpdateLogLine("colon3r", s, d, 2)["staleness"], 2);
}

TEST(TrainingForwardOptions, Float32ByDefaultBf16OnlyOnCudaOtherValuesNamed) {
  config::Colon3rConfig config;
  auto f32 = TrainingForwardOptions(config, at::kCPU);
  ASSERT_TRUE(f32.ok());
  EXPECT_FALSE(f32->autocast_dtype.has_value());
  config.mutable_run()->set_precision("bf16");
  const auto cpu = TrainingForwardOptions(config, at::kCPU);
  ASSERT_FALSE(cpu.ok());
  EXPECT_NE(cpu.status().message().find("run.precision = 'bf16': needs a CUDA device"),
            std::string::npos);
  if (CudaAvailable()) {
    auto cuda = TrainingForwardOptions(config, at::Device(at::kCUDA));
    ASSERT_TRUE(cuda.ok());
    EXPECT_EQ(cuda->autocast_dtype, at::kBFloat16);
    EXPECT_FALSE(cuda->autocast_dpt_heads);
  }
  config.mutable_run()->set_precision("bf16-heads");
  const auto heads_cpu = TrainingForwardOptions(config, at::kCPU);
  ASSERT_FALSE(heads_cpu.ok());
  EXPECT_NE(heads_cpu.status().message().find("run.precision = 'bf16-heads': needs a CUDA device"),
            std::string::npos);
  if (CudaAvailable()) {
    auto cuda = TrainingForwardOptions(config, at::Device(at::kCUDA));
    ASSERT_TRUE(cuda.ok());
    EXPECT_EQ(cuda->autocast_dtype, at::kBFloat16);
    EXPECT_TRUE(cuda->autocast_dpt_heads);
  }
  config.mutable_run()->set_precision("fp8");
  const auto bad = TrainingForwardOptions(config, at::kCPU);
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("expected f32, bf16 or bf16-heads"), std::string::npos);
}

}  // namespace
}  // namespace colon3r::adaptation
