#include "colon3r/model/vggt.hpp"
#include "colon3r/tensor/torch_compat.hpp"

#include <ATen/ATen.h>
#include <c10/core/GradMode.h>

#include <map>
#include <string>
#include <vector>

#include "colon3r/core/check.hpp"
#include "colon3r/model/checkpoint.hpp"
#include "colon3r/model/lora.hpp"
#include "colon3r/testing/status_matchers.hpp"
#include "test_util.hpp"

namespace colon3r::model {
namespace {

using ::colon3r::testing::StatusIs;
using test_util::MaxRelativeError;
using ::testing::HasSubstr;

std::shared_ptr<Vggt> TinyFloat64Model() {
  auto model = LoadVggt(test_util::TinyWeightsPath(), at::kDouble);
  COLON3R_CHECK(model.ok()) << model.status();
  return *model;
}

TEST(Vggt, BatchedSequencesMatchSeparateRuns) {
  auto model = TinyFloat64Model();
  c10::NoGradGuard no_grad;
  colon3r::ManualSeedCpu(2);
  const at::Tensor images = at::rand({2, 3, 3, 42, 56}, at::kDouble);
  ASSERT_OK_AND_ASSIGN(VggtOutput batched, model->Forward(images));
  for (int64_t b = 0; b < 2; ++b) {
    // A 4-D input is one sequence.
    ASSERT_OK_AND_ASSIGN(VggtOutput single, model->Forward(images[b]));
    EXPECT_LE(MaxRelativeError(batched.depth[b], single.depth[0]), 1e-12);
    EXPECT_LE(MaxRelativeError(batched.world_points[b], single.world_points[0]), 1e-12);
    EXPECT_LE(MaxRelativeError(batched.pose_enc[b], single.pose_enc[0]), 1e-12);
    EXPECT_LE(MaxRelativeError(batched.extrinsics[b], single.extrinsics[0]), 1e-12);
  }
}

TEST(Vggt, DptHeadChunksOfEightFramesEqualOnePass) {
  auto model = TinyFloat64Model();
  c10::NoGradGuard no_grad;
  colon3r::ManualSeedCpu(4);
  const int64_t frames = 10;  // > DptHead::kFramesChunkSize
  const at::Tensor images = at::rand({1, frames, 3, 28, 42}, at::kDouble);
  const AggregatorOutput aggregated = model->aggregator().Forward(images);
  const DptOutput all = model->depth_head().Forward(aggregated.layers, 28, 42, 5);
  std::vector<at::Tensor> first_three;
  for (const at::Tensor& layer : aggregated.layers) first_three.push_back(layer.slice(1, 7, 10));
  const DptOutput tail = model->depth_head().Forward(first_three, 28, 42, 5);
  EXPECT_EQ(all.values.sizes(), (at::IntArrayRef{1, frames, 28, 42, 1}));
  EXPECT_LE(MaxRelativeError(all.values.slice(1, 7, 10), tail.values), 1e-12);
  EXPECT_LE(MaxRelativeError(all.confidence.slice(1, 7, 10), tail.confidence), 1e-12);
}

// The channels-last heads (inference only) compute the contiguous layout's values; with
// autograd on they are left out (the training path keeps its layout).
TEST(Vggt, ChannelsLastHeadsEqualTheContiguousLayout) {
  auto model = TinyFloat64Model();
  const bool before = ChannelsLastHeadsEnabled();
  colon3r::ManualSeedCpu(5);
  const at::Tensor images = at::rand({1, 3, 3, 28, 42}, at::kDouble);
  VggtOutput contiguous, channels_last;
  {
    c10::NoGradGuard no_grad;
    SetChannelsLastHeads(false);
    ASSERT_OK_AND_ASSIGN(contiguous, model->Forward(images));
    SetChannelsLastHeads(true);
    ASSERT_OK_AND_ASSIGN(channels_last, model->Forward(images));
  }
  EXPECT_LE(MaxRelativeError(channels_last.depth, contiguous.depth), 1e-12);
  EXPECT_LE(MaxRelativeError(channels_last.depth_conf, contiguous.depth_conf), 1e-12);
  EXPECT_LE(MaxRelativeError(channels_last.world_points, contiguous.world_points), 1e-12);
  EXPECT_LE(MaxRelativeError(channels_last.world_points_conf, contiguous.world_points_conf),
            1e-12);
  // Training: the switch does not apply (gradients flow as before).
  ASSERT_OK_AND_ASSIGN(VggtOutput trained, model->Forward(images));
  EXPECT_TRUE(trained.depth.requires_grad());
  EXPECT_LE(MaxRelativeError(trained.depth, contiguous.depth), 1e-12);
  SetChannelsLastHeads(before);
}

bool EndsWith(const std::string& s, const std::string& tail) {
  return s.size() >= tail.size() && s.compare(s.size() - tail.size(), tail.size(), tail) == 0;
}

// Folding the aggregator's LayerScale into the linears before it computes the same function
// (float64: 1e-12), LoRA adapters on proj included; the state dict keeps its keys, the folded
// gammas become ones, the camera head's trunk keeps its own, and a second fold changes nothing.
TEST(Vggt, FoldedLayerScaleComputesTheSameFunction) {
  auto model = TinyFloat64Model();
  LoraOptions lora;
  lora.rank = 2;
  lora.last_global_blocks = 1;
  ASSERT_OK(ApplyLora(*model, lora, 3));
  colon3r::ManualSeedCpu(6);
  std::map<std::string, at::Tensor> camera_gammas;
  {
    c10::NoGradGuard no_grad;
    // Gammas away from one and adapters away from zero, so that a missed row, bias or lora_B
    // shows.
    for (const auto& item : model->named_parameters()) {
      if (EndsWith(item.key(), "lora_B")) item.value().copy_(at::rand_like(item.value()) - 0.5);
      if (!EndsWith(item.key(), ".gamma")) continue;
      item.value().copy_(at::rand_like(item.value()) + 0.5);
      if (item.key().rfind("camera_head.", 0) == 0) {
        camera_gammas[item.key()] = item.value().clone();
      }
    }
  }
  ASSERT_FALSE(camera_gammas.empty());
  const std::vector<std::string> keys = model->named_parameters().keys();
  const at::Tensor images = at::rand({1, 3, 3, 28, 42}, at::kDouble);
  c10::NoGradGuard no_grad;
  ASSERT_OK_AND_ASSIGN(VggtOutput reference, model->Forward(images));
  for (int fold = 0; fold < 2; ++fold) {
    SCOPED_TRACE(fold);
    model->FoldLayerScale();
    ASSERT_OK_AND_ASSIGN(VggtOutput folded, model->Forward(images));
    EXPECT_LE(MaxRelativeError(folded.depth, reference.depth), 1e-12);
    EXPECT_LE(MaxRelativeError(folded.depth_conf, reference.depth_conf), 1e-12);
    EXPECT_LE(MaxRelativeError(folded.world_points, reference.world_points), 1e-12);
    EXPECT_LE(MaxRelativeError(folded.pose_enc, reference.pose_enc), 1e-12);
  }
  EXPECT_EQ(model->named_parameters().keys(), keys);
  int ones = 0;
  for (const auto& item : model->named_parameters()) {
    if (!EndsWith(item.key(), ".gamma")) continue;
    if (item.key().rfind("aggregator.", 0) == 0) {
      EXPECT_TRUE(at::equal(item.value(), at::ones_like(item.value()))) << item.key();
      ++ones;
    } else {
      EXPECT_TRUE(at::equal(item.value(), camera_gammas.at(item.key()))) << item.key();
    }
  }
  const auto& config = model->config();
  EXPECT_EQ(ones, 2 * (config.dino_depth + 2 * config.depth));
}

TEST(Vggt, ForwardRejectsImagesOutsideTheInputContract) {
  auto model = TinyFloat64Model();
  c10::NoGradGuard no_grad;
  EXPECT_THAT(model->Forward(at::rand({1, 2, 3, 28, 30})).status(),
              StatusIs(StatusCode::kInvalidArgument,
                       HasSubstr("28 x 30 must be positive multiples of the patch size 14")));
  EXPECT_THAT(model->Forward(at::rand({1, 2, 4, 28, 28})).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("expected 3 (RGB) channels")));
  EXPECT_THAT(model->Forward(at::rand({3, 28, 28})).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("[B,S,3,H,W] or [S,3,H,W]")));
  EXPECT_THAT(model->Forward(at::zeros({1, 1, 3, 28, 28}, at::kByte)).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("floating dtype")));
  EXPECT_THAT(model->Forward(at::Tensor()).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("undefined")));
  VggtForwardOptions no_iterations;
  no_iterations.camera_iterations = 0;
  EXPECT_THAT(model->Forward(at::rand({1, 1, 3, 28, 28}), no_iterations).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("camera_iterations")));
}

