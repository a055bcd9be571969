// Specifications of the stage-2 steps (colon3r/adaptation): each Table II mode weights the
// cross-view loss with its own row (S_k shows which), the target terms of a step reach only LoRA
// and the depth head (Eq. 4, inside StudentTrainer::Step), a calibrated target camera replaces the
// predicted one in the transfer, and an unusable teacher supervises nothing.
#include "colon3r/adaptation/student_step.hpp"

#include <ATen/ATen.h>
#include <c10/core/GradMode.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "colon3r/adaptation/run.hpp"
#include "colon3r/adaptation/source_graph.hpp"
#include "colon3r/adaptation/teacher.hpp"
#include "colon3r/data/simulator.hpp"
#include "colon3r/data/window_tensors.hpp"
#include "colon3r/idl/colon3r_config.pb.h"
#include "colon3r/model/checkpoint.hpp"
#include "colon3r/model/lora.hpp"
#include "colon3r/model/parameter_groups.hpp"
#include "colon3r/model/vggt.hpp"
#include "colon3r/model/vggt_config.hpp"
#include "colon3r/reliability/reliability.hpp"
#include "colon3r/testing/paths.hpp"
#include "colon3r/tensor/torch_compat.hpp"
#include "colon3r/training/gate.hpp"
#include "colon3r/training/vggt_losses.hpp"
#include "colon3r/testing/status_matchers.hpp"

namespace colon3r::adaptation {
namespace {

using ::colon3r::testing::TempDir;
using ::testing::HasSubstr;

constexpr int kWidth = 112, kHeight = 84, kFrames = 4;

class StudentStepTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_OK_AND_ASSIGN(data::SimulatorOptions options, data::LoadSimulatorPreset("phantom"));
    options.threads = 1;
    ASSERT_OK_AND_ASSIGN(const data::ColonSimulator sim, data::ColonSimulator::Create(options, 3));
    ASSERT_OK_AND_ASSIGN(data::Sequence seq, sim.Render(kFrames, kWidth, kHeight));
    data::PrepareOptions prepare;
    prepare.image_size = kWidth;
    ASSERT_OK_AND_ASSIGN(source_, data::PrepareWindow(seq, prepare));
    ASSERT_TRUE(source_.has_depth() && source_.intrinsics.defined());
    target_ = source_;
    target_.depth = target_.valid = target_.extrinsics = target_.world_points = at::Tensor();
    // Theta_0: a tiny model whose camera head outputs a constant finite camera (identity poses,
    // a moderate field of view), so that its teacher supervises (see trainer_test.cpp).
    ASSERT_OK_AND_ASSIGN(auto m, model::CreateVggt(model::VggtConfig::Tiny(), 11));
    {
      c10::NoGradGuard no_grad;
      for (auto& item : m->named_parameters(true)) {
        if (item.key() == "camera_head.pose_branch.fc2.weight") item.value().zero_();
        if (item.key() == "camera_head.pose_branch.fc2.bias") {
          item.value().copy_(at::tensor({0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.25, 0.4, 0.4}));
        }
      }
    }
    theta0_ = dir_.File("theta0.safetensors");
    ASSERT_OK(model::SaveVggtWeights(theta0_, *m, at::kFloat));
  }

  config::Colon3rConfig Config(const std::string& mode) const {
    config::Colon3rConfig c;
    c.set_seed(5);
    c.mutable_window()->set_frames(kFrames);
    c.mutable_model()->set_image_size(kWidth);
    c.mutable_optimizer()->set_peak_lr(1e-3);
    c.mutable_optimizer()->set_warmup_updates(0);
    c.mutable_lora()->set_rank(4);
    c.mutable_lora()->set_alpha(4);
    c.mutable_adaptation()->set_updates(10);
    c.mutable_adaptation()->set_source_microbatches(1);
    c.mutable_adaptation()->set_mode(mode);
    c.mutable_adaptation()->mutable_gate()->set_hold_updates(0);
    c.mutable_run()->set_dir(dir_.File("run"));
    c.mutable_run()->set_threads(1);
    return c;
  }

  Result<AdaptationRun> Run(const std::string& mode, TargetCamera camera = TargetCamera::kPredicted) {
    config::Colon3rConfig c = Config(mode);
    c.mutable_adaptation()->set_target_camera(TargetCameraName(camera));
    return RunOf(c);
  }

  // The run of configuration `c` from the fixture's Theta_0.
  Result<AdaptationRun> RunOf(const config::Colon3rConfig& c) const {
    AdaptationRunOptions o;
    o.init_weights = theta0_;
    return AdaptationRun::FromConfig(c, o);
  }

  // The teacher-side map of the target window by Theta_0's teacher.
  Result<ReliabilityMap> Map(const AdaptationRun& run) {
    ASSIGN_OR_RETURN(auto teacher, LoadTeacher(run));
    ASSIGN_OR_RETURN(TeacherPrediction p, PredictTeacher(*teacher, target_, run.device, 1, 0, 0, 0));
    return ScoreTeacher(target_, p, run.target_camera, run.reliability, run.device);
  }

  Result<GateStats> Step(StudentTrainer& trainer, const ReliabilityMap* map) {
    StudentInputs in;
    in.update = 1;
    in.source = {&source_};
    in.source_indices = {0};
    if (map) {
      in.target = &target_;
      in.target_index = 0;
      in.reliability = map;
    }
    return trainer.Step(in);
  }

  TempDir dir_;
  data::WindowTensors source_, target_;
  std::string theta0_;
};

std::map<std::string, at::Tensor> Parameters(model::Vggt& m) {
  std::map<std::string, at::Tensor> out;
  for (const auto& item : m.named_parameters(true)) out[item.key()] = item.value().detach().clone();
  return out;
}

TEST_F(StudentStepTest, EachTableTwoModeWeightsTheCrossViewLossWithItsOwnRow) {
  ASSERT_OK_AND_ASSIGN(const AdaptationRun base, Run("colon3r"));
  ASSERT_OK_AND_ASSIGN(const ReliabilityMap map, Map(base));
  ASSERT_TRUE(map.usable);
  // The student before its update predicts what the step combines the teacher's terms with.
  ASSERT_OK_AND_ASSIGN(auto probe, StudentTrainer::Create(base));
  ASSERT_OK_AND_ASSIGN(Prediction sp, Predict(probe->student(), target_, base.device));
  ASSERT_OK_AND_ASSIGN(const reliability::Reliability rel,
                       reliability::CombineWithStudent(map.ToTeacher(), sp.depth.detach(),
                                                       base.reliability));
  const double seq = rel.w_seq ? 1.0 : 0.0;
  const at::Tensor m = map.mask.to(at::kFloat);
  const std::map<std::string, double> expected = {
      {"ema", m.mean().item<double>()},
      {"gated_ema", m.mean().item<double>()},
      {"sequence", (m * seq).mean().item<double>()},
      {"pair", (m * map.w_pair.view({-1, 1, 1}) * seq).mean().item<double>()},
      {"colon3r", rel.weights.mean().item<double>()}};
  // The rows differ on this window, so the test tells them apart.
  ASSERT_NE(expected.at("ema"), expected.at("colon3r"));
  ASSERT_NE(expected.at("pair"), expected.at("colon3r"));
  for (const auto& [mode, s_k] : expected) {
    ASSERT_OK_AND_ASSIGN(const AdaptationRun run, Run(mode));
    ASSERT_OK_AND_ASSIGN(auto trainer, StudentTrainer::Create(run));
    ASSERT_OK_AND_ASSIGN(const GateStats stats, Step(*trainer, &map));
    EXPECT_DOUBLE_EQ(stats.s_k, s_k) << mode;
    EXPECT_TRUE(stats.target);
    EXPECT_EQ(stats.w_seq, rel.w_seq) << mode;
    EXPECT_TRUE(std::isfinite(stats.l_cv) && std::isfinite(stats.l_anc)) << mode;
    EXPECT_TRUE(std::isfinite(stats.delta_scale)) << mode << ": k > K_h = 0 measures the drift";
  }
}

