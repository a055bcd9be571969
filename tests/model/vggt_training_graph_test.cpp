// The training forward + backward as CUDA graphs (vggt_training_graph.hpp). The CUDA tests skip
// without a device (CI); the device tool runs them. A replay runs the kernels of the eager
// forward and backward on the same memory, so outputs equal eager within 1e-5 of their scale and
// gradients within 1e-4 of their largest entry (float32; the backward's atomics may sum in
// another order), on new inputs and after the trainable weights changed in place. The
// comparison runs with cuDNN's TF32 off (ExactConvolutionsScope): with it on, the first GPU run
// (2026-12-24, H200) saw the DPT heads' gradients, and LoRA's through them, differ by up to
// 5.8e-4 of their largest entry (TF32's rounding, where cuDNN picked another convolution
// algorithm for the capture) while the camera head's (cuBLAS, float32) and every output agreed.
#include <ATen/ATen.h>
#include <ATen/CPUGeneratorImpl.h>
#include <gtest/gtest.h>
#include <torch/csrc/autograd/autograd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include "colon3r/model/lora.hpp"
#include "colon3r/model/parameter_groups.hpp"
#include "colon3r/model/vggt.hpp"
#include "colon3r/model/vggt_config.hpp"
#include "colon3r/model/vggt_training_graph.hpp"
#include "colon3r/tensor/torch_compat.hpp"
#include "test_util.hpp"

namespace colon3r::model {
namespace {

using test_util::MaxRelativeError;
using test_util::MeanRelativeError;

// A `tiny` model with LoRA on its last two global blocks, frozen for adaptation, on `device`;
// lora_B nonzero so that every trainable tensor has a gradient.
std::shared_ptr<Vggt> AdaptedModel(at::Device device) {
  auto made = CreateVggt(*VggtConfig::FromPreset("tiny"), 3);
  EXPECT_TRUE(made.ok()) << made.status().message();
  std::shared_ptr<Vggt> m = *made;
  LoraOptions lora;
  lora.rank = 4;
  lora.alpha = 4;
  lora.last_global_blocks = 2;
  EXPECT_TRUE(ApplyLora(*m, lora, 11).ok());
  EXPECT_TRUE(FreezeForAdaptation(*m).ok());
  m->train();
  m->to(device);
  at::Generator g = at::detail::createCPUGenerator(5);
  c10::NoGradGuard no_grad;
  for (auto& item : m->named_parameters(true)) {
    if (item.key().find(kLoraBSuffix) != std::string::npos) {
      item.value().copy_(0.02 * at::randn(item.value().sizes(), g, at::kFloat));
    }
  }
  return m;
}

// A scalar of every differentiable output, with fixed random weights (the same for eager and
// replayed outputs).
at::Tensor ProbeLoss(const VggtOutput& out) {
  at::Tensor loss = at::zeros({}, out.depth.options());
  int64_t seed = 1;
  const auto term = [&](const at::Tensor& t) {
    at::Generator g = at::detail::createCPUGenerator(seed++);
    loss = loss + (t * at::randn(t.sizes(), g, at::kFloat).to(t.device())).sum();
  };
  term(out.depth);
  term(out.depth_conf);
  term(out.world_points);
  term(out.world_points_conf);
  for (const at::Tensor& p : out.pose_enc_list) term(p);
  return loss;
}

at::Tensor Images(const std::vector<int64_t>& shape, uint64_t seed) {
  at::Generator g = at::detail::createCPUGenerator(seed);
  return at::rand(shape, g, at::kFloat).to(at::kCUDA);
}

TEST(VggtTrainingGraph, RefusesACpuModel) {
  std::shared_ptr<Vggt> m = AdaptedModel(at::Device(at::kCPU));
  const auto graph = VggtTrainingGraph::Capture(m, {1, 2, 3, 28, 28}, {});
  ASSERT_FALSE(graph.ok());
  EXPECT_EQ(graph.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(graph.status().message().find("CUDA device"), std::string::npos);
}

class CudaTrainingGraph : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!CudaAvailable()) GTEST_SKIP() << "no CUDA device";
    model_ = AdaptedModel(at::Device(at::kCUDA));
  }
  std::shared_ptr<Vggt> model_;
};