TEST(Vggt, SkippedHeadsLeaveTheirOutputsUndefined) {
  auto model = TinyFloat64Model();
  c10::NoGradGuard no_grad;
  VggtForwardOptions options;
  options.points = false;
  options.camera = false;
  ASSERT_OK_AND_ASSIGN(VggtOutput out, model->Forward(at::rand({1, 2, 3, 28, 28}), options));
  EXPECT_TRUE(out.depth.defined());
  EXPECT_EQ(out.depth.scalar_type(), at::kDouble);  // float32 images run in the model's dtype
  EXPECT_FALSE(out.world_points.defined());
  EXPECT_FALSE(out.pose_enc.defined());
  EXPECT_TRUE(out.pose_enc_list.empty());
  EXPECT_FALSE(out.extrinsics.defined());
}

// A from-scratch model must start with a usable camera: with the official random init the ReLU of
// the field of view is dead for about half the seeds (FoV 0, focal length inf, no gradient).
TEST(Vggt, FromScratchModelsStartWithAFiniteFieldOfView) {
  c10::NoGradGuard no_grad;
  for (uint64_t seed = 0; seed < 6; ++seed) {
    ASSERT_OK_AND_ASSIGN(auto model, CreateVggt(VggtConfig::Tiny(), seed));
    const at::Tensor images = at::rand({1, 2, 3, 42, 56}, at::kFloat);
    ASSERT_OK_AND_ASSIGN(VggtOutput out, model->Forward(images));
    const at::Tensor fov = out.pose_enc.slice(-1, 7, 9);
    EXPECT_TRUE((fov > 0.5).all().item<bool>()) << "seed " << seed << ": " << fov;
    EXPECT_TRUE(at::isfinite(out.intrinsics).all().item<bool>()) << "seed " << seed;
  }
}

}  // namespace
}  // namespace colon3r::model