TEST_F(StudentStepTest, TargetTermsOfAStepReachOnlyLoraAndTheDepthHead) {
  // The same update with and without the target terms: camera and point heads (source branch
  // only, Eq. 4) end bit-identical, the depth head and lora_B differ.
  ASSERT_OK_AND_ASSIGN(const AdaptationRun with_target, Run("colon3r"));
  ASSERT_OK_AND_ASSIGN(const AdaptationRun source_only, Run("source_only"));
  ASSERT_OK_AND_ASSIGN(const ReliabilityMap map, Map(with_target));
  ASSERT_OK_AND_ASSIGN(auto a, StudentTrainer::Create(with_target));
  ASSERT_OK_AND_ASSIGN(auto b, StudentTrainer::Create(source_only));
  ASSERT_OK(Step(*a, &map).status());
  ASSERT_OK_AND_ASSIGN(const GateStats sb, Step(*b, nullptr));
  EXPECT_FALSE(sb.target);
  const auto pa = Parameters(a->student()), pb = Parameters(b->student());
  int camera = 0, point = 0, depth_differs = 0, lora_b_differs = 0;
  for (const auto& [k, t] : pa) {
    const bool same = at::equal(t, pb.at(k));
    if (k.rfind("camera_head.", 0) == 0) {
      ++camera;
      EXPECT_TRUE(same) << k << " moved by the target terms";
    } else if (k.rfind("point_head.", 0) == 0) {
      ++point;
      EXPECT_TRUE(same) << k << " moved by the target terms";
    } else if (k.rfind("depth_head.", 0) == 0) {
      depth_differs += !same;
    } else if (k.size() > 7 && k.compare(k.size() - 7, 7, ".lora_B") == 0) {
      lora_b_differs += !same;
    }
  }
  EXPECT_GT(camera, 0);
  EXPECT_GT(point, 0);
  EXPECT_GT(depth_differs, 0) << "the target terms reach the depth head";
  EXPECT_GT(lora_b_differs, 0) << "the target terms reach LoRA";
}

TEST_F(StudentStepTest, TheGradientRoutingRecordSplitsSourceAndTargetAndMeasuresLora) {
  // The same update with and without the target terms: the source part of the record is the
  // same, the target part reaches LoRA and the depth head only (Eq. 4), and lora_delta is the
  // weight change that merging the adapters makes (measured independently through MergeLora).
  ASSERT_OK_AND_ASSIGN(const AdaptationRun with_target, Run("colon3r"));
  ASSERT_OK_AND_ASSIGN(const AdaptationRun source_only, Run("source_only"));
  ASSERT_OK_AND_ASSIGN(const ReliabilityMap map, Map(with_target));
  ASSERT_OK_AND_ASSIGN(auto a, StudentTrainer::Create(with_target));
  ASSERT_OK_AND_ASSIGN(auto b, StudentTrainer::Create(source_only));
  ASSERT_OK_AND_ASSIGN(const GateStats sa, Step(*a, &map));
  ASSERT_OK_AND_ASSIGN(const GateStats sb, Step(*b, nullptr));
  ASSERT_TRUE(sa.gradients.measured && sb.gradients.measured);
  const GradientNorms& src = sa.gradients.source;
  EXPECT_EQ(src.lora, sb.gradients.source.lora);
  EXPECT_EQ(src.depth, sb.gradients.source.depth);
  EXPECT_EQ(src.camera, sb.gradients.source.camera);
  EXPECT_EQ(src.point, sb.gradients.source.point);
  EXPECT_GT(src.lora, 0);
  EXPECT_GT(src.camera, 0);
  EXPECT_GT(src.depth, 0);
  EXPECT_GT(src.point, 0);
  // The source-only step's gradients are still on b's parameters (cleared at the next step): its
  // record is their per-group norm, summed here one tensor at a time in float64.
  std::map<model::ParameterGroup, double> squares;
  for (const auto& [key, p] : b->trainable()) {
    if (p.grad().defined()) {
      squares[model::ParameterGroupOf(key)] += p.grad().to(at::kDouble).pow(2).sum().item<double>();
    }
  }
  const GradientNorms& bsrc = sb.gradients.source;
  EXPECT_NEAR(bsrc.lora, std::sqrt(squares[model::ParameterGroup::kLora]), 1e-5 * bsrc.lora);
  EXPECT_NEAR(bsrc.camera, std::sqrt(squares[model::ParameterGroup::kCameraHead]),
              1e-5 * bsrc.camera);
  EXPECT_NEAR(bsrc.depth, std::sqrt(squares[model::ParameterGroup::kDepthHead]), 1e-5 * bsrc.depth);
  EXPECT_NEAR(bsrc.point, std::sqrt(squares[model::ParameterGroup::kPointHead]), 1e-5 * bsrc.point);
  const GradientNorms& tgt = sa.gradients.target;
  EXPECT_GT(tgt.lora, 0) << "the target terms reach LoRA";
  EXPECT_GT(tgt.depth, 0) << "the target terms reach the depth head";
  EXPECT_EQ(tgt.camera, 0);
  EXPECT_EQ(tgt.point, 0);
  EXPECT_GT(sa.gradients.lora_step, 0);
  ASSERT_GT(sa.gradients.lora_delta, 0) << "B left 0 after one update";
  // Independent measure of lora_delta: || W_merged - W || over the adapted weights.
  std::map<std::string, at::Tensor> before;
  for (const auto& item : a->student().named_parameters(true)) {
    before[item.key()] = item.value().detach().to(at::kDouble).clone();
  }
  model::MergeLora(a->student());
  double sq = 0;
  int adapted = 0;
  for (const auto& item : a->student().named_parameters(true)) {
    const std::string& k = item.key();
    if (k.size() <= 7 || k.compare(k.size() - 7, 7, ".weight") != 0 ||
        before.count(k.substr(0, k.size() - 7) + ".lora_B") == 0) {
      continue;
    }
    sq += (item.value().detach().to(at::kDouble) - before.at(k)).pow(2).sum().item<double>();
    ++adapted;
  }
  EXPECT_GT(adapted, 0);
  EXPECT_NEAR(std::sqrt(sq), sa.gradients.lora_delta, 1e-3 * sa.gradients.lora_delta);
}

// Another scene's window (`frames` frames) at the fixture's size.
data::WindowTensors OtherWindow(uint64_t seed, int frames) {
  data::SimulatorOptions options = data::LoadSimulatorPreset("phantom").value();
  options.threads = 1;
  const data::ColonSimulator sim = data::ColonSimulator::Create(options, seed).value();
  data::PrepareOptions prepare;
  prepare.image_size = kWidth;
  return data::PrepareWindow(sim.Render(frames, kWidth, kHeight).value(), prepare).value();
}

TEST_F(StudentStepTest, BatchedSourceMicrobatchesGiveTheGradientOfOneAtATime) {
  // run.batch_source_microbatches: three source windows of three scenes through one forward of
  // batch 3 give each window's own loss, so the same objective and gradient as three forwards (to
  // float32 rounding); a window of another shape sends the update back to one at a time.
  const data::WindowTensors second = OtherWindow(21, kFrames), third = OtherWindow(22, kFrames);
  const data::WindowTensors shorter = OtherWindow(23, kFrames - 1);
  struct Outcome {
    GateStats stats;
    std::map<std::string, at::Tensor> grads;
  };
  const auto step = [&](bool batched, const data::WindowTensors& last) -> Result<Outcome> {
    config::Colon3rConfig c = Config("source_only");
    c.mutable_adaptation()->set_source_microbatches(3);
    c.mutable_run()->set_batch_source_microbatches(batched);
    AdaptationRunOptions o;
    o.init_weights = theta0_;
    ASSIGN_OR_RETURN(const AdaptationRun run, AdaptationRun::FromConfig(c, o));
    EXPECT_EQ(run.batch_source, batched);
    ASSIGN_OR_RETURN(auto trainer, StudentTrainer::Create(run));
    StudentInputs in;
    in.update = 1;
    in.source = {&source_, &second, &last};
    in.source_indices = {0, 1, 2};
    Outcome out;
    ASSIGN_OR_RETURN(out.stats, trainer->Step(in));
    for (const auto& [key, p] : trainer->trainable()) {
      if (p.grad().defined()) out.grads[key] = p.grad().clone();  // kept until the next step
    }
    return out;
  };
  for (const data::WindowTensors* last : {&third, &shorter}) {
    ASSERT_OK_AND_ASSIGN(const Outcome one, step(false, *last));
    ASSERT_OK_AND_ASSIGN(const Outcome batched, step(true, *last));
    EXPECT_GT(one.stats.l_src, 0);
    EXPECT_NEAR(batched.stats.l_src, one.stats.l_src, 1e-5 * one.stats.l_src);
    ASSERT_EQ(batched.grads.size(), one.grads.size());
    for (const auto& [key, g] : one.grads) {
      const double scale = g.abs().max().item<double>();
      const double diff = (batched.grads.at(key) - g).abs().max().item<double>();
      EXPECT_LE(diff, 1e-4 * scale + 1e-12) << key << (last == &shorter ? " (shapes differ)" : "");
    }
    EXPECT_NEAR(batched.stats.gradients.source.depth, one.stats.gradients.source.depth,
                1e-5 * one.stats.gradients.source.depth);
  }
}

