#include "colon3r/model/lora.hpp"

#include <ATen/ATen.h>
#include <c10/core/GradMode.h>

#include <cmath>
#include <map>
#include <memory>
#include <set>
#include <string>
#include <vector>

#include "colon3r/core/check.hpp"
#include "colon3r/model/checkpoint.hpp"
#include "colon3r/tensor/torch_compat.hpp"
#include "colon3r/testing/status_matchers.hpp"
#include "test_util.hpp"

namespace colon3r::model {
namespace {

using ::colon3r::testing::StatusIs;
using test_util::MaxRelativeError;
using ::testing::AllOf;
using ::testing::HasSubstr;

std::shared_ptr<Vggt> TinyFloat64Model() {
  auto model = LoadVggt(test_util::TinyWeightsPath(), at::kDouble);
  COLON3R_CHECK(model.ok()) << model.status();
  return *model;
}

LoraOptions SmallLora() {
  LoraOptions options;
  options.rank = 3;
  options.alpha = 6;
  options.last_global_blocks = 2;
  return options;
}

at::Tensor Images() {
  colon3r::ManualSeedCpu(11);
  return at::rand({1, 2, 3, 28, 42}, at::kDouble);
}

std::map<std::string, at::Tensor> Outputs(Vggt& model, const at::Tensor& images) {
  c10::NoGradGuard no_grad;
  auto out = model.Forward(images);
  COLON3R_CHECK(out.ok()) << out.status();
  return {{"pose_enc", out->pose_enc},
          {"depth", out->depth},
          {"depth_conf", out->depth_conf},
          {"world_points", out->world_points},
          {"world_points_conf", out->world_points_conf}};
}

// Gives every adapter a non-zero B (as after training), seeded.
void PerturbLoraB(Vggt& model, uint64_t seed) {
  colon3r::ManualSeedCpu(seed);
  c10::NoGradGuard no_grad;
  for (auto& item : model.named_parameters()) {
    if (item.key().size() > 7 && item.key().compare(item.key().size() - 7, 7, ".lora_B") == 0) {
      item.value().copy_(at::randn_like(item.value()) * 0.05);
    }
  }
}

TEST(LoraOptions, ValidateNamesTheViolatedField) {
  EXPECT_OK(LoraOptions{}.Validate());
  LoraOptions o;
  o.rank = 0;
  EXPECT_THAT(o.Validate(), StatusIs(StatusCode::kInvalidArgument,
                                     HasSubstr("LoraOptions.rank = 0: must be >= 1")));
  o = LoraOptions{};
  o.alpha = 0;
  EXPECT_THAT(o.Validate(), StatusIs(StatusCode::kInvalidArgument, HasSubstr("LoraOptions.alpha")));
  o = LoraOptions{};
  o.last_global_blocks = -1;
  EXPECT_THAT(o.Validate(), StatusIs(StatusCode::kInvalidArgument,
                                     HasSubstr("LoraOptions.last_global_blocks = -1")));
}

TEST(ApplyLora, RefusesMoreBlocksThanTheModelHasNamingTheField) {
  auto model = TinyFloat64Model();  // depth 4
  EXPECT_THAT(
      ApplyLora(*model, LoraOptions{}, 1),
      StatusIs(StatusCode::kInvalidArgument, AllOf(HasSubstr("LoraOptions.last_global_blocks = 12"),
                                                   HasSubstr("VggtConfig.depth = 4"))));
  EXPECT_FALSE(HasLora(*model));
}

TEST(ApplyLora, RegistersAdaptersOnQkvAndProjOfTheLastGlobalBlocks) {
  auto model = TinyFloat64Model();
  const size_t plain = model->named_parameters().size();
  ASSERT_OK(ApplyLora(*model, SmallLora(), 1));
  const std::vector<std::string> expected = {
      "aggregator.global_blocks.2.attn.qkv.lora_A",  "aggregator.global_blocks.2.attn.qkv.lora_B",
      "aggregator.global_blocks.2.attn.proj.lora_A", "aggregator.global_blocks.2.attn.proj.lora_B",
      "aggregator.global_blocks.3.attn.qkv.lora_A",  "aggregator.global_blocks.3.attn.qkv.lora_B",
      "aggregator.global_blocks.3.attn.proj.lora_A", "aggregator.global_blocks.3.attn.proj.lora_B"};
  EXPECT_EQ(LoraParameterNames(*model), expected);
  const auto params = model->named_parameters();
  EXPECT_EQ(params.size(), plain + expected.size());
  // embed_dim 64: qkv 64 -> 192, proj 64 -> 64.
  EXPECT_EQ(params["aggregator.global_blocks.3.attn.qkv.lora_A"].sizes(), (at::IntArrayRef{3, 64}));
  EXPECT_EQ(params["aggregator.global_blocks.3.attn.qkv.lora_B"].sizes(),
            (at::IntArrayRef{192, 3}));
  EXPECT_EQ(params["aggregator.global_blocks.2.attn.proj.lora_B"].sizes(),
            (at::IntArrayRef{64, 3}));
  for (const std::string& key : expected) {
    EXPECT_EQ(params[key].scalar_type(), at::kDouble) << key;
    EXPECT_TRUE(params[key].requires_grad()) << key;
  }
  ASSERT_OK_AND_ASSIGN(std::optional<LoraOptions> applied, AppliedLora(*model));
  ASSERT_TRUE(applied.has_value());
  EXPECT_EQ(*applied, SmallLora());
  EXPECT_THAT(ApplyLora(*model, SmallLora(), 1),
              StatusIs(StatusCode::kFailedPrecondition, HasSubstr("already has LoRA")));
}

TEST(ApplyLora, InitialisesAWithPeftKaimingUniformBySeedAndBWithZeros) {
  auto a = TinyFloat64Model();
  auto b = TinyFloat64Model();
  auto c = TinyFloat64Model();
  ASSERT_OK(ApplyLora(*a, SmallLora(), 5));
  ASSERT_OK(ApplyLora(*b, SmallLora(), 5));
  ASSERT_OK(ApplyLora(*c, SmallLora(), 6));
  const auto pa = a->named_parameters();
  const auto pb = b->named_parameters();
  const auto pc = c->named_parameters();
  const double bound = 1.0 / std::sqrt(64.0);  // kaiming_uniform(a = sqrt(5)), fan_in 64
  for (const std::string& key : LoraParameterNames(*a)) {
    EXPECT_TRUE(at::equal(pa[key], pb[key])) << key << " is not determined by the seed";
    if (key.back() == 'B') {
      EXPECT_EQ(pa[key].abs().max().item<double>(), 0.0) << key;
    } else {
      EXPECT_FALSE(at::equal(pa[key], pc[key])) << key << " ignores the seed";
      EXPECT_LE(pa[key].abs().max().item<double>(), bound) << key;
      // 192 draws from U(-bound, bound): the largest is within 10% of the bound.
      EXPECT_GE(pa[key].abs().max().item<double>(), 0.9 * bound) << key;
    }
  }
}

TEST(ApplyLora, ZeroInitialisedAdaptersLeaveEveryOutputBitIdentical) {
  auto model = TinyFloat64Model();
  const at::Tensor images = Images();
  const auto before = Outputs(*model, images);
  LoraOptions all = SmallLora();
  all.last_global_blocks = 4;
  ASSERT_OK(ApplyLora(*model, all, 3));
  const auto after = Outputs(*model, images);
  for (const auto& [name, value] : before) {
    EXPECT_TRUE(at::equal(after.at(name), value))
        << name << " changed by " << MaxRelativeError(after.at(name), value);
  }
}

TEST(ApplyLora, NonZeroBChangesTheOutputs) {
  auto model = TinyFloat64Model();
  const at::Tensor images = Images();
  const auto before = Outputs(*model, images);
  ASSERT_OK(ApplyLora(*model, SmallLora(), 3));
  PerturbLoraB(*model, 4);
  const auto after = Outputs(*model, images);
  for (const auto& [name, value] : before) {
    EXPECT_GT(MaxRelativeError(after.at(name), value), 1e-6) << name;
  }
}

TEST(MergeLora, MergedModelEqualsTheAdaptedOneInFloat64AndHasThePlainStateDict) {
  auto model = TinyFloat64Model();
  std::set<std::string> plain_keys;
  for (const auto& item : model->named_parameters()) plain_keys.insert(item.key());
  const at::Tensor images = Images();
  const auto plain = Outputs(*model, images);
  ASSERT_OK(ApplyLora(*model, SmallLora(), 8));
  PerturbLoraB(*model, 9);
  const auto adapted = Outputs(*model, images);
  MergeLora(*model);
  EXPECT_FALSE(HasLora(*model));
  EXPECT_TRUE(LoraParameterNames(*model).empty());
  std::set<std::string> merged_keys;
  for (const auto& item : model->named_parameters()) merged_keys.insert(item.key());
  EXPECT_EQ(merged_keys, plain_keys);
  const auto merged = Outputs(*model, images);
  for (const auto& [name, value] : adapted) {
    EXPECT_LE(MaxRelativeError(merged.at(name), value), 1e-12) << name;
    EXPECT_GT(MaxRelativeError(merged.at(name), plain.at(name)), 1e-6) << name;
  }
  ASSERT_OK_AND_ASSIGN(std::optional<LoraOptions> applied, AppliedLora(*model));
  EXPECT_FALSE(applied.has_value());
  // A merged model takes fresh adapters again.
  EXPECT_OK(ApplyLora(*model, SmallLora(), 10));
}

TEST(ApplyLora, AdaptersFollowTheModelToAnotherDtype) {
  auto model = TinyFloat64Model();
  ASSERT_OK(ApplyLora(*model, SmallLora(), 3));
  PerturbLoraB(*model, 4);
  const at::Tensor images = Images();
  const auto f64 = Outputs(*model, images);
  model->to(at::kFloat);
  for (const auto& item : model->named_parameters()) {
    EXPECT_EQ(item.value().scalar_type(), at::kFloat) << item.key();
  }
  const auto f32 = Outputs(*model, images.to(at::kFloat));
  for (const auto& [name, value] : f64) {
    EXPECT_LE(MaxRelativeError(f32.at(name), value), 1e-4) << name;
  }
}

}  // namespace
}  // namespace colon3r::model

