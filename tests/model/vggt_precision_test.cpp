// Inference precisions and the CUDA-graph forward (vggt.hpp, vggt_graph.hpp). The CUDA tests
// skip without a device (CI); the device tool runs them. Bound for the bf16 paths: no worse than
// twice the error of the official inference (bf16 autocast, heads float32) on the same weights
// and input, and below an absolute 5 % mean relative depth error; the float32 forward of the
// same weights is the reference of both. A replayed graph runs the kernels of the eager forward
// on the same memory: equal to eager up to 1e-5 of the output's scale. The fused q/k norm + RoPE
// kernel equals the operator path within 1e-5 relative in float32 (same arithmetic, another
// summation order) and, in bf16 and fp16, is no further from the float32 path than the operator
// path is (mean error, times 1.25 for the rounding of the SDPA / proj after it).
#include <ATen/ATen.h>
#include <ATen/CPUGeneratorImpl.h>
#include <c10/core/GradMode.h>
#include <gtest/gtest.h>

#include <array>
#include <cstdlib>
#include <memory>
#include <string>
#include <tuple>
#include <vector>

#include "colon3r/model/dpt_head.hpp"
#include "colon3r/model/layers.hpp"
#include "colon3r/model/vggt.hpp"
#include "colon3r/model/vggt_config.hpp"
#include "colon3r/model/vggt_graph.hpp"
#include "colon3r/tensor/torch_compat.hpp"
#include "test_util.hpp"