TEST_F(CudaTrainingGraph, RefusesActivationCheckpointing) {
  VggtForwardOptions options;
  options.activation_checkpointing = true;
  const auto graph = VggtTrainingGraph::Capture(model_, {1, 2, 3, 28, 28}, options);
  ASSERT_FALSE(graph.ok());
  EXPECT_EQ(graph.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(graph.status().message().find("activation checkpointing"), std::string::npos);
}

TEST_F(CudaTrainingGraph, ReplayEqualsEagerOnNewInputsAndChangedWeights) {
  const ExactConvolutionsScope exact;  // before the capture: its algorithms are captured
  const std::vector<int64_t> shape = {2, 3, 3, 28, 42};
  auto graph = VggtTrainingGraph::Capture(model_, shape, {});
  ASSERT_TRUE(graph.ok()) << graph.status().message();
  const std::vector<at::Tensor>& trainable = (*graph)->trainable();
  ASSERT_FALSE(trainable.empty());
  for (uint64_t round = 0; round < 3; ++round) {
    SCOPED_TRACE("round " + std::to_string(round));
    const at::Tensor images = Images(shape, 100 + round);
    auto eager = model_->Forward(images, {});
    ASSERT_TRUE(eager.ok()) << eager.status().message();
    const auto eager_grads = torch::autograd::grad({ProbeLoss(*eager)}, trainable, {}, false, false,
                                                   /*allow_unused=*/true);
    auto replayed = (*graph)->Forward(images);
    ASSERT_TRUE(replayed.ok()) << replayed.status().message();
    ASSERT_TRUE(at::isfinite(eager->world_points).all().item<bool>());
    EXPECT_LE(MaxRelativeError(replayed->depth, eager->depth), 1e-5);
    EXPECT_LE(MaxRelativeError(replayed->world_points, eager->world_points), 1e-5);
    EXPECT_LE(MaxRelativeError(replayed->pose_enc, eager->pose_enc), 1e-5);
    ASSERT_TRUE(replayed->depth.requires_grad());
    const auto graph_grads = torch::autograd::grad({ProbeLoss(*replayed)}, trainable, {}, false,
                                                   false, /*allow_unused=*/true);
    ASSERT_EQ(graph_grads.size(), eager_grads.size());
    int64_t compared = 0;
    for (size_t i = 0; i < eager_grads.size(); ++i) {
      ASSERT_EQ(graph_grads[i].defined(), eager_grads[i].defined()) << "trainable " << i;
      if (!eager_grads[i].defined()) continue;
      EXPECT_LE(MaxRelativeError(graph_grads[i], eager_grads[i]), 1e-4) << "trainable " << i;
      ++compared;
    }
    EXPECT_EQ(compared, static_cast<int64_t>(trainable.size()));
    // An optimiser-like step in place (small: 0.05 made the tiny model's points overflow), which
    // the next replay must read.
    c10::NoGradGuard no_grad;
    for (size_t i = 0; i < trainable.size(); ++i) trainable[i].sub_(1e-3 * eager_grads[i].sign());
  }
}

TEST_F(CudaTrainingGraph, BackwardOfAnOverwrittenReplayThrowsAndNoGradReplaysAreDetached) {
  const std::vector<int64_t> shape = {1, 2, 3, 28, 28};
  auto graph = VggtTrainingGraph::Capture(model_, shape, {});
  ASSERT_TRUE(graph.ok()) << graph.status().message();
  auto first = (*graph)->Forward(Images(shape, 1));
  ASSERT_TRUE(first.ok());
  const at::Tensor first_loss = ProbeLoss(*first);
  auto second = (*graph)->Forward(Images(shape, 2));
  ASSERT_TRUE(second.ok());
  try {
    first_loss.backward();
    ADD_FAILURE() << "the backward of an overwritten replay ran";
  } catch (const c10::Error& e) {
    EXPECT_NE(std::string(e.what_without_backtrace()).find("overwrote"), std::string::npos)
        << e.what_without_backtrace();
  }
  c10::NoGradGuard no_grad;
  auto evaluation = (*graph)->Forward(Images(shape, 3));
  ASSERT_TRUE(evaluation.ok());
  EXPECT_FALSE(evaluation->depth.requires_grad());
  auto wrong = (*graph)->Forward(Images({1, 3, 3, 28, 28}, 4));
  ASSERT_FALSE(wrong.ok());
  EXPECT_NE(wrong.status().message().find("captured for"), std::string::npos);
}

// Every differentiable output of `out` within `out_bound` of `ref`'s scale and every gradient
// within `grad_bound` of its largest entry (MaxRelativeError); a gradient defined in one run only
// fails.
void ExpectNear(const VggtOutput& out, const std::vector<at::Tensor>& grads, const VggtOutput& ref,
                const std::vector<at::Tensor>& ref_grads, double out_bound, double grad_bound) {
  EXPECT_LE(MaxRelativeError(out.depth, ref.depth), out_bound);
  EXPECT_LE(MaxRelativeError(out.depth_conf, ref.depth_conf), out_bound);
  EXPECT_LE(MaxRelativeError(out.world_points, ref.world_points), out_bound);
  EXPECT_LE(MaxRelativeError(out.world_points_conf, ref.world_points_conf), out_bound);
  EXPECT_LE(MaxRelativeError(out.pose_enc, ref.pose_enc), out_bound);
  ASSERT_EQ(grads.size(), ref_grads.size());
  for (size_t i = 0; i < grads.size(); ++i) {
    ASSERT_EQ(grads[i].defined(), ref_grads[i].defined()) << "trainable " << i;
    if (!grads[i].defined()) continue;
    EXPECT_LE(MaxRelativeError(grads[i], ref_grads[i]), grad_bound) << "trainable " << i;
  }
}

// The heads on side streams with autograd on (COLON3R_CONCURRENT_TRAINING_HEADS): the forward
// and the backward, eager and graph-replayed, in float32 and under the official bf16 autocast,
// against the serial order on the same weights and inputs over three rounds of in-place steps.
// The same kernels in another order, so the replay bounds above (outputs 1e-5 of their scale,
// gradients 1e-4 of their largest entry: the backward's atomics, e.g. the upsampling's, may sum
// in another order); a missing stream join or a reused block shows as errors of order one.
TEST_F(CudaTrainingGraph, ConcurrentTrainingHeadsEqualTheSerialOrder) {
  const ExactConvolutionsScope exact;
  struct Restore {  // the process-wide switches as they were, also after a failed assertion
    bool heads = ConcurrentHeadsEnabled();
    bool training = ConcurrentTrainingHeadsEnabled();
    ~Restore() {
      SetConcurrentHeads(heads);
      SetConcurrentTrainingHeads(training);
    }
  } restore;
  SetConcurrentHeads(true);
  const std::vector<int64_t> shape = {2, 3, 3, 28, 42};
  VggtForwardOptions autocast;
  autocast.autocast_dtype = at::kBFloat16;
  const std::vector<std::pair<const char*, VggtForwardOptions>> precisions = {{"f32", {}},
                                                                              {"bf16", autocast}};
  std::vector<std::unique_ptr<VggtTrainingGraph>> graphs;
  SetConcurrentTrainingHeads(true);
  for (const auto& [name, options] : precisions) {  // captured first (see the bf16-heads test)
    auto graph = VggtTrainingGraph::Capture(model_, shape, options);
    ASSERT_TRUE(graph.ok()) << name << ": " << graph.status().message();
    graphs.push_back(std::move(*graph));
  }
  const std::vector<at::Tensor>& trainable = graphs.front()->trainable();
  const auto gradients = [&](const VggtOutput& out) {
    return Gradients({ProbeLoss(out)}, trainable);
  };
  for (uint64_t round = 0; round < 3; ++round) {
    for (size_t p = 0; p < precisions.size(); ++p) {
      SCOPED_TRACE(std::string(precisions[p].first) + ", round " + std::to_string(round));
      const at::Tensor images = Images(shape, 200 + round);
      SetConcurrentTrainingHeads(false);
      auto serial = model_->Forward(images, precisions[p].second);
      ASSERT_TRUE(serial.ok()) << serial.status().message();
      const std::vector<at::Tensor> serial_grads = gradients(*serial);
      SetConcurrentTrainingHeads(true);
      auto concurrent = model_->Forward(images, precisions[p].second);
      ASSERT_TRUE(concurrent.ok()) << concurrent.status().message();
      ASSERT_TRUE(at::isfinite(concurrent->depth).all().item<bool>());
      // bf16: a backward atomic summed in another order can flip one bf16 rounding (2^-8) of an
      // intermediate (an H100 run: 6.4e-4 in LoRA's gradient, where three runs before stayed
      // within 1e-4); a missing join or a reused block is still orders of magnitude more.
      const double grad_bound = p == 0 ? 1e-4 : 5e-3;
      ExpectNear(*concurrent, gradients(*concurrent), *serial, serial_grads, 1e-5, grad_bound);
      auto replayed = graphs[p]->Forward(images);
      ASSERT_TRUE(replayed.ok()) << replayed.status().message();
      ExpectNear(*replayed, gradients(*replayed), *serial, serial_grads, 1e-5, grad_bound);
      if (p + 1 == precisions.size()) {  // a step in place, which the next round must read
        c10::NoGradGuard no_grad;
        for (size_t i = 0; i < trainable.size(); ++i) {
          if (serial_grads[i].defined()) trainable[i].sub_(1e-3 * serial_grads[i].sign());
        }
      }
    }
  }
}

// The whole gradient (every trainable tensor's, concatenated) against the float32 one:
// ||g - g_ref|| / ||g_ref||.
double GradientError(const std::vector<at::Tensor>& grads,
                     const std::vector<at::Tensor>& reference) {
  double diff = 0, norm = 0;
  for (size_t i = 0; i < grads.size(); ++i) {
    const at::Tensor r = reference[i].to(at::kDouble);
    diff += (grads[i].to(at::kDouble) - r).pow(2).sum().item<double>();
    norm += r.pow(2).sum().item<double>();
  }
  return std::sqrt(diff / std::max(norm, 1e-300));
}

// run.precision "bf16-heads" (the DPT heads under autocast too) against float32 on the same
// weights and inputs, eager and graph-replayed, next to the official mixed precision (heads
// float32). Bound: the whole gradient within 4x the official autocast's error of float32, or 3 %
// of its norm (bf16 keeps 8 bits: ~0.4 % per rounding, a few dozen roundings deep), each tensor's
// gradient within 4x the official autocast's error of that tensor or 10 % of its largest entry,
// and the outputs within the inference bound of bf16-heads (vggt_precision_test: depth 2x the
// official error or 1e-3, and 5 %). Except, as measured on an H100 (PERF.md, 2026-12-24 and -25:
// the same four tensors in three calls), in the heads' coarse fusion blocks (scratch.refinenet3 /
// refinenet4), whose gradients were 13-31 % off where the official autocast is 3-5 % off: that
// finding is why bf16-heads is a speed option and not VGGT's numerics (README; the student logs a
// warning). There the test holds them below 50 % of their largest entry, so that the deviation
// cannot grow unseen, and asserts that it is confined to those blocks.
TEST_F(CudaTrainingGraph, Bf16HeadsGradientsStayNearTheOfficialAutocastOutsideTheCoarseFusion) {
  const ExactConvolutionsScope exact;  // the float32 reference without TF32
  const std::vector<int64_t> shape = {2, 3, 3, 28, 42};
  const at::Tensor images = Images(shape, 7);
  std::vector<at::Tensor> trainable;
  std::vector<std::string> names;
  for (const auto& item : model_->named_parameters(true)) {
    if (!item.value().requires_grad()) continue;
    trainable.push_back(item.value());
    names.push_back(item.key());
  }
  struct Run {
    VggtOutput out;
    std::vector<at::Tensor> grads;
  };
  const auto gradients = [&](const VggtOutput& out) {
    auto g = torch::autograd::grad({ProbeLoss(out)}, trainable, {}, false, false, true);
    for (size_t i = 0; i < g.size(); ++i) {
      if (!g[i].defined()) g[i] = at::zeros_like(trainable[i]);
    }
    return g;
  };
  const auto eager = [&](const VggtForwardOptions& options) {
    auto out = model_->Forward(images, options);
    EXPECT_TRUE(out.ok()) << out.status().message();
    return Run{*out, gradients(*out)};
  };
  VggtForwardOptions official;
  official.autocast_dtype = at::kBFloat16;
  VggtForwardOptions heads = official;
  heads.autocast_dpt_heads = true;
  // Captured before the eager runs: their outputs keep autograd graphs alive whose leaves'
  // AccumulateGrad nodes sit on the default stream, which a capture on its side stream may not
  // wait on (the first H100 run of this test failed so: cudaErrorStreamCaptureImplicit).
  auto graph = VggtTrainingGraph::Capture(model_, shape, heads);
  ASSERT_TRUE(graph.ok()) << graph.status().message();
  const Run reference = eager({});
  const Run autocast = eager(official);
  const Run bf16_heads = eager(heads);
  auto replayed_out = (*graph)->Forward(images);
  ASSERT_TRUE(replayed_out.ok()) << replayed_out.status().message();
  const Run replayed{*replayed_out, gradients(*replayed_out)};

  const double official_grad = GradientError(autocast.grads, reference.grads);
  const double official_depth = MeanRelativeError(autocast.out.depth, reference.out.depth);
  for (const Run* run : {&bf16_heads, &replayed}) {
    SCOPED_TRACE(run == &replayed ? "graph-replayed" : "eager");
    EXPECT_EQ(run->out.depth.scalar_type(), at::kFloat);
    EXPECT_EQ(run->out.world_points_conf.scalar_type(), at::kFloat);
    const double grad = GradientError(run->grads, reference.grads);
    const double depth = MeanRelativeError(run->out.depth, reference.out.depth);
    std::printf("bf16-heads (%s): gradient error %.4g (official autocast %.4g), depth %.4g "
                "(official %.4g)\n",
                run == &replayed ? "replayed" : "eager", grad, official_grad, depth,
                official_depth);
    EXPECT_LE(grad, std::max(4.0 * official_grad, 0.03));
    EXPECT_LE(depth, std::max(2.0 * official_depth, 1e-3));
    EXPECT_LE(depth, 0.05);
    EXPECT_LE(MaxRelativeError(run->out.pose_enc, reference.out.pose_enc), 0.05);
    // Per tensor, against what the official autocast itself is off by there (the first H100 run
    // of this test: 47 of the tensors off by more than 10 % of their largest entry, at most
    // 37.5 %, while the whole gradient was 1.5 % off; the official's per-tensor errors were not
    // measured then): within 4 x the official's error of that tensor, or 10 %; in the coarse
    // fusion blocks below 50 %. The five worst ratios are printed.
    std::vector<std::pair<double, size_t>> ratios;
    for (size_t i = 0; i < trainable.size(); ++i) {
      const double mine = MaxRelativeError(run->grads[i], reference.grads[i]);
      const double official = MaxRelativeError(autocast.grads[i], reference.grads[i]);
      const bool coarse = names[i].find("scratch.refinenet3.") != std::string::npos ||
                          names[i].find("scratch.refinenet4.") != std::string::npos;
      EXPECT_LE(mine, coarse ? 0.5 : std::max(4.0 * official, 0.1))
          << names[i] << " (official autocast " << official << ")";
      ratios.emplace_back(mine / std::max(official, 1e-12), i);
    }
    std::sort(ratios.rbegin(), ratios.rend());
    for (size_t r = 0; r < std::min<size_t>(5, ratios.size()); ++r) {
      const size_t i = ratios[r].second;
      std::printf("  trainable %zu %s: %.4g (official %.4g)\n", i, names[i].c_str(),
                  MaxRelativeError(run->grads[i], reference.grads[i]),
                  MaxRelativeError(autocast.grads[i], reference.grads[i]));
    }
  }
}

}  // namespace
}  // namespace colon3r::model