namespace colon3r::model {
namespace {

// Activation checkpointing (Aggregator::Forward's `checkpoint`, VggtForwardOptions): the loss
// and every gradient equal those of the run that keeps its activations, bit for bit on the CPU.
// `lora_only`: everything but the adapters frozen (stage 2), so the first adapted block's input
// needs no gradient and only its parameters do.
void ExpectCheckpointingChangesNothing(bool lora_only) {
  auto loaded = LoadVggt(test_util::TinyWeightsPath(), at::kFloat);
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  Vggt& model = **loaded;
  ASSERT_OK(ApplyLora(model, SmallLora(), 3));
  PerturbLoraB(model, 4);
  for (auto& item : model.named_parameters()) {
    item.value().set_requires_grad(!lora_only || IsLoraKey(item.key()));
  }
  colon3r::ManualSeedCpu(11);
  const at::Tensor images = at::rand({1, 2, 3, 28, 42});
  auto run = [&](bool checkpoint, std::map<std::string, at::Tensor>* grads) {
    VggtForwardOptions options;
    options.activation_checkpointing = checkpoint;
    for (auto& item : model.named_parameters()) item.value().mutable_grad() = at::Tensor();
    auto out = model.Forward(images, options);
    COLON3R_CHECK(out.ok()) << out.status();
    const at::Tensor loss = out->depth.square().mean() + out->world_points.abs().mean() +
                            out->pose_enc.square().mean() + out->depth_conf.mean();
    loss.backward();
    for (const auto& item : model.named_parameters()) {
      // Undefined where the loss does not reach: compared as such.
      if (item.value().requires_grad()) {
        const at::Tensor& g = item.value().grad();
        (*grads)[item.key()] = g.defined() ? g.clone() : at::Tensor();
      }
    }
    return loss.detach();
  };
  std::map<std::string, at::Tensor> stored, recomputed;
  const at::Tensor loss_stored = run(false, &stored);
  const at::Tensor loss_recomputed = run(true, &recomputed);
  EXPECT_TRUE(at::equal(loss_stored, loss_recomputed));
  ASSERT_EQ(stored.size(), recomputed.size());
  int64_t adapters = 0;
  int64_t reached = 0;
  for (const auto& [name, g] : stored) {
    ASSERT_EQ(g.defined(), recomputed.at(name).defined()) << name;
    if (!g.defined()) continue;
    ++reached;
    EXPECT_TRUE(at::equal(g, recomputed.at(name)))
        << name << " differs by " << MaxRelativeError(recomputed.at(name), g);
    if (IsLoraKey(name)) {
      ++adapters;
      EXPECT_GT(g.abs().sum().item<double>(), 0.0) << name;
    }
  }
  EXPECT_GT(adapters, 0);
  EXPECT_GT(reached, static_cast<int64_t>(stored.size()) / 2);
}

TEST(ActivationCheckpointing, EveryParameterGetsTheGradientOfTheRunThatKeepsActivations) {
  ExpectCheckpointingChangesNothing(false);
}

TEST(ActivationCheckpointing, AdaptersAloneGetTheGradientOfTheRunThatKeepsActivations) {
  ExpectCheckpointingChangesNothing(true);
}

TEST(ActivationCheckpointing, WithoutAutogradItIsThePlainForward) {
  auto loaded = LoadVggt(test_util::TinyWeightsPath(), at::kFloat);
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  colon3r::ManualSeedCpu(11);
  const at::Tensor images = at::rand({1, 2, 3, 28, 42});
  c10::NoGradGuard no_grad;
  VggtForwardOptions options;
  auto plain = (*loaded)->Forward(images, options);
  options.activation_checkpointing = true;
  auto checkpointed = (*loaded)->Forward(images, options);
  ASSERT_TRUE(plain.ok() && checkpointed.ok());
  EXPECT_TRUE(at::equal(plain->depth, checkpointed->depth));
  EXPECT_TRUE(at::equal(plain->world_points, checkpointed->world_points));
}

}  // namespace
}  // namespace colon3r::model