namespace colon3r::model {
namespace {

using test_util::MaxRelativeError;
using test_util::MeanRelativeError;

std::shared_ptr<Vggt> SmallModel(at::Device device) {
  auto made = CreateVggt(*VggtConfig::FromPreset("small"), 7);
  EXPECT_TRUE(made.ok()) << made.status().message();
  (*made)->eval();
  (*made)->to(device);
  return *made;
}

at::Tensor RandomImages(int64_t frames, int64_t height, int64_t width, at::Device device) {
  at::Generator generator = at::detail::createCPUGenerator(frames * 1000 + height);
  return at::rand({1, frames, 3, height, width}, generator, at::kFloat).to(device);
}

// The model's bf16-heads forward against its float32 forward under the attention backend set
// now: within the bound of the other backends. Leaves `options` at bf16-heads; `depth` is the
// bf16-heads depth.
void ExpectBf16HeadsWithinBound(Vggt& model, const at::Tensor& images, VggtForwardOptions* options,
                                at::Tensor* depth) {
  auto reference = model.Forward(images, *options);
  ASSERT_TRUE(reference.ok()) << reference.status().message();
  ASSERT_TRUE(model.SetInferencePrecision(InferencePrecision::kBf16Heads, options).ok());
  auto fast = model.Forward(images, *options);
  ASSERT_TRUE(fast.ok()) << fast.status().message();
  EXPECT_LE(MeanRelativeError(fast->depth, reference->depth), 0.05);
  EXPECT_LE(MaxRelativeError(fast->pose_enc, reference->pose_enc), 0.05);
  *depth = fast->depth;
}

TEST(InferencePrecision, NamesRoundTripAndUnknownIsRefused) {
  for (InferencePrecision p : {InferencePrecision::kFloat32, InferencePrecision::kAutocastBf16,
                               InferencePrecision::kBf16, InferencePrecision::kBf16Heads}) {
    auto parsed = ParseInferencePrecision(InferencePrecisionName(p));
    ASSERT_TRUE(parsed.ok());
    EXPECT_EQ(*parsed, p);
  }
  const auto bad = ParseInferencePrecision("fp8");
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("expected f32, autocast, bf16 or bf16-heads"),
            std::string::npos);
}

TEST(InferencePrecision, ReducedPrecisionsNeedCudaAndLeaveACpuModelUnchanged) {
  auto model = CreateVggt(*VggtConfig::FromPreset("tiny"), 1);
  ASSERT_TRUE(model.ok());
  VggtForwardOptions options;
  EXPECT_TRUE((*model)->SetInferencePrecision(InferencePrecision::kFloat32, &options).ok());
  EXPECT_FALSE(options.autocast_dtype.has_value());
  const Status s = (*model)->SetInferencePrecision(InferencePrecision::kBf16, &options);
  EXPECT_EQ(s.code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(s.message().find("needs the model on CUDA"), std::string::npos);
  EXPECT_EQ((*model)->dtype(), at::kFloat);
}

// A process switch's start value comes from its variable, read on first use: each case runs in
// a re-executed child, where nothing has read it yet. Unset: `unset`; on / 1: on; off / 0: off;
// any other value dies naming the variable and what it expects.
void ExpectSwitchStartsAsTheEnvironmentSays(const char* variable, bool (*enabled)(), bool unset) {
  GTEST_FLAG_SET(death_test_style, "threadsafe");
  auto starts = [&](const char* value) {
    setenv(variable, value, 1);
    std::exit(enabled() ? 1 : 2);
  };
  EXPECT_EXIT(starts(""), ::testing::ExitedWithCode(unset ? 1 : 2), "");
  EXPECT_EXIT(starts("on"), ::testing::ExitedWithCode(1), "");
  EXPECT_EXIT(starts("1"), ::testing::ExitedWithCode(1), "");
  EXPECT_EXIT(starts("off"), ::testing::ExitedWithCode(2), "");
  EXPECT_EXIT(starts("0"), ::testing::ExitedWithCode(2), "");
  EXPECT_DEATH(starts("maybe"),
               std::string(variable) + "=\"maybe\": expected on, off, 1 or 0");
}

// COLON3R_CUDNN_BENCHMARK sets cuDNN's benchmark flag (off when unset, LibTorch's default); each
// case in a re-executed child, where the switch has not been read yet.
TEST(CudnnBenchmarkSwitchDeathTest, SetsTheFlagAsTheEnvironmentSays) {
  GTEST_FLAG_SET(death_test_style, "threadsafe");
  auto starts = [](const char* value) {
    setenv("COLON3R_CUDNN_BENCHMARK", value, 1);
    const bool set = ApplyCudnnBenchmarkSwitch();
    std::exit(set == CudnnBenchmarkEnabled() ? (set ? 1 : 2) : 3);
  };
  EXPECT_EXIT(starts(""), ::testing::ExitedWithCode(2), "");
  EXPECT_EXIT(starts("on"), ::testing::ExitedWithCode(1), "");
  EXPECT_EXIT(starts("1"), ::testing::ExitedWithCode(1), "");
  EXPECT_EXIT(starts("off"), ::testing::ExitedWithCode(2), "");
  EXPECT_DEATH(starts("fast"), "COLON3R_CUDNN_BENCHMARK=\"fast\": expected on, off, 1 or 0");
}

TEST(VggtGraph, RefusesACpuModel) {
  auto model = CreateVggt(*VggtConfig::FromPreset("tiny"), 1);
  ASSERT_TRUE(model.ok());
  const auto graph = VggtGraph::Capture(*model, {1, 2, 3, 28, 28}, {});
  ASSERT_FALSE(graph.ok());
  EXPECT_EQ(graph.status().code(), StatusCode::kFailedPrecondition);
}

// A `small` model on CUDA with fused attention, and the shape of the parameter; skipped without
// a CUDA device.
class CudaPrecision : public ::testing::TestWithParam<std::tuple<int64_t, int64_t, int64_t>> {
 protected:
  void SetUp() override {
    if (!CudaAvailable()) GTEST_SKIP() << "no CUDA device";
    std::tie(frames_, height_, width_) = GetParam();
    ASSERT_TRUE(SetAttentionBackend(AttentionBackend::kFlashOrEfficient).ok());
    model_ = SmallModel(at::Device(at::kCUDA));
  }

  at::Tensor Images(int64_t frames, int64_t seed_frames) const {
    return RandomImages(seed_frames, height_, width_, at::Device(at::kCUDA)).slice(1, 0, frames)
        .contiguous();
  }

  int64_t frames_ = 0, height_ = 0, width_ = 0;
  std::shared_ptr<Vggt> model_;
};

TEST_P(CudaPrecision, Bf16PathsStayWithinTheOfficialAutocastError) {
  Vggt* model = model_.get();
  const at::Tensor images = Images(frames_, frames_);
  c10::NoGradGuard no_grad;

  VggtForwardOptions options;
  auto reference = model->Forward(images, options);
  ASSERT_TRUE(reference.ok()) << reference.status().message();
  ASSERT_TRUE(model->SetInferencePrecision(InferencePrecision::kAutocastBf16, &options).ok());
  auto official = model->Forward(images, options);
  ASSERT_TRUE(official.ok()) << official.status().message();
  const double official_depth = MeanRelativeError(official->depth, reference->depth);
  const double official_points = MaxRelativeError(official->world_points, reference->world_points);

  for (InferencePrecision p : {InferencePrecision::kBf16, InferencePrecision::kBf16Heads}) {
    SCOPED_TRACE(InferencePrecisionName(p));
    ASSERT_TRUE(model->SetInferencePrecision(p, &options).ok());
    EXPECT_FALSE(options.autocast_dtype.has_value());
    auto fast = model->Forward(images, options);
    ASSERT_TRUE(fast.ok()) << fast.status().message();
    EXPECT_EQ(fast->depth.scalar_type(), at::kFloat);
    EXPECT_EQ(fast->world_points.scalar_type(), at::kFloat);
    const double depth = MeanRelativeError(fast->depth, reference->depth);
    const double points = MaxRelativeError(fast->world_points, reference->world_points);
    EXPECT_LE(depth, std::max(2.0 * official_depth, 1e-3)) << "official " << official_depth;
    EXPECT_LE(depth, 0.05);
    EXPECT_LE(points, std::max(2.0 * official_points, 1e-2)) << "official " << official_points;
    EXPECT_LE(MaxRelativeError(fast->pose_enc, reference->pose_enc), 0.05);
  }
  // Casts are one-way.
  const Status back = model->SetInferencePrecision(InferencePrecision::kFloat32, &options);
  EXPECT_EQ(back.code(), StatusCode::kFailedPrecondition);
}

// A graph's replay against the eager forward of the same inputs and weights: the same kernels,
// 1e-5 relative.
void ExpectReplayEqualsEager(const VggtOutput& replayed, const VggtOutput& eager) {
  EXPECT_LE(MaxRelativeError(replayed.depth, eager.depth), 1e-5);
  EXPECT_LE(MaxRelativeError(replayed.world_points, eager.world_points), 1e-5);
  EXPECT_LE(MaxRelativeError(replayed.pose_enc, eager.pose_enc), 1e-5);
}

TEST_P(CudaPrecision, GraphReplayEqualsEagerAndFollowsNewInputs) {
  c10::NoGradGuard no_grad;
  VggtForwardOptions options;
  ASSERT_TRUE(model_->SetInferencePrecision(InferencePrecision::kBf16, &options).ok());
  auto graph = VggtGraph::Capture(model_, {1, frames_, 3, height_, width_}, options);
  ASSERT_TRUE(graph.ok()) << graph.status().message();
  for (int64_t round = 0; round < 2; ++round) {
    const at::Tensor images = Images(frames_, frames_ + round * 17);
    auto eager = model_->Forward(images, options);
    ASSERT_TRUE(eager.ok());
    auto replayed = (*graph)->Run(images);
    ASSERT_TRUE(replayed.ok()) << replayed.status().message();
    ExpectReplayEqualsEager(*replayed, *eager);
  }
  const auto wrong = (*graph)->Run(Images(frames_ + 1, frames_ + 1));
  EXPECT_EQ(wrong.status().code(), StatusCode::kInvalidArgument);
}

TEST_P(CudaPrecision, GraphOfAFrozenModelUnderAutocastEqualsEagerAndSeesWeightsChangedInPlace) {
  // The teacher's case (adaptation::FrozenForward): official bf16 autocast, weights that the EMA
  // step changes in place between replays. cuDNN's TF32 off for both paths (the float32 heads:
  // the capture may pick another TF32 algorithm).
  const ExactConvolutionsScope exact;
  c10::NoGradGuard no_grad;
  VggtForwardOptions options;
  ASSERT_TRUE(model_->SetInferencePrecision(InferencePrecision::kAutocastBf16, &options).ok());
  const std::vector<int64_t> shape = {1, frames_, 3, height_, width_};
  const auto trainable = VggtGraph::Capture(model_, shape, options);
  ASSERT_FALSE(trainable.ok());
  EXPECT_EQ(trainable.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(trainable.status().message().find("trainable"), std::string::npos);
  for (at::Tensor& p : model_->parameters()) p.requires_grad_(false);
  auto graph = VggtGraph::Capture(model_, shape, options);
  ASSERT_TRUE(graph.ok()) << graph.status().message();
  at::Tensor before;
  for (int64_t round = 0; round < 2; ++round) {
    SCOPED_TRACE("round " + std::to_string(round));
    if (round == 1) {
      for (auto& item : model_->named_parameters()) {
        if (item.key().rfind("depth_head.", 0) == 0) item.value().mul_(1.1);
      }
    }
    const at::Tensor images = Images(frames_, frames_);
    auto eager = model_->Forward(images, options);
    ASSERT_TRUE(eager.ok());
    auto replayed = (*graph)->Run(images);
    ASSERT_TRUE(replayed.ok()) << replayed.status().message();
    ExpectReplayEqualsEager(*replayed, *eager);
    if (round == 0) before = replayed->depth.clone();
  }
  // The replay read the changed weights: the depth moved (same images).
  EXPECT_GT(MeanRelativeError((*graph)->Run(Images(frames_, frames_))->depth, before), 1e-3);
}

// One attention layer with QK-norm and RoPE: batch, tokens, heads, head_dim, and whether the
// RoPE positions are one table broadcast over the batch (the aggregator's case) or one per
// batch element.
class FusedQkNormRopeTest
    : public ::testing::TestWithParam<std::tuple<int64_t, int64_t, int64_t, int64_t, bool>> {
 protected:
  void SetUp() override {
    if (!CudaAvailable()) GTEST_SKIP() << "no CUDA device";
    ASSERT_TRUE(SetAttentionBackend(AttentionBackend::kAll).ok());
  }
  // Back to what the process started with (COLON3R_FUSED_QK_NORM_ROPE may have switched it off).
  void TearDown() override {
    SetFusedQkNormRope(enabled_at_start_);
    SetQkNormRopeVectorised(vectorised_at_start_);
  }

  const bool enabled_at_start_ = FusedQkNormRopeEnabled();
  const bool vectorised_at_start_ = QkNormRopeVectorisedEnabled();
};

TEST(FusedQkNormRopeSwitchDeathTest, StartsAsTheEnvironmentSays) {
  // on since measured
  ExpectSwitchStartsAsTheEnvironmentSays("COLON3R_FUSED_QK_NORM_ROPE",
                                         &FusedQkNormRopeEnabled, /*unset=*/true);
}

TEST(FusedQkNormRopeSwitchDeathTest, VectorisedStartsAsTheEnvironmentSays) {
  // on since measured
  ExpectSwitchStartsAsTheEnvironmentSays("COLON3R_QK_NORM_ROPE_VECTORISED",
                                         &QkNormRopeVectorisedEnabled, /*unset=*/true);
}

TEST_P(FusedQkNormRopeTest, EqualsTheOperatorPath) {
  const auto [batch, tokens, heads, head_dim, broadcast] = GetParam();
  const int64_t dim = heads * head_dim;
  const at::Device cuda(at::kCUDA);
  at::Generator generator = at::detail::createCPUGenerator(tokens * 31 + head_dim);
  Attention reference(dim, heads, /*qk_norm=*/true, at::TensorOptions(at::kFloat));
  ResetAllParameters(reference, 5);
  {
    // Norm affine terms away from (1, 0), so that a swapped or ignored parameter shows.
    c10::NoGradGuard no_grad;
    for (auto& p : reference.named_parameters()) {
      if (p.key().find("norm") != std::string::npos) {
        p.value().copy_(at::randn(p.value().sizes(), generator, at::kFloat) * 0.5 + 1.0);
      }
    }
  }
  reference.to(cuda);
  const int64_t side = 12;
  const at::Tensor positions =
      at::randint(0, side + 1, {broadcast ? 1 : batch, tokens, 2}, generator, at::kLong).to(cuda);
  const at::Tensor x = at::randn({batch, tokens, dim}, generator, at::kFloat).to(cuda);
  c10::NoGradGuard no_grad;

  auto run = [&](at::ScalarType type, bool fused) {
    Attention layer(dim, heads, true, at::TensorOptions(at::kFloat));
    auto from = reference.named_parameters();
    for (auto& p : layer.named_parameters()) p.value().copy_(from[p.key()].cpu());
    layer.to(cuda, type);
    const Rope2D rope(positions, head_dim, type, 100.0, side + 1);
    SetFusedQkNormRope(fused);
    return layer.Forward(x.to(type), &rope).to(at::kFloat);
  };
  const at::Tensor exact = run(at::kFloat, false);
  // Mean absolute error over the mean magnitude: the max of a bf16 error is one element's luck.
  auto error = [&](const at::Tensor& a) {
    return ((a - exact).abs().mean() / exact.abs().mean()).item<double>();
  };
  // Both kernels (the vectorised one falls back to the warp-per-row one where it does not apply,
  // e.g. head_dim 100).
  for (const bool vectorised : {true, false}) {
    SCOPED_TRACE(vectorised ? "vectorised kernel" : "warp-per-row kernel");
    SetQkNormRopeVectorised(vectorised);
    const at::Tensor fused32 = run(at::kFloat, true);
    EXPECT_LE(MaxRelativeError(fused32, exact), 1e-5);
    for (const at::ScalarType type : {at::kBFloat16, at::kHalf}) {
      SCOPED_TRACE(c10::toString(type));
      const double operators = error(run(type, false));
      const double fused = error(run(type, true));
      EXPECT_LE(fused, 1.25 * operators + 1e-3) << "operator path " << operators;
    }
  }
}

// With autograd on (the student's step) the operator path runs: the gradient reaches the norms.
TEST_P(FusedQkNormRopeTest, LeavesTrainingToTheOperatorPath) {
  const auto [batch, tokens, heads, head_dim, broadcast] = GetParam();
  const int64_t dim = heads * head_dim;
  const at::Device cuda(at::kCUDA);
  Attention layer(dim, heads, true, at::TensorOptions(at::kFloat));
  ResetAllParameters(layer, 5);
  layer.to(cuda);
  const at::Tensor positions = at::zeros({broadcast ? 1 : batch, tokens, 2}, at::kLong).to(cuda);
  const Rope2D rope(positions, head_dim, at::kFloat, 100.0, 1);
  SetFusedQkNormRope(true);
  const at::Tensor x = at::randn({batch, tokens, dim}).to(cuda);
  layer.Forward(x, &rope).square().sum().backward();
  for (const auto& p : layer.named_parameters()) {
    if (p.key().find("q_norm") == std::string::npos) continue;
    ASSERT_TRUE(p.value().grad().defined()) << p.key();
    EXPECT_GT(p.value().grad().abs().sum().item<double>(), 0.0) << p.key();
  }
}

INSTANTIATE_TEST_SUITE_P(Shapes, FusedQkNormRopeTest,
                         ::testing::Values(std::make_tuple(2, 37, 4, 64, true),
                                           std::make_tuple(3, 21, 2, 64, false),
                                           std::make_tuple(1, 700, 16, 64, true),
                                           std::make_tuple(2, 50, 3, 32, false),
                                           std::make_tuple(1, 9, 1, 100, true),
                                           std::make_tuple(2, 1374, 16, 64, true)));

// cuDNN's fused attention has bf16 / fp16 kernels only; under kCudnn a float32 call (VGGT's
// camera trunk outside autocast, every call of a float32 model) takes memory-efficient attention
// for that call, and the choice stays cuDNN for the next bf16 one.
TEST(CudaAttention, CudnnBackendTakesBf16AndFloat32Calls) {
  if (!CudaAvailable()) GTEST_SKIP() << "no CUDA device";
  const at::Device cuda(at::kCUDA);
  at::Generator generator = at::detail::createCPUGenerator(77);
  auto input = [&] { return at::randn({2, 4, 300, 64}, generator, at::kFloat).to(cuda); };
  const at::Tensor q = input(), k = input(), v = input();
  ASSERT_TRUE(SetAttentionBackend(AttentionBackend::kMath).ok());
  const at::Tensor exact = ScaledDotProductAttention(q, k, v);
  ASSERT_TRUE(SetAttentionBackend(AttentionBackend::kCudnn).ok());
  for (int round = 0; round < 2; ++round) {
    SCOPED_TRACE(round);
    const at::Tensor f32 = ScaledDotProductAttention(q, k, v);
    EXPECT_EQ(f32.scalar_type(), at::kFloat);
    EXPECT_LE(MaxRelativeError(f32, exact), 1e-4);
    const at::Tensor bf16 = ScaledDotProductAttention(q.to(at::kBFloat16), k.to(at::kBFloat16),
                                                      v.to(at::kBFloat16));
    EXPECT_LE(MeanRelativeError(bf16.to(at::kFloat), exact), 0.05);
  }
  // The whole model under kCudnn: the bf16 path within the bound of the other backends.
  const std::shared_ptr<Vggt> model = SmallModel(cuda);
  const at::Tensor images = RandomImages(4, 224, 224, cuda);
  c10::NoGradGuard no_grad;
  VggtForwardOptions options;
  at::Tensor depth;
  ExpectBf16HeadsWithinBound(*model, images, &options, &depth);
  ASSERT_TRUE(SetAttentionBackend(AttentionBackend::kAll).ok());
}

// kAuto is accepted by every LibTorch (1.13: the plain formula) and on the CPU computes what the
// reference kernel does; "auto" names it.
TEST(AttentionBackendAuto, ParsesAndMatchesTheMathKernelOnTheCpu) {
  auto parsed = ParseAttentionBackend("auto");
  ASSERT_TRUE(parsed.ok()) << parsed.status().message();
  EXPECT_EQ(*parsed, AttentionBackend::kAuto);
  EXPECT_STREQ(AttentionBackendName(AttentionBackend::kAuto), "auto");
  const auto bad = ParseAttentionBackend("fastest");
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("cudnn or auto"), std::string::npos);
  at::Generator generator = at::detail::createCPUGenerator(78);
  auto input = [&] { return at::randn({2, 3, 50, 32}, generator, at::kFloat); };
  const at::Tensor q = input(), k = input(), v = input();
  ASSERT_TRUE(SetAttentionBackend(AttentionBackend::kMath).ok());
  const at::Tensor exact = ScaledDotProductAttention(q, k, v);
  ASSERT_TRUE(SetAttentionBackend(AttentionBackend::kAuto).ok());
  EXPECT_LE(MaxRelativeError(ScaledDotProductAttention(q, k, v), exact), 1e-5);
  ASSERT_TRUE(SetAttentionBackend(AttentionBackend::kAll).ok());
}

// kAuto on the GPU: float32 and bf16 calls interleaved (the flags follow each call's dtype, and a
// switch to another backend and back re-applies them), then the whole bf16-heads model, eager and
// graph-replayed, within the bound of the other backends.
TEST(CudaAttention, AutoBackendFollowsEachCallsDtype) {
  if (!CudaAvailable()) GTEST_SKIP() << "no CUDA device";
  const at::Device cuda(at::kCUDA);
  at::Generator generator = at::detail::createCPUGenerator(79);
  auto input = [&] { return at::randn({2, 4, 300, 64}, generator, at::kFloat).to(cuda); };
  const at::Tensor q = input(), k = input(), v = input();
  ASSERT_TRUE(SetAttentionBackend(AttentionBackend::kMath).ok());
  const at::Tensor exact = ScaledDotProductAttention(q, k, v);
  const at::Tensor qb = q.to(at::kBFloat16), kb = k.to(at::kBFloat16), vb = v.to(at::kBFloat16);
  // What auto must pick: cuDNN for bf16 on sm90+, else flash; memory-efficient for float32.
  const bool cudnn = COLON3R_TORCH_AT_LEAST(2, 3) && CudaComputeCapabilityMajor() >= 9;
  ASSERT_TRUE(
      SetAttentionBackend(cudnn ? AttentionBackend::kCudnn : AttentionBackend::kFlash).ok());
  const at::Tensor chosen_bf16 = ScaledDotProductAttention(qb, kb, vb);
  ASSERT_TRUE(SetAttentionBackend(AttentionBackend::kEfficient).ok());
  const at::Tensor chosen_f32 = ScaledDotProductAttention(q, k, v);
  // bf16 against the exact float32 result: the largest error relative to the largest output (a
  // mean of element-wise relative errors is ruled by the outputs near zero).
  auto scaled_error = [&](const at::Tensor& t) {
    return ((t.to(at::kFloat) - exact).abs().max() / exact.abs().max()).item<double>();
  };
  for (int round = 0; round < 2; ++round) {
    SCOPED_TRACE(round);
    ASSERT_TRUE(SetAttentionBackend(AttentionBackend::kAuto).ok());
    const at::Tensor bf16 = ScaledDotProductAttention(qb, kb, vb);
    EXPECT_TRUE(at::equal(bf16, chosen_bf16));
    EXPECT_LE(scaled_error(bf16), 0.02);
    const at::Tensor f32 = ScaledDotProductAttention(q, k, v);
    EXPECT_EQ(f32.scalar_type(), at::kFloat);
    EXPECT_TRUE(at::equal(f32, chosen_f32));
    EXPECT_LE(MaxRelativeError(f32, exact), 1e-4);
    ASSERT_TRUE(SetAttentionBackend(AttentionBackend::kMath).ok());
    EXPECT_LE(MaxRelativeError(ScaledDotProductAttention(q, k, v), exact), 1e-6);
  }
  ASSERT_TRUE(SetAttentionBackend(AttentionBackend::kAuto).ok());
  const std::shared_ptr<Vggt> model = SmallModel(cuda);
  const at::Tensor images = RandomImages(4, 224, 224, cuda);
  c10::NoGradGuard no_grad;
  VggtForwardOptions options;
  at::Tensor depth;
  ExpectBf16HeadsWithinBound(*model, images, &options, &depth);
  auto graph = VggtGraph::Capture(model, {1, 4, 3, 224, 224}, options);
  ASSERT_TRUE(graph.ok()) << graph.status().message();
  auto replayed = (*graph)->Run(images);
  ASSERT_TRUE(replayed.ok()) << replayed.status().message();
  EXPECT_LE(MaxRelativeError(replayed->depth, depth), 1e-5);
  ASSERT_TRUE(SetAttentionBackend(AttentionBackend::kAll).ok());
}

// The three heads on three streams compute what they compute one after the other (the same
// kernels on the same inputs), eager and inside a captured graph, and many forwards in a row stay
// within the memory of a few (the side streams are the same on every call); the switch starts as
// COLON3R_CONCURRENT_HEADS says (on when unset).
TEST(CudaHeads, ConcurrentHeadsEqualTheSerialOrder) {
  if (!CudaAvailable()) GTEST_SKIP() << "no CUDA device";
  const at::Device cuda(at::kCUDA);
  const bool before = ConcurrentHeadsEnabled();
  const std::shared_ptr<Vggt> model = SmallModel(cuda);
  c10::NoGradGuard no_grad;
  VggtForwardOptions options;
  ASSERT_TRUE(model->SetInferencePrecision(InferencePrecision::kBf16Heads, &options).ok());
  for (const int64_t frames : {1, 5}) {
    SCOPED_TRACE(frames);
    const at::Tensor images = RandomImages(frames, 224, 280, cuda);
    SetConcurrentHeads(false);
    auto serial = model->Forward(images, options);
    ASSERT_TRUE(serial.ok()) << serial.status().message();
    SetConcurrentHeads(true);
    auto concurrent = model->Forward(images, options);
    ASSERT_TRUE(concurrent.ok()) << concurrent.status().message();
    EXPECT_LE(MaxRelativeError(concurrent->depth, serial->depth), 1e-6);
    EXPECT_LE(MaxRelativeError(concurrent->depth_conf, serial->depth_conf), 1e-6);
    EXPECT_LE(MaxRelativeError(concurrent->world_points, serial->world_points), 1e-6);
    EXPECT_LE(MaxRelativeError(concurrent->pose_enc, serial->pose_enc), 1e-6);
    auto graph = VggtGraph::Capture(model, {1, frames, 3, 224, 280}, options);
    ASSERT_TRUE(graph.ok()) << graph.status().message();
    auto replayed = (*graph)->Run(images);
    ASSERT_TRUE(replayed.ok()) << replayed.status().message();
    EXPECT_LE(MaxRelativeError(replayed->depth, serial->depth), 1e-5);
    EXPECT_LE(MaxRelativeError(replayed->world_points, serial->world_points), 1e-5);
    EXPECT_LE(MaxRelativeError(replayed->pose_enc, serial->pose_enc), 1e-5);
  }
  // Many eager forwards in a row: the caching allocator's reserve stays that of a few (a fresh
  // pool stream per call had kept a cached copy of the heads' memory on each of 32 streams).
  const at::Tensor images = RandomImages(5, 224, 280, cuda);
  for (int i = 0; i < 3; ++i) ASSERT_TRUE(model->Forward(images, options).ok());
  CudaSynchronize();
  CudaResetPeakMemory();
  const int64_t reserved_after_three = CudaPeakReservedBytes();
  for (int i = 0; i < 40; ++i) ASSERT_TRUE(model->Forward(images, options).ok());
  CudaSynchronize();
  EXPECT_LE(CudaPeakReservedBytes(), reserved_after_three + reserved_after_three / 4 + (64 << 20));
  SetConcurrentHeads(before);
}

// The bf16 heads with channels-last token maps: within the bf16 bound of float32, equal to the
// contiguous layout up to the convolution algorithms, and graph replay equal to eager.
TEST(CudaHeads, ChannelsLastHeadsStayWithinTheBf16Bound) {
  if (!CudaAvailable()) GTEST_SKIP() << "no CUDA device";
  const at::Device cuda(at::kCUDA);
  const bool before = ChannelsLastHeadsEnabled();
  const std::shared_ptr<Vggt> model = SmallModel(cuda);
  c10::NoGradGuard no_grad;
  for (const int64_t frames : {1, 5}) {
    SCOPED_TRACE(frames);
    const at::Tensor images = RandomImages(frames, 224, 280, cuda);
    VggtForwardOptions options;
    SetChannelsLastHeads(true);
    at::Tensor depth;
    if (frames == 1) ExpectBf16HeadsWithinBound(*model, images, &options, &depth);
    ASSERT_TRUE(model->SetInferencePrecision(InferencePrecision::kBf16Heads, &options).ok());
    auto channels_last = model->Forward(images, options);
    ASSERT_TRUE(channels_last.ok()) << channels_last.status().message();
    SetChannelsLastHeads(false);
    auto contiguous = model->Forward(images, options);
    ASSERT_TRUE(contiguous.ok()) << contiguous.status().message();
    EXPECT_LE(MeanRelativeError(channels_last->depth, contiguous->depth), 0.01);
    EXPECT_LE(MaxRelativeError(channels_last->world_points, contiguous->world_points), 0.02);
    SetChannelsLastHeads(true);
    auto graph = VggtGraph::Capture(model, {1, frames, 3, 224, 280}, options);
    ASSERT_TRUE(graph.ok()) << graph.status().message();
    auto replayed = (*graph)->Run(images);
    ASSERT_TRUE(replayed.ok()) << replayed.status().message();
    EXPECT_LE(MaxRelativeError(replayed->depth, channels_last->depth), 1e-5);
    EXPECT_LE(MaxRelativeError(replayed->world_points, channels_last->world_points), 1e-5);
  }
  SetChannelsLastHeads(before);
}

// The bf16-heads forward with the aggregator's LayerScale folded into its linears
// (COLON3R_FOLD_LAYER_SCALE; folded in float32, then cast): within the bf16 bound of the float32
// forward of the unfolded weights, near the unfolded bf16-heads forward (the same products, one
// rounding fewer), and graph replay equal to eager.
TEST(CudaInference, FoldedLayerScaleStaysWithinTheBf16Bound) {
  if (!CudaAvailable()) GTEST_SKIP() << "no CUDA device";
  const at::Device cuda(at::kCUDA);
  const bool before = FoldLayerScaleEnabled();
  c10::NoGradGuard no_grad;
  for (const int64_t frames : {1, 5}) {
    SCOPED_TRACE(frames);
    const at::Tensor images = RandomImages(frames, 224, 280, cuda);
    at::Tensor unfolded_depth, folded_depth;
    VggtForwardOptions unfolded_options, folded_options;
    SetFoldLayerScale(false);
    ExpectBf16HeadsWithinBound(*SmallModel(cuda), images, &unfolded_options, &unfolded_depth);
    SetFoldLayerScale(true);
    const std::shared_ptr<Vggt> model = SmallModel(cuda);
    ExpectBf16HeadsWithinBound(*model, images, &folded_options, &folded_depth);
    EXPECT_TRUE(model->aggregator().frame_blocks()[0]->attn().proj().weight().scalar_type() ==
                at::kBFloat16);
    for (const auto& item : model->aggregator().named_parameters()) {
      const std::string& key = item.key();
      if (key.size() > 6 && key.compare(key.size() - 6, 6, ".gamma") == 0) {
        EXPECT_TRUE(at::equal(item.value(), at::ones_like(item.value()))) << key;
      }
    }
    EXPECT_LE(MeanRelativeError(folded_depth, unfolded_depth), 0.01);
    auto graph = VggtGraph::Capture(model, {1, frames, 3, 224, 280}, folded_options);
    ASSERT_TRUE(graph.ok()) << graph.status().message();
    auto replayed = (*graph)->Run(images);
    ASSERT_TRUE(replayed.ok()) << replayed.status().message();
    EXPECT_LE(MaxRelativeError(replayed->depth, folded_depth), 1e-5);
  }
  SetFoldLayerScale(before);
}

TEST(FoldLayerScaleSwitchDeathTest, StartsAsTheEnvironmentSays) {
  // off until measured
  ExpectSwitchStartsAsTheEnvironmentSays("COLON3R_FOLD_LAYER_SCALE", &FoldLayerScaleEnabled,
                                         /*unset=*/false);
}

TEST(ChannelsLastHeadsSwitchDeathTest, StartsAsTheEnvironmentSays) {
  // off until measured
  ExpectSwitchStartsAsTheEnvironmentSays("COLON3R_CHANNELS_LAST_HEADS",
                                         &ChannelsLastHeadsEnabled, /*unset=*/false);
}

TEST(ConcurrentHeadsSwitchDeathTest, StartsAsTheEnvironmentSays) {
  // on since measured
  ExpectSwitchStartsAsTheEnvironmentSays("COLON3R_CONCURRENT_HEADS",
                                         &ConcurrentHeadsEnabled, /*unset=*/true);
}

// COLON3R_FAST_UPSAMPLE's NHWC kernel against LibTorch's bilinear resize (align_corners, the
// heads' mode) on channels-last maps of the heads' shapes and edge cases (an input of one pixel,
// an unchanged size): float32 within 1e-6 of the largest value, half / bf16 within one rounding of
// it (the same formula; the float products may round in another order). A channel count the
// kernel does not take (20 in half / bf16) and a contiguous NCHW map fall back to LibTorch's
// kernel: equal exactly.
TEST(CudaUpsample, NhwcKernelEqualsLibTorch) {
  if (!CudaAvailable()) GTEST_SKIP() << "no CUDA device";
  struct Restore {
    bool fast = FastUpsampleEnabled();
    ~Restore() { SetFastUpsample(fast); }
  } restore;
  c10::NoGradGuard no_grad;
  at::Generator generator = at::detail::createCPUGenerator(41);
  const std::vector<std::array<int64_t, 6>> shapes = {  // N, C, h, w -> H, W
      {2, 48, 16, 16, 32, 32},   {1, 256, 37, 37, 74, 74}, {3, 128, 30, 21, 224, 168},
      {2, 24, 7, 9, 7, 9},       {1, 8, 1, 1, 5, 5},       {2, 20, 5, 6, 10, 12}};
  for (const auto& [n, c, h, w, height, width] : shapes) {
    for (const at::ScalarType type : {at::kFloat, at::kHalf, at::kBFloat16}) {
      SCOPED_TRACE(std::to_string(c) + " x " + std::to_string(h) + " x " + std::to_string(w) +
                   " -> " + std::to_string(height) + " x " + std::to_string(width) + ", " +
                   c10::toString(type));
      const at::Tensor x = at::randn({n, c, h, w}, generator, at::kFloat)
                               .to(at::kCUDA, type)
                               .contiguous(at::MemoryFormat::ChannelsLast);
      SetFastUpsample(false);
      const at::Tensor reference = ResizeBilinear(x, height, width).to(at::kFloat);
      SetFastUpsample(true);
      const at::Tensor fast = ResizeBilinear(x, height, width);
      ASSERT_EQ(fast.sizes(), reference.sizes());
      EXPECT_TRUE(fast.is_contiguous(at::MemoryFormat::ChannelsLast));
      EXPECT_EQ(fast.scalar_type(), type);
      const double scale = reference.abs().max().item<double>();
      const double bound = type == at::kFloat ? 1e-6 : type == at::kHalf ? 0x1p-10 : 0x1p-7;
      const double error = (fast.to(at::kFloat) - reference).abs().max().item<double>();
      EXPECT_LE(error, bound * scale);
      if (c == 20 && type != at::kFloat) {
        EXPECT_EQ(error, 0.0);  // LibTorch's own
      }
      const at::Tensor nchw = ResizeBilinear(x.contiguous(), height, width).to(at::kFloat);
      EXPECT_TRUE(at::equal(nchw, at::upsample_bilinear2d(x.contiguous(), {height, width}, true)
                                      .to(at::kFloat)));
    }
  }
}

TEST(FastUpsampleSwitchDeathTest, StartsAsTheEnvironmentSays) {
  // on since measured
  ExpectSwitchStartsAsTheEnvironmentSays("COLON3R_FAST_UPSAMPLE",
                                         &FastUpsampleEnabled, /*unset=*/true);
}

// COLON3R_FUSED_HEAD_EPILOGUE's kernel against the operators it replaces, on channels-last maps
// of the heads' shapes, for every combination of its terms: in place (the kernel ran), float32
// within 1e-6 of the largest value, half / bf16 within two roundings of it (the operators round
// after each of up to four terms, the kernel once). A channel count it does not take (20 in half
// / bf16), an NCHW map and autograd on take the operators: equal exactly, a new tensor.
TEST(CudaEpilogue, KernelEqualsTheOperators) {
  if (!CudaAvailable()) GTEST_SKIP() << "no CUDA device";
  struct Restore {
    bool fused = FusedHeadEpilogueEnabled();
    ~Restore() { SetFusedHeadEpilogue(fused); }
  } restore;
  c10::NoGradGuard no_grad;
  at::Generator generator = at::detail::createCPUGenerator(43);
  auto random = [&](at::IntArrayRef sizes, at::ScalarType type) {
    return at::randn(sizes, generator, at::kFloat).to(at::kCUDA, type);
  };
  const std::vector<std::array<int64_t, 4>> shapes = {
      {2, 256, 37, 37}, {3, 128, 30, 21}, {1, 32, 7, 9}, {2, 20, 5, 6}};
  for (const auto& [n, c, h, w] : shapes) {
    for (const at::ScalarType type : {at::kFloat, at::kHalf, at::kBFloat16}) {
      for (int terms = 1; terms < 16; ++terms) {  // bits: bias, uv embedding, skip, relu
        SCOPED_TRACE(std::to_string(c) + " x " + std::to_string(h) + " x " + std::to_string(w) +
                     ", " + c10::toString(type) + ", terms " + std::to_string(terms));
        const at::Tensor x =
            random({n, c, h, w}, type).contiguous(at::MemoryFormat::ChannelsLast);
        const at::Tensor bias = (terms & 1) != 0 ? random({c}, type) : at::Tensor();
        ConvEpilogue e;
        if ((terms & 2) != 0) {
          e.uv_width = 14 * w;
          e.uv_height = 14 * h;
        }
        if ((terms & 4) != 0) {
          e.skip = random({n, c, h, w}, type).contiguous(at::MemoryFormat::ChannelsLast);
        }
        e.relu = (terms & 8) != 0;
        SetFusedHeadEpilogue(false);
        const at::Tensor reference = ConvolutionEpilogue(x, bias, e);
        ASSERT_NE(reference.data_ptr(), x.data_ptr());
        SetFusedHeadEpilogue(true);
        const at::Tensor input = x.clone(at::MemoryFormat::ChannelsLast);
        const at::Tensor fused = ConvolutionEpilogue(input, bias, e);
        ASSERT_EQ(fused.sizes(), reference.sizes());
        const bool kernel = c % (type == at::kFloat ? 4 : 8) == 0;
        EXPECT_EQ(fused.data_ptr() == input.data_ptr(), kernel);
        const at::Tensor r = reference.to(at::kFloat);
        const double error = (fused.to(at::kFloat) - r).abs().max().item<double>();
        const double bound = type == at::kFloat ? 1e-6 : type == at::kHalf ? 0x1p-10 : 0x1p-7;
        EXPECT_LE(error, bound * r.abs().max().item<double>());
        if (!kernel) {
          EXPECT_EQ(error, 0.0);
        }
        // NCHW and autograd on: the operators.
        const at::Tensor nchw = ConvolutionEpilogue(x.contiguous(), bias, e);
        EXPECT_TRUE(at::equal(nchw, reference));
        c10::AutoGradMode grad(true);
        const at::Tensor with_grad = x.clone(at::MemoryFormat::ChannelsLast);
        EXPECT_TRUE(at::equal(ConvolutionEpilogue(with_grad, bias, e), reference));
      }
    }
  }
}

// The bf16-heads forward with the heads' epilogue kernel: within the bf16 bound of float32, near
// the operator path (one rounding per convolution fewer), and graph replay equal to eager.
TEST(CudaEpilogue, FusedHeadsStayWithinTheBf16Bound) {
  if (!CudaAvailable()) GTEST_SKIP() << "no CUDA device";
  const at::Device cuda(at::kCUDA);
  const bool before = FusedHeadEpilogueEnabled();
  c10::NoGradGuard no_grad;
  for (const int64_t frames : {1, 5}) {
    SCOPED_TRACE(frames);
    const at::Tensor images = RandomImages(frames, 224, 280, cuda);
    const std::shared_ptr<Vggt> model = SmallModel(cuda);
    VggtForwardOptions options;
    SetFusedHeadEpilogue(true);
    at::Tensor depth;
    ExpectBf16HeadsWithinBound(*model, images, &options, &depth);
    auto fused = model->Forward(images, options);
    ASSERT_TRUE(fused.ok()) << fused.status().message();
    SetFusedHeadEpilogue(false);
    auto operators = model->Forward(images, options);
    ASSERT_TRUE(operators.ok()) << operators.status().message();
    EXPECT_LE(MeanRelativeError(fused->depth, operators->depth), 0.01);
    EXPECT_LE(MaxRelativeError(fused->world_points, operators->world_points), 0.02);
    SetFusedHeadEpilogue(true);
    auto graph = VggtGraph::Capture(model, {1, frames, 3, 224, 280}, options);
    ASSERT_TRUE(graph.ok()) << graph.status().message();
    auto replayed = (*graph)->Run(images);
    ASSERT_TRUE(replayed.ok()) << replayed.status().message();
    EXPECT_LE(MaxRelativeError(replayed->depth, fused->depth), 1e-5);
    EXPECT_LE(MaxRelativeError(replayed->world_points, fused->world_points), 1e-5);
  }
  SetFusedHeadEpilogue(before);
}

TEST(FusedHeadEpilogueSwitchDeathTest, StartsAsTheEnvironmentSays) {
  // on since measured
  ExpectSwitchStartsAsTheEnvironmentSays("COLON3R_FUSED_HEAD_EPILOGUE",
                                         &FusedHeadEpilogueEnabled, /*unset=*/true);
}

TEST(ConcurrentHeadsSwitchDeathTest, TrainingHeadsStartAsTheEnvironmentSays) {
  // on since measured
  ExpectSwitchStartsAsTheEnvironmentSays("COLON3R_CONCURRENT_TRAINING_HEADS",
                                         &ConcurrentTrainingHeadsEnabled, /*unset=*/true);
}

INSTANTIATE_TEST_SUITE_P(Shapes, CudaPrecision,
                         ::testing::Values(std::make_tuple(1, 224, 224),
                                           std::make_tuple(4, 224, 294),
                                           std::make_tuple(8, 280, 224)));

}  // namespace
}  // namespace colon3r::model