TEST_F(StudentStepTest, BatchedSourceLossesRefuseWindowsOfAnotherShapeNamingThem) {
  ASSERT_OK_AND_ASSIGN(const AdaptationRun run, Run("source_only"));
  ASSERT_OK_AND_ASSIGN(auto trainer, StudentTrainer::Create(run));
  const data::WindowTensors shorter = OtherWindow(23, kFrames - 1);
  EXPECT_TRUE(SameWindowShapes({&source_, &source_}));
  EXPECT_FALSE(SameWindowShapes({&source_, &shorter}));
  EXPECT_THAT(SourceLossesBatched(trainer->student(), {&source_, &shorter}, run.device, false),
              ::colon3r::testing::StatusIs(StatusCode::kInvalidArgument,
                                           HasSubstr("source window 1 of the batch")));
}

TEST_F(StudentStepTest, ACalibratedTargetCameraReplacesThePredictedOne) {
  ASSERT_OK_AND_ASSIGN(const AdaptationRun predicted, Run("colon3r", TargetCamera::kPredicted));
  ASSERT_OK_AND_ASSIGN(const AdaptationRun calibrated, Run("colon3r", TargetCamera::kCalibrated));
  ASSERT_OK_AND_ASSIGN(auto teacher, LoadTeacher(predicted));
  ASSERT_OK_AND_ASSIGN(TeacherPrediction p,
                       PredictTeacher(*teacher, target_, predicted.device, 1, 0, 0, 0));
  ASSERT_OK_AND_ASSIGN(const ReliabilityMap with_calibration,
                       ScoreTeacher(target_, p, TargetCamera::kCalibrated, calibrated.reliability,
                                    calibrated.device));
  ASSERT_OK_AND_ASSIGN(const ReliabilityMap with_prediction,
                       ScoreTeacher(target_, p, TargetCamera::kPredicted, predicted.reliability,
                                    predicted.device));
  // The calibration differs from the prediction, and so do the transfers...
  ASSERT_FALSE(at::allclose(target_.intrinsics, p.intrinsics));
  EXPECT_FALSE(at::equal(with_calibration.mask, with_prediction.mask) &&
               at::equal(with_calibration.pixels, with_prediction.pixels));
  // ... and the calibrated map is the map of a teacher that had predicted the calibration.
  TeacherPrediction q = p;
  q.intrinsics = target_.intrinsics.clone();
  ASSERT_OK_AND_ASSIGN(const ReliabilityMap expected,
                       ScoreTeacher(target_, q, TargetCamera::kPredicted, predicted.reliability,
                                    predicted.device));
  EXPECT_TRUE(at::equal(with_calibration.mask, expected.mask));
  EXPECT_TRUE(at::equal(with_calibration.w_pix, expected.w_pix));
}

TEST_F(StudentStepTest, AnUnusableTeacherSupervisesNothing) {
  ASSERT_OK_AND_ASSIGN(const AdaptationRun run, Run("colon3r"));
  ASSERT_OK_AND_ASSIGN(auto teacher, LoadTeacher(run));
  ASSERT_OK_AND_ASSIGN(TeacherPrediction p, PredictTeacher(*teacher, target_, run.device, 1, 0, 0, 0));
  p.depth = p.depth.clone();
  p.depth[1][10][10] = std::numeric_limits<float>::quiet_NaN();
  ASSERT_OK_AND_ASSIGN(const ReliabilityMap map,
                       ScoreTeacher(target_, p, run.target_camera, run.reliability, run.device));
  EXPECT_FALSE(map.usable);
  EXPECT_THAT(map.unusable_reason, HasSubstr("not finite"));
  EXPECT_TRUE(map.ToTensors().empty()) << "nothing to send";
  ASSERT_OK_AND_ASSIGN(auto trainer, StudentTrainer::Create(run));
  ASSERT_OK_AND_ASSIGN(const GateStats stats, Step(*trainer, &map));
  EXPECT_EQ(stats.s_k, 0.0);
  EXPECT_EQ(stats.l_cv, 0.0);
  EXPECT_FALSE(stats.w_seq);
  EXPECT_TRUE(std::isnan(stats.rho_n));
  EXPECT_THAT(stats.w_seq_reason, HasSubstr("not finite"));
  EXPECT_TRUE(std::isfinite(stats.l_anc) && std::isfinite(stats.loss));
}

TEST_F(StudentStepTest, AMapOfAnotherWindowIsRefusedNamingIt) {
  ASSERT_OK_AND_ASSIGN(const AdaptationRun run, Run("colon3r"));
  ASSERT_OK_AND_ASSIGN(ReliabilityMap map, Map(run));
  map.window_index = 3;
  ASSERT_OK_AND_ASSIGN(auto trainer, StudentTrainer::Create(run));
  EXPECT_THAT(Step(*trainer, &map).status(),
              ::colon3r::testing::StatusIs(StatusCode::kInvalidArgument, HasSubstr("window 3")));
}

data::WindowTensors RandomWindow(int64_t s, int64_t h, int64_t w) {
  data::WindowTensors win;
  win.images = at::rand({s, 3, h, w});
  win.depth = at::rand({s, h, w}) + 1;
  win.valid = win.depth > 1.2;
  win.extrinsics = at::eye(4).narrow(0, 0, 3).expand({s, 3, 4}).contiguous();
  win.world_points = at::rand({s, h, w, 3});
  return win;  // intrinsics undefined (a video window)
}

TEST(DeviceWindowCache, OnTheCpuIsTheWindowItself) {
  DeviceWindowCache cache(at::Device(at::kCPU));
  const data::WindowTensors w = RandomWindow(2, 4, 6);
  const data::WindowTensors on = cache.On(w);
  EXPECT_TRUE(on.images.is_same(w.images));
  EXPECT_EQ(cache.size(), 0);
}

// A window is uploaded once and reused while it is the same tensors, unchanged; an in-place edit
// or another window is a miss; the least recently used leaves when the bytes run out.
TEST(DeviceWindowCache, CudaReusesAnUnchangedWindowAndNeverAStaleOne) {
  if (!CudaAvailable()) GTEST_SKIP() << "no CUDA device";
  const data::WindowTensors a = RandomWindow(2, 8, 8), b = RandomWindow(2, 8, 8);
  const int64_t one = static_cast<int64_t>(a.images.nbytes() + a.depth.nbytes() +
                                           a.valid.nbytes() + a.extrinsics.nbytes() +
                                           a.world_points.nbytes());
  DeviceWindowCache cache(at::Device(at::kCUDA), 2 * one);
  const auto equal = [](const data::WindowTensors& host, const data::WindowTensors& dev) {
    return dev.images.is_cuda() && at::equal(dev.images.cpu(), host.images) &&
           at::equal(dev.valid.cpu(), host.valid) &&
           at::equal(dev.world_points.cpu(), host.world_points) && !dev.intrinsics.defined();
  };
  const data::WindowTensors a1 = cache.On(a);
  EXPECT_TRUE(equal(a, a1));
  data::WindowTensors renamed = a;  // the same tensors under another name: a hit, its own name
  renamed.sequence = "renamed";
  renamed.start = 5;
  const data::WindowTensors a2 = cache.On(renamed);
  EXPECT_TRUE(a2.images.is_same(a1.images));
  EXPECT_EQ(a2.sequence, "renamed");
  EXPECT_EQ(a2.start, 5);
  EXPECT_EQ(cache.hits(), 1);
  EXPECT_EQ(cache.bytes(), one);
  a.images.mul_(0.5);  // edited in place: the copy is stale
  const data::WindowTensors a3 = cache.On(a);
  EXPECT_FALSE(a3.images.is_same(a1.images));
  EXPECT_TRUE(equal(a, a3));
  EXPECT_EQ(cache.misses(), 2);
  data::WindowTensors a_other_depth = a;  // same images, another depth tensor
  a_other_depth.depth = a.depth + 1;
  EXPECT_TRUE(at::equal(cache.On(a_other_depth).depth.cpu(), a_other_depth.depth));
  EXPECT_EQ(cache.misses(), 3);
  EXPECT_TRUE(equal(b, cache.On(b)));
  EXPECT_EQ(cache.size(), 2);
  const data::WindowTensors c = RandomWindow(2, 8, 8);
  EXPECT_TRUE(equal(c, cache.On(c)));  // evicts the least recently used (a)
  EXPECT_EQ(cache.size(), 2);
  EXPECT_LE(cache.bytes(), 2 * one);
  const int64_t misses = cache.misses();
  (void)cache.On(b);
  EXPECT_EQ(cache.misses(), misses) << "b stayed";
  (void)cache.On(a_other_depth);
  EXPECT_EQ(cache.misses(), misses + 1) << "a left";
}

