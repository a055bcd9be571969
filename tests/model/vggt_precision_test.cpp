// Inference precisions and the CUDA-graph forward (vggt.hpp, vggt_graph.hpp). The CUDA tests
// skip without a device (CI); the device tool runs them. Bound for the bf16 paths: no worse than
// twice the error of the official inference (bf16 autocast, heads float32) on the same weights
// and input, and below an absolute 5 % mean relative depth error; the float32 forward of the
// same weights is the reference of both. A replayed graph runs the kernels of the eager forward
// on the same memory: equal to eager up to 1e-5 of the output's scale.
#include <ATen/ATen.h>
#include <ATen/CPUGeneratorImpl.h>
#include <c10/core/GradMode.h>
#include <gtest/gtest.h>

#include <memory>
#include <string>
#include <tuple>

#include "colon3r/model/vggt.hpp"
#include "colon3r/model/vggt_config.hpp"
#include "colon3r/model/vggt_graph.hpp"
#include "colon3r/tensor/torch_compat.hpp"
#include "test_util.hpp"

namespace colon3r::model {
namespace {

using test_util::MaxRelativeError;

double MeanRelativeError(const at::Tensor& actual, const at::Tensor& reference) {
  const at::Tensor a = actual.detach().to(at::kCPU, at::kDouble);
  const at::Tensor r = reference.detach().to(at::kCPU, at::kDouble);
  return ((a - r).abs() / r.abs().clamp_min(1e-12)).mean().item<double>();
}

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
    EXPECT_LE(MaxRelativeError(replayed->depth, eager->depth), 1e-5);
    EXPECT_LE(MaxRelativeError(replayed->world_points, eager->world_points), 1e-5);
    EXPECT_LE(MaxRelativeError(replayed->pose_enc, eager->pose_enc), 1e-5);
  }
  const auto wrong = (*graph)->Run(Images(frames_ + 1, frames_ + 1));
  EXPECT_EQ(wrong.status().code(), StatusCode::kInvalidArgument);
}

INSTANTIATE_TEST_SUITE_P(Shapes, CudaPrecision,
                         ::testing::Values(std::make_tuple(1, 224, 224),
                                           std::make_tuple(4, 224, 294),
                                           std::make_tuple(8, 280, 224)));

}  // namespace
}  // namespace colon3r::model