TEST_F(StudentStepTest, TheReferenceCacheIsBoundedAndRecomputesTheSameDepth) {
  ASSERT_OK_AND_ASSIGN(const AdaptationRun run, Run("colon3r"));
  ASSERT_OK_AND_ASSIGN(auto reference, LoadReference(run));
  ReferenceCache cache(reference, run.device, 2);
  ASSERT_OK_AND_ASSIGN(const at::Tensor d0, cache.Depth(0, target_));
  ASSERT_OK(cache.Depth(1, target_).status());
  ASSERT_OK(cache.Depth(2, target_).status());  // evicts window 0
  EXPECT_EQ(cache.size(), 2);
  EXPECT_EQ(cache.misses(), 3);
  ASSERT_OK_AND_ASSIGN(const at::Tensor again, cache.Depth(0, target_));
  EXPECT_EQ(cache.misses(), 4);
  EXPECT_TRUE(at::equal(d0, again));
  ASSERT_OK(cache.Depth(0, target_).status());
  EXPECT_EQ(cache.misses(), 4) << "a hit";
}

// A usable map of `map`'s size, its tensors not yet set, and copies of `map`'s tensors as they
// would arrive over the wire.
std::pair<ReliabilityMap, TensorList> EmptyMapAndWire(const ReliabilityMap& map) {
  ReliabilityMap back;
  back.frames = map.frames;
  back.height = map.height;
  back.width = map.width;
  back.usable = true;
  TensorList wire;
  for (const auto& [k, t] : map.ToTensors()) wire.emplace_back(k, t.clone());
  return {back, wire};
}

TEST_F(StudentStepTest, AReliabilityMapSurvivesItsWireFormAndRefusesAWrongDtype) {
  ASSERT_OK_AND_ASSIGN(const AdaptationRun run, Run("colon3r"));
  ASSERT_OK_AND_ASSIGN(const ReliabilityMap map, Map(run));
  auto [back, wire] = EmptyMapAndWire(map);
  ASSERT_OK(back.SetTensors(wire));
  EXPECT_TRUE(at::equal(back.w_pix, map.w_pix));
  EXPECT_TRUE(at::equal(back.pairs.dst, map.pairs.dst));
  for (auto& [k, t] : wire) {
    if (k == "w_pix") t = t.to(at::kDouble);
  }
  EXPECT_THAT(back.SetTensors(wire),
              ::colon3r::testing::StatusIs(StatusCode::kInvalidArgument,
                                           HasSubstr("tensors[w_pix]")));
}

// The values the step's cross-view loss no longer checks on the device are checked where a map
// enters from the wire: each broken field is named with its count, and the map's own pass.
TEST_F(StudentStepTest, AReliabilityMapFromTheWireIsRefusedForValuesTheStepReliesOn) {
  ASSERT_OK_AND_ASSIGN(const AdaptationRun run, Run("colon3r"));
  ASSERT_OK_AND_ASSIGN(const ReliabilityMap map, Map(run));
  ASSERT_OK(map.CheckValues());
  EXPECT_OK(ReliabilityMap().CheckValues());  // an unusable map has no tensors to check
  const auto refused = [&](const std::string& field, const auto& mutate) {
    auto [back, wire] = EmptyMapAndWire(map);
    for (auto& [k, t] : wire) {
      if (k == field) mutate(t);
    }
    return back.SetTensors(wire);
  };
  const auto one = [](at::Tensor& t, double v) { t.reshape({-1})[0] = v; };
  EXPECT_THAT(refused("pairs_dst", [&](at::Tensor& t) { one(t, map.frames); }),
              ::colon3r::testing::StatusIs(StatusCode::kInvalidArgument,
                                           HasSubstr("tensors[pairs_dst]: 1 of")));
  EXPECT_THAT(refused("pairs_src", [&](at::Tensor& t) { one(t, -1); }),
              ::colon3r::testing::StatusIs(StatusCode::kInvalidArgument,
                                           HasSubstr("tensors[pairs_src]")));
  EXPECT_THAT(refused("w_pix", [&](at::Tensor& t) { one(t, std::nan("")); }),
              ::colon3r::testing::StatusIs(StatusCode::kInvalidArgument,
                                           HasSubstr("tensors[w_pix]: 1 of")));
  EXPECT_THAT(refused("w_pair", [&](at::Tensor& t) { one(t, -0.5); }),
              ::colon3r::testing::StatusIs(StatusCode::kInvalidArgument,
                                           HasSubstr("tensors[w_pair]")));
  // A masked-out pixel given weight, a masked pixel given a non-finite transfer.
  const at::Tensor out_of_mask = (~map.mask).reshape({-1}).nonzero();
  const at::Tensor in_mask = map.mask.reshape({-1}).nonzero();
  ASSERT_GT(out_of_mask.size(0), 0);
  ASSERT_GT(in_mask.size(0), 0);
  const int64_t outside = out_of_mask[0][0].item<int64_t>();
  const int64_t inside = in_mask[0][0].item<int64_t>();
  EXPECT_THAT(refused("w_pix", [&](at::Tensor& t) { t.reshape({-1})[outside] = 0.5; }),
              ::colon3r::testing::StatusIs(StatusCode::kInvalidArgument,
                                           HasSubstr("w_pix > 0 only where mask")));
  EXPECT_THAT(refused("transferred_depth",
                      [&](at::Tensor& t) { t.reshape({-1})[inside] = INFINITY; }),
              ::colon3r::testing::StatusIs(StatusCode::kInvalidArgument,
                                           HasSubstr("tensors[transferred_depth]")));
  EXPECT_THAT(refused("pixels", [&](at::Tensor& t) { t.reshape({-1, 2})[inside][1] = NAN; }),
              ::colon3r::testing::StatusIs(StatusCode::kInvalidArgument,
                                           HasSubstr("tensors[pixels]")));
}

TEST_F(StudentStepTest, CudaGraphTrainingIsRefusedOffCudaAndWithCheckpointingNamingTheField) {
  config::Colon3rConfig c = Config("colon3r");
  c.mutable_run()->set_cuda_graph_training(true);
  AdaptationRunOptions o;
  o.init_weights = theta0_;
  EXPECT_THAT(AdaptationRun::FromConfig(c, o),
              ::colon3r::testing::StatusIs(StatusCode::kInvalidArgument,
                                           HasSubstr("run.cuda_graph_training: needs a CUDA")));
  if (!CudaAvailable()) return;
  c.mutable_run()->set_device("cuda");
  c.mutable_run()->set_activation_checkpointing(true);
  EXPECT_THAT(AdaptationRun::FromConfig(c, o),
              ::colon3r::testing::StatusIs(StatusCode::kInvalidArgument,
                                           HasSubstr("run.activation_checkpointing")));
}

TEST_F(StudentStepTest, CudaGraphTrainingStepsLikeEager) {
  // run.cuda_graph_training: the student's forward and backward replayed as CUDA graphs (the
  // batched source pass, the target pass, the no-grad forward of Delta_scale) give the updates of
  // the eager student: the first update's statistics within 1e-4 relative and every gradient
  // within 1e-4 of its tensor's largest entry; the statistics of updates 2 and 3 within 1e-3
  // (AdamW's normalised steps turn rounding-level differences of near-zero gradient entries into
  // steps of the learning rate, as the first GPU run showed: the parameters after three updates
  // are not comparable entry by entry). cuDNN's TF32 is off for both (ExactConvolutionsScope:
  // with it on the capture may run another TF32 algorithm, 2^-11 relative).
  if (!CudaAvailable()) GTEST_SKIP() << "no CUDA device";
  const ExactConvolutionsScope exact;
  const data::WindowTensors second = OtherWindow(21, kFrames);
  struct Outcome {
    std::vector<GateStats> stats;
    std::map<std::string, at::Tensor> first_grads;  // after update 1
  };
  const auto train = [&](bool graphs) -> Result<Outcome> {
    config::Colon3rConfig c = Config("colon3r");
    c.mutable_adaptation()->set_source_microbatches(2);
    c.mutable_run()->set_device("cuda");
    c.mutable_run()->set_batch_source_microbatches(true);
    c.mutable_run()->set_cuda_graph_training(graphs);
    AdaptationRunOptions o;
    o.init_weights = theta0_;
    ASSIGN_OR_RETURN(const AdaptationRun run, AdaptationRun::FromConfig(c, o));
    EXPECT_EQ(run.cuda_graphs, graphs);
    ASSIGN_OR_RETURN(auto trainer, StudentTrainer::Create(run));
    ASSIGN_OR_RETURN(ReliabilityMap map, Map(run));
    EXPECT_TRUE(map.usable);
    Outcome out;
    for (int64_t k = 1; k <= 3; ++k) {
      StudentInputs in;
      in.update = k;
      in.source = {&source_, &second};
      in.source_indices = {0, 1};
      in.target = &target_;
      in.target_index = 0;
      map.update = k;
      in.reliability = &map;
      ASSIGN_OR_RETURN(GateStats s, trainer->Step(in));
      out.stats.push_back(s);
      // The source terms replayed as their graph (SourceObjectiveGraph), not a silent fallback.
      EXPECT_EQ(trainer->source_graphs(), graphs && SourceLossGraphsEnabled() ? 1 : 0);
      if (k > 1) continue;
      for (const auto& [key, p] : trainer->trainable()) {
        if (p.grad().defined()) out.first_grads[key] = p.grad().detach().cpu().to(at::kDouble);
      }
    }
    return out;
  };
  ASSERT_OK_AND_ASSIGN(const Outcome eager, train(false));
  ASSERT_OK_AND_ASSIGN(const Outcome graphs, train(true));
  for (size_t k = 0; k < eager.stats.size(); ++k) {
    const double bound = k == 0 ? 1e-4 : 1e-3;
    const auto near = [&](double a, double b) {
      return std::abs(a - b) <= bound * std::abs(b) + 1e-9;
    };
    const GateStats& e = eager.stats[k];
    const GateStats& g = graphs.stats[k];
    SCOPED_TRACE("update " + std::to_string(k + 1));
    EXPECT_TRUE(g.target);
    EXPECT_TRUE(near(g.l_src, e.l_src)) << g.l_src << " vs " << e.l_src;
    EXPECT_TRUE(near(g.l_cv, e.l_cv)) << g.l_cv << " vs " << e.l_cv;
    EXPECT_TRUE(near(g.l_anc, e.l_anc)) << g.l_anc << " vs " << e.l_anc;
    EXPECT_TRUE(near(g.s_k, e.s_k)) << g.s_k << " vs " << e.s_k;
    EXPECT_TRUE(near(g.delta_scale, e.delta_scale)) << g.delta_scale << " vs " << e.delta_scale;
    EXPECT_TRUE(near(g.gradients.target.depth, e.gradients.target.depth));
    EXPECT_TRUE(near(g.gradients.source.lora, e.gradients.source.lora));
  }
  ASSERT_EQ(graphs.first_grads.size(), eager.first_grads.size());
  for (const auto& [key, r] : eager.first_grads) {
    const at::Tensor& q = graphs.first_grads.at(key);
    const double scale = r.abs().max().item<double>();
    EXPECT_LE((q - r).abs().max().item<double>(), 1e-4 * scale + 1e-12) << key;
  }
}

TEST_F(StudentStepTest, TheSourceGraphRefusesIncompleteWindowsOfAnotherShapeAndTheCpu) {
  ASSERT_OK_AND_ASSIGN(const AdaptationRun run, Run("source_only"));
  ASSERT_OK_AND_ASSIGN(auto trainer, StudentTrainer::Create(run));
  std::shared_ptr<model::Vggt> m(&trainer->student(), [](model::Vggt*) {});  // not owned
  const std::vector<at::Tensor> params = model::TrainableParameters(*m);
  const data::WindowTensors shorter = OtherWindow(23, kFrames - 1);
  const auto capture = [&](const std::vector<const data::WindowTensors*>& windows) {
    return SourceObjectiveGraph::Capture(m, params, windows, run.device, false, run.forward);
  };
  EXPECT_THAT(capture({&source_, &shorter}),
              ::colon3r::testing::StatusIs(
                  StatusCode::kInvalidArgument,
                  HasSubstr("source window 1 of the batch: images [3,3,84,112] Float, "
                            "expected [4,3,84,112] Float")));
  EXPECT_THAT(capture({&source_, &target_}),
              ::colon3r::testing::StatusIs(
                  StatusCode::kInvalidArgument,
                  HasSubstr("source window 1 of the batch: depth is undefined")));
  EXPECT_THAT(capture({&source_}),
              ::colon3r::testing::StatusIs(StatusCode::kFailedPrecondition,
                                           HasSubstr("need the model on a CUDA device")));
  EXPECT_NE(SourceObjectiveGraph::KeyOf({&source_}), SourceObjectiveGraph::KeyOf({&shorter}));
  EXPECT_NE(SourceObjectiveGraph::KeyOf({&source_}),
            SourceObjectiveGraph::KeyOf({&source_, &source_}));
}

TEST_F(StudentStepTest, SourceTargetsWithoutImagesGiveTheSameLosses) {
  // What SourceObjectiveGraph's body runs (CPU here, captured on CUDA): the windows' targets
  // without their images (the losses read none), per item, equal SourceLossesBatched's.
  ASSERT_OK_AND_ASSIGN(const AdaptationRun run, Run("source_only"));
  ASSERT_OK_AND_ASSIGN(auto trainer, StudentTrainer::Create(run));
  const data::WindowTensors second = OtherWindow(21, kFrames);
  const std::vector<const data::WindowTensors*> windows = {&source_, &second};
  c10::NoGradGuard no_grad;
  ASSERT_OK_AND_ASSIGN(const auto reference,
                       SourceLossesBatched(trainer->student(), windows, run.device, true));
  std::vector<data::WindowTensors> bare = {source_, second};
  std::vector<const data::WindowTensors*> bare_ptrs;
  for (data::WindowTensors& w : bare) {
    w.images = at::Tensor();
    bare_ptrs.push_back(&w);
  }
  ASSERT_OK_AND_ASSIGN(const training::VggtBatch batch, SourceTargets(bare_ptrs, run.device, true));
  EXPECT_FALSE(batch.images.defined());
  std::vector<at::Tensor> images = {source_.images, second.images};
  ASSERT_OK_AND_ASSIGN(const model::VggtOutput out, trainer->student().Forward(at::stack(images)));
  ASSERT_OK_AND_ASSIGN(const auto losses,
                       training::ComputeVggtLossesPerItem(PredictionsOf(out), batch));
  ASSERT_EQ(losses.size(), 2u);
  for (size_t i = 0; i < losses.size(); ++i) {
    const double r = reference[i].at("objective").item<double>();
    EXPECT_GT(r, 0);
    EXPECT_NEAR(losses[i].at("objective").item<double>(), r, 1e-6 * r) << "window " << i;
  }
}

// Each replayed gradient within `bound` of its reference tensor's largest entry, and a second
// replay's addition equal to the first's; more than ten tensors with a nonzero gradient.
void ExpectReplayedGradients(const std::vector<at::Tensor>& reference,
                             const std::vector<at::Tensor>& replayed,
                             const std::vector<at::Tensor>& twice, double bound) {
  int compared = 0;
  for (size_t i = 0; i < reference.size(); ++i) {
    ASSERT_EQ(replayed[i].defined(), reference[i].defined()) << i;
    if (!reference[i].defined()) continue;
    const double scale = reference[i].abs().max().item<double>();
    EXPECT_LE((replayed[i] - reference[i]).abs().max().item<double>(), bound * scale + 1e-12)
        << "parameter " << i;
    // A second replay adds its own gradient, which differs from the first by the backward's
    // atomics (up to 3e-6 of the largest entry in float32 on the first GPU run).
    EXPECT_LE((twice[i] - 2 * replayed[i]).abs().max().item<double>(), bound * scale + 1e-12)
        << "parameter " << i;
    compared += scale > 0 ? 1 : 0;
  }
  EXPECT_GT(compared, 10);
}

TEST_F(StudentStepTest, CudaSourceGraphAccumulatesTheEagerObjectiveAndGradient) {
  // SourceObjectiveGraph: one replay of the source terms (forward, per-item losses with the
  // scale normalisation, gradient) adds the eager AccumulateGradients(scale * objective) to the
  // gradients, on new windows, after the weights changed in place and for one window alone
  // (against the official losses): float32 within 1e-5 of the objective and 1e-4 of each
  // tensor's largest gradient entry (the bounds and the TF32 reason of
  // CudaGraphTrainingStepsLikeEager); bf16 autocast, the same kernels in both, within 1e-3 / 1e-2.
  if (!CudaAvailable()) GTEST_SKIP() << "no CUDA device";
  const ExactConvolutionsScope exact;
  const data::WindowTensors second = OtherWindow(21, kFrames), third = OtherWindow(22, kFrames);
  const data::WindowTensors fourth = OtherWindow(24, kFrames);
  for (const std::string precision : {"f32", "bf16"}) {
    SCOPED_TRACE(precision);
    const double objective_bound = precision == "f32" ? 1e-5 : 1e-3;
    const double grad_bound = precision == "f32" ? 1e-4 : 1e-2;
    config::Colon3rConfig c = Config("source_only");
    c.mutable_run()->set_device("cuda");
    c.mutable_run()->set_precision(precision);
    c.mutable_source()->set_normalize_scale(true);
    ASSERT_OK_AND_ASSIGN(const AdaptationRun run, RunOf(c));
    ASSERT_OK_AND_ASSIGN(auto trainer, StudentTrainer::Create(run));
    std::shared_ptr<model::Vggt> m(&trainer->student(), [](model::Vggt*) {});  // not owned
    const std::vector<at::Tensor> params = model::TrainableParameters(*m);
    const auto clear = [&]() {
      for (const at::Tensor& p : params) const_cast<at::Tensor&>(p).mutable_grad() = at::Tensor();
    };
    const auto grads = [&]() {
      std::vector<at::Tensor> out;
      for (const at::Tensor& p : params) {
        out.push_back(p.grad().defined() ? p.grad().detach().cpu().to(at::kDouble) : at::Tensor());
      }
      return out;
    };
    const auto eager = [&](const std::vector<const data::WindowTensors*>& windows,
                           double scale) -> Result<double> {
      ASSIGN_OR_RETURN(auto losses, SourceLossesBatched(*m, windows, run.device, true, run.forward));
      at::Tensor objective = losses[0].at("objective");
      for (size_t i = 1; i < losses.size(); ++i) objective = objective + losses[i].at("objective");
      objective = objective * scale;
      RETURN_IF_ERROR(model::AccumulateGradients(objective, params));
      return objective.item<double>();
    };
    ASSERT_OK_AND_ASSIGN(auto graph, SourceObjectiveGraph::Capture(m, params, {&source_, &second},
                                                                   run.device, true, run.forward));
    for (const at::Tensor& p : params) EXPECT_FALSE(p.grad().defined()) << "warm-up left grads";
    // One window alone: the eager side is then the official losses (ComputeVggtLosses), the
    // graph's the per-item path.
    ASSERT_OK_AND_ASSIGN(auto single, SourceObjectiveGraph::Capture(m, params, {&third},
                                                                    run.device, true, run.forward));
    using Round = std::pair<SourceObjectiveGraph*, std::vector<const data::WindowTensors*>>;
    const std::vector<Round> rounds = {{graph.get(), {&source_, &second}},
                                       {graph.get(), {&third, &fourth}},
                                       {single.get(), {&fourth}}};
    for (size_t r = 0; r < rounds.size(); ++r) {
      SCOPED_TRACE("round " + std::to_string(r));
      if (r == 1) {  // the weights change in place, as an optimiser step
        c10::NoGradGuard no_grad;
        for (const at::Tensor& p : params) const_cast<at::Tensor&>(p).add_(0.01 * at::randn_like(p));
      }
      clear();
      ASSERT_OK_AND_ASSIGN(const double e, eager(rounds[r].second, 0.5));
      const std::vector<at::Tensor> reference = grads();
      clear();
      ASSERT_OK_AND_ASSIGN(const at::Tensor objective,
                           rounds[r].first->Accumulate(rounds[r].second, 0.5));
      EXPECT_GT(e, 0);
      EXPECT_NEAR(objective.item<double>(), e, objective_bound * e);
      const std::vector<at::Tensor> replayed = grads();
      // Adds onto the gradients it made.
      ASSERT_OK(rounds[r].first->Accumulate(rounds[r].second, 0.5).status());
      const std::vector<at::Tensor> twice = grads();
      ExpectReplayedGradients(reference, replayed, twice, grad_bound);
    }
    const data::WindowTensors shorter = OtherWindow(23, kFrames - 1);
    EXPECT_THAT(graph->Accumulate({&source_, &shorter}, 1.0),
                ::colon3r::testing::StatusIs(StatusCode::kInvalidArgument,
                                             HasSubstr("source window 1 of the batch: images")));
    EXPECT_THAT(graph->Accumulate({&source_}, 1.0),
                ::colon3r::testing::StatusIs(StatusCode::kInvalidArgument,
                                             HasSubstr("1 windows, the graph was captured for 2")));
  }
}

TEST_F(StudentStepTest, CudaTeacherGraphPredictsLikeEagerAcrossWeightChanges) {
  // run.cuda_graph_training also replays the teacher's forward (FrozenForward, one inference
  // graph per shape): its prediction equals the eager teacher's (1e-5 of each tensor's largest
  // entry, float32 and the official bf16 autocast), follows the weights a sync copies in place,
  // and a returned prediction is the caller's own (unchanged by the next replay).
  if (!CudaAvailable()) GTEST_SKIP() << "no CUDA device";
  const ExactConvolutionsScope exact;
  // The largest difference of the four tensors, relative to each tensor's largest entry.
  const auto apart = [](const TeacherPrediction& a, const TeacherPrediction& b) {
    double worst = 0;
    for (const auto& [x, y] : {std::pair{a.depth, b.depth}, {a.depth_conf, b.depth_conf},
                               {a.extrinsics, b.extrinsics}, {a.intrinsics, b.intrinsics}}) {
      const at::Tensor r = y.to(at::kCPU, at::kDouble);
      const double scale = r.abs().max().item<double>() + 1e-12;
      worst = std::max(worst, (x.to(at::kCPU, at::kDouble) - r).abs().max().item<double>() / scale);
    }
    return worst;
  };
  for (const char* precision : {"f32", "bf16"}) {
    SCOPED_TRACE(precision);
    config::Colon3rConfig c = Config("colon3r");
    c.mutable_run()->set_device("cuda");
    c.mutable_run()->set_precision(precision);
    c.mutable_run()->set_cuda_graph_training(true);
    ASSERT_OK_AND_ASSIGN(const AdaptationRun run, RunOf(c));
    ASSERT_TRUE(run.cuda_graphs);
    ASSERT_OK_AND_ASSIGN(Teacher teacher, LoadTeacherWithState(run));
    const ModelForward graphed = FrozenForward(teacher.model, run);
    const auto predict = [&](bool graph) {
      return graph ? PredictTeacher(graphed, target_, run.device, 1, 0, 0, 0)
                   : PredictTeacher(*teacher.model, target_, run.device, 1, 0, 0, 0, run.forward);
    };
    ASSERT_OK_AND_ASSIGN(const TeacherPrediction first, predict(true));
    ASSERT_OK_AND_ASSIGN(const TeacherPrediction first_eager, predict(false));
    EXPECT_LE(apart(first, first_eager), 1e-5);
    // A synced student: every trainable tensor moved.
    model::NamedTensors student = CloneTensors(teacher.state.tensors());
    {
      c10::NoGradGuard no_grad;
      at::manual_seed(3);
      for (auto& [key, t] : student) t.add_(at::randn_like(t), 0.05);
    }
    training::GateDecision sync;
    sync.update = 1;
    sync.action = training::GateAction::kSync;
    sync.teacher_version = 1;
    ASSERT_OK(teacher.state.Apply(sync, student));
    ASSERT_OK_AND_ASSIGN(const TeacherPrediction second, predict(true));
    ASSERT_OK_AND_ASSIGN(const TeacherPrediction second_eager, predict(false));
    EXPECT_LE(apart(second, second_eager), 1e-5);
    EXPECT_GT(apart(second_eager, first_eager), 1e-3);  // the weights did change it
    EXPECT_LE(apart(first, first_eager), 1e-5);         // still the first replay's values
  }
}

// The largest difference of two maps' tensors, relative to each tensor's largest entry; the
// masks, the usable flags and the window fields must agree exactly (Inf when they do not).
double MapsApart(const ReliabilityMap& a, const ReliabilityMap& b) {
  if (a.usable != b.usable || a.teacher_valid != b.teacher_valid ||
      a.teacher_invalid_reason != b.teacher_invalid_reason || a.update != b.update ||
      !(std::abs(a.window_median_depth - b.window_median_depth) <=
        1e-6 * std::abs(b.window_median_depth))) {
    return std::numeric_limits<double>::infinity();
  }
  if (!a.usable) return 0;
  if (!at::equal(a.mask.cpu(), b.mask.cpu()) || !at::equal(a.h_pair.cpu(), b.h_pair.cpu()) ||
      !at::equal(a.c_img.cpu(), b.c_img.cpu())) {
    return std::numeric_limits<double>::infinity();
  }
  double worst = 0;
  for (const auto& [x, y] :
       {std::pair{a.pixels, b.pixels}, {a.transferred_depth, b.transferred_depth},
        {a.w_pix, b.w_pix}, {a.w_pair, b.w_pair}, {a.exposed_fraction, b.exposed_fraction},
        {a.laplacian_variance, b.laplacian_variance}}) {
    // Values where the mask holds (elsewhere unspecified, METHOD.md §5).
    const at::Tensor r = y.to(at::kCPU, at::kDouble).nan_to_num(0, 0, 0);
    const at::Tensor d = (x.to(at::kCPU, at::kDouble).nan_to_num(0, 0, 0) - r).abs();
    worst = std::max(worst, d.max().item<double>() / (r.abs().max().item<double>() + 1e-12));
  }
  return worst;
}

// TeacherScorer::ForRun(run) against ScoreTeacher on `target` (the prediction of `run`'s
// teacher, then new teacher outputs, then a NaN depth): the same maps (1e-5 of each tensor's
// largest entry, masks exactly), each the caller's own after the next Score, "not finite" for the
// NaN teacher, and `expected_graphs` graphs captured.
void ExpectScorerLikeScoreTeacher(const AdaptationRun& run, const data::WindowTensors& target,
                                  int64_t expected_graphs) {
  ASSERT_OK_AND_ASSIGN(auto teacher, LoadTeacher(run));
  ASSERT_OK_AND_ASSIGN(TeacherPrediction first,
                       PredictTeacher(*teacher, target, run.device, 1, 0, 0, 0, run.forward));
  TeacherScorer scorer = TeacherScorer::ForRun(run, "test");
  ASSERT_OK_AND_ASSIGN(const ReliabilityMap map1, scorer.Score(target, first));
  ASSERT_OK_AND_ASSIGN(const ReliabilityMap ref1,
                       ScoreTeacher(target, first, run.target_camera, run.reliability, run.device));
  ASSERT_TRUE(ref1.usable);
  EXPECT_LE(MapsApart(map1, ref1), 1e-5);
  EXPECT_EQ(scorer.graphs(), expected_graphs);
  TeacherPrediction second = first;
  second.update = 2;
  const at::Tensor index =
      at::arange(first.depth.numel(), first.depth.options()).reshape(first.depth.sizes());
  second.depth = first.depth * (1.0 + 0.05 * at::sin(0.37 * index));
  second.extrinsics = first.extrinsics.clone();
  second.extrinsics.select(-1, 3).add_(0.01);
  ASSERT_OK_AND_ASSIGN(const ReliabilityMap map2, scorer.Score(target, second));
  ASSERT_OK_AND_ASSIGN(const ReliabilityMap ref2,
                       ScoreTeacher(target, second, run.target_camera, run.reliability, run.device));
  EXPECT_LE(MapsApart(map2, ref2), 1e-5);
  EXPECT_FALSE(at::equal(map2.w_pix.cpu(), map1.w_pix.cpu())) << "new inputs were scored";
  EXPECT_LE(MapsApart(map1, ref1), 1e-5) << "the first map is its own copy";
  TeacherPrediction broken = second;
  broken.depth = second.depth.clone();
  broken.depth[1][10][10] = std::numeric_limits<float>::quiet_NaN();
  ASSERT_OK_AND_ASSIGN(const ReliabilityMap map3, scorer.Score(target, broken));
  EXPECT_FALSE(map3.usable);
  EXPECT_THAT(map3.unusable_reason, HasSubstr("not finite"));
  EXPECT_EQ(scorer.graphs(), expected_graphs);
}

TEST_F(StudentStepTest, TeacherScorerOnTheCpuScoresAsScoreTeacherWithoutAGraph) {
  ASSERT_OK_AND_ASSIGN(const AdaptationRun run, Run("colon3r"));
  ExpectScorerLikeScoreTeacher(run, target_, 0);
}

TEST_F(StudentStepTest, CudaTeacherScorerGraphScoresAsScoreTeacher) {
  // On CUDA under run.cuda_graph_training: one graph per window shape with the switch on, none
  // with it off, the maps ScoreTeacher's in both.
  if (!CudaAvailable()) GTEST_SKIP() << "no CUDA device";
  config::Colon3rConfig c = Config("colon3r");
  c.mutable_run()->set_device("cuda");
  c.mutable_run()->set_cuda_graph_training(true);
  ASSERT_OK_AND_ASSIGN(const AdaptationRun run, RunOf(c));
  ASSERT_TRUE(run.cuda_graphs);
  const bool was = ReliabilityGraphsEnabled();
  SetReliabilityGraphs(true);  // the graph under test, whatever the process's switch says
  ExpectScorerLikeScoreTeacher(run, target_, 1);
  SetReliabilityGraphs(false);
  ExpectScorerLikeScoreTeacher(run, target_, 0);
  SetReliabilityGraphs(was);
}

// Three updates as colon3r adapt runs them: the teacher's prediction and map of the target
// through TeacherWork (overlapped with the source terms or not), the map given up front or asked
// for by the step when its target terms need it (`later`), the gate's decision applied to the
// teacher. The statistics, the maps, the student's and the teacher's trainable tensors after.
struct LoopOutcome {
  std::vector<GateStats> stats;
  std::vector<ReliabilityMap> maps;
  std::map<std::string, at::Tensor> student, teacher;
  int64_t later_calls = 0;
};

Result<LoopOutcome> TrainThreeUpdates(const AdaptationRun& run, const data::WindowTensors& source,
                                      const data::WindowTensors& target, bool overlap,
                                      bool later) {
  ASSIGN_OR_RETURN(auto trainer, StudentTrainer::Create(run));
  ASSIGN_OR_RETURN(Teacher teacher, LoadTeacherWithState(run));
  const ModelForward forward = FrozenForward(teacher.model, run);
  TeacherScorer scorer = TeacherScorer::ForRun(run, "test");
  training::TeacherGate gate(run.gate);
  LoopOutcome out;
  for (int64_t k = 1; k <= 3; ++k) {
    StudentInputs in;
    in.update = k;
    in.source = {&source};
    in.source_indices = {0};
    in.target = &target;
    in.target_index = 0;
    ASSIGN_OR_RETURN(TeacherWork work,
                     TeacherWork::Launch(forward, scorer, target, run.device,
                                         TeacherStamps(k, 0, teacher.state), overlap));
    ReliabilityMap map;
    if (later) {
      in.reliability_later = [&]() -> Result<const ReliabilityMap*> {
        ++out.later_calls;
        ASSIGN_OR_RETURN(map, work.Map());
        return &map;
      };
    } else {
      ASSIGN_OR_RETURN(map, work.Map());
      in.reliability = &map;
    }
    ASSIGN_OR_RETURN(const GateStats s, trainer->Step(in));
    const training::GateDecision decision = gate.Decide(k, s.s_k, s.delta_scale);
    RETURN_IF_ERROR(teacher.state.Apply(decision, trainer->trainable()));
    out.stats.push_back(s);
    out.maps.push_back(map);
  }
  for (const auto& [key, t] : trainer->trainable()) out.student[key] = t.detach().cpu().clone();
  for (const auto& [key, t] : teacher.state.tensors()) out.teacher[key] = t.detach().cpu().clone();
  return out;
}

TEST_F(StudentStepTest, AMapAskedForByTheStepTrainsAsTheMapGivenUpFront) {
  // StudentInputs::reliability_later (colon3r adapt's and bench-update's path): asked for once
  // per update, and the same updates, bit for bit, as the map given before the step. On the CPU
  // TeacherWork runs in place, overlap or not.
  ASSERT_OK_AND_ASSIGN(const AdaptationRun run, Run("colon3r"));
  ASSERT_OK_AND_ASSIGN(const LoopOutcome given,
                       TrainThreeUpdates(run, source_, target_, /*overlap=*/false, false));
  ASSERT_OK_AND_ASSIGN(const LoopOutcome asked,
                       TrainThreeUpdates(run, source_, target_, /*overlap=*/true, true));
  EXPECT_EQ(given.later_calls, 0);
  EXPECT_EQ(asked.later_calls, 3);
  ASSERT_EQ(asked.stats.size(), given.stats.size());
  for (size_t k = 0; k < given.stats.size(); ++k) {
    SCOPED_TRACE("update " + std::to_string(k + 1));
    EXPECT_TRUE(asked.stats[k].target);
    EXPECT_EQ(asked.stats[k].loss, given.stats[k].loss);
    EXPECT_EQ(asked.stats[k].s_k, given.stats[k].s_k);
    EXPECT_EQ(asked.stats[k].delta_scale, given.stats[k].delta_scale);
    EXPECT_EQ(asked.stats[k].teacher_version_used, given.stats[k].teacher_version_used);
    EXPECT_EQ(MapsApart(asked.maps[k], given.maps[k]), 0.0);
  }
  for (const auto& [key, t] : given.student) {
    EXPECT_TRUE(at::equal(asked.student.at(key), t)) << key;
  }
  for (const auto& [key, t] : given.teacher) {
    EXPECT_TRUE(at::equal(asked.teacher.at(key), t)) << key;
  }
  // The teacher moved (the gate accepted or synced): the loop did test its EMA's order.
  EXPECT_GT(given.stats.back().teacher_version_used, 0);
}

TEST_F(StudentStepTest, ATeacherWorkGivesItsMapOnce) {
  ASSERT_OK_AND_ASSIGN(const AdaptationRun run, Run("colon3r"));
  ASSERT_OK_AND_ASSIGN(Teacher teacher, LoadTeacherWithState(run));
  TeacherScorer scorer = TeacherScorer::ForRun(run, "test");
  ASSERT_OK_AND_ASSIGN(TeacherWork work,
                       TeacherWork::Launch(FrozenForward(teacher.model, run), scorer, target_,
                                           run.device, TeacherStamps(4, 0, teacher.state),
                                           /*overlap=*/true));
  ASSERT_OK_AND_ASSIGN(const ReliabilityMap map, work.Map());
  EXPECT_EQ(map.update, 4);
  EXPECT_TRUE(map.usable);
  EXPECT_THAT(work.Map().status().message(), HasSubstr("called twice"));
}

TEST_F(StudentStepTest, CudaOverlappedTeacherTrainsAsTheTeacherInTurn) {
  // TeacherWork on the fork stream beside the source terms (COLON3R_OVERLAP_TEACHER) against the
  // teacher in turn, both with the CUDA graphs of run.cuda_graph_training (the teacher's forward
  // and reliability captured from the fork stream): the same maps (1e-5) and updates (update 1's
  // statistics within 1e-4 relative, later ones within 1e-3: AdamW's normalised steps, as in
  // CudaGraphTrainingStepsLikeEager), the teacher's EMA seen by the next update's prediction in
  // both.
  if (!CudaAvailable()) GTEST_SKIP() << "no CUDA device";
  const ExactConvolutionsScope exact;
  config::Colon3rConfig c = Config("colon3r");
  c.mutable_run()->set_device("cuda");
  c.mutable_run()->set_cuda_graph_training(true);
  ASSERT_OK_AND_ASSIGN(const AdaptationRun run, RunOf(c));
  const bool was = ReliabilityGraphsEnabled();
  SetReliabilityGraphs(true);
  const auto in_turn = TrainThreeUpdates(run, source_, target_, /*overlap=*/false, true);
  const auto overlapped = TrainThreeUpdates(run, source_, target_, /*overlap=*/true, true);
  SetReliabilityGraphs(was);
  ASSERT_OK(in_turn.status());
  ASSERT_OK(overlapped.status());
  const LoopOutcome& a = *in_turn;
  const LoopOutcome& b = *overlapped;
  for (size_t k = 0; k < a.stats.size(); ++k) {
    SCOPED_TRACE("update " + std::to_string(k + 1));
    const double bound = k == 0 ? 1e-4 : 1e-3;
    const auto near = [&](double x, double y) {
      return std::abs(x - y) <= bound * std::abs(y) + 1e-9;
    };
    const GateStats& x = b.stats[k];
    const GateStats& y = a.stats[k];
    EXPECT_TRUE(x.target);
    EXPECT_TRUE(near(x.loss, y.loss)) << x.loss << " vs " << y.loss;
    EXPECT_TRUE(near(x.l_cv, y.l_cv)) << x.l_cv << " vs " << y.l_cv;
    EXPECT_TRUE(near(x.s_k, y.s_k)) << x.s_k << " vs " << y.s_k;
    EXPECT_TRUE(near(x.delta_scale, y.delta_scale)) << x.delta_scale << " vs " << y.delta_scale;
    EXPECT_EQ(x.teacher_version_used, y.teacher_version_used);
    if (k == 0) {
      EXPECT_LE(MapsApart(b.maps[k], a.maps[k]), 1e-5);
    }
  }
  // (Not the tensors entry by entry: AdamW's normalised steps turn rounding-level differences of
  // near-zero gradient entries into steps of the learning rate; the first H100 run of this test
  // found lora_B entries 1e-4 apart after three updates, with every statistic within its bound.)
}

TEST(TeacherSwitchesDeathTest, StartAsTheEnvironmentSays) {
  // Both on by default since their GPU tests passed and they were measured (PERF.md, seventh
  // session): the reliability's graph and the teacher beside the source terms.
  GTEST_FLAG_SET(death_test_style, "threadsafe");
  const auto starts = [](const char* name, const char* value, bool (*enabled)()) {
    setenv(name, value, 1);
    std::exit(enabled() ? 1 : 2);
  };
  for (const auto& [name, enabled] :
       {std::pair{"COLON3R_CUDA_GRAPH_RELIABILITY", &ReliabilityGraphsEnabled},
        std::pair{"COLON3R_OVERLAP_TEACHER", &OverlapTeacherEnabled}}) {
    SCOPED_TRACE(name);
    EXPECT_EXIT(starts(name, "", enabled), ::testing::ExitedWithCode(1), "");
    EXPECT_EXIT(starts(name, "on", enabled), ::testing::ExitedWithCode(1), "");
    EXPECT_EXIT(starts(name, "0", enabled), ::testing::ExitedWithCode(2), "");
    EXPECT_DEATH(starts(name, "maybe", enabled), "expected on, off, 1 or 0");
  }
}

}  // namespace
}  // namespace colon3r::adaptation
