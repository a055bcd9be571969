#include "colon3r/model/vggt_config.hpp"
#include "colon3r/tensor/torch_compat.hpp"

#include <ATen/ATen.h>

#include <cmath>
#include <cstdio>
#include <map>
#include <string>

#include "colon3r/core/safetensors.hpp"
#include "colon3r/model/checkpoint.hpp"
#include "colon3r/model/vggt.hpp"
#include "colon3r/testing/status_matchers.hpp"
#include "test_util.hpp"

namespace colon3r::model {
namespace {

using ::colon3r::testing::StatusIs;
using ::testing::AllOf;
using ::testing::HasSubstr;

// The dimensions stated in tests/fixtures/vggt-tiny/README.md.
VggtConfig TinyFixtureDims() {
  VggtConfig c;
  c.img_size = 126;
  c.patch_size = 14;
  c.embed_dim = 64;
  c.depth = 4;
  c.num_heads = 2;
  c.dino_embed_dim = 64;
  c.dino_depth = 2;
  c.dino_heads = 2;
  c.num_register_tokens = 4;
  c.camera_trunk_depth = 2;
  c.camera_heads = 4;
  c.dpt_features = 32;
  c.dpt_out_channels = {16, 32, 64, 64};
  c.dpt_layers = {0, 1, 2, 3};
  return c;
}

struct Count {
  int64_t tensors = 0;
  int64_t parameters = 0;
};

TEST(VggtConfig, FromFixtureMetadataEqualsTheTinyDims) {
  ASSERT_OK_AND_ASSIGN(SafetensorsFile file, SafetensorsFile::Open(test_util::TinyWeightsPath()));
  ASSERT_OK_AND_ASSIGN(VggtConfig config, ReadVggtConfig(file));
  EXPECT_EQ(config, TinyFixtureDims()) << config.ToJson();
  EXPECT_EQ(config.patch_start_idx(), 5);
  EXPECT_EQ(config.head_dim(), 32);
}

TEST(VggtConfig, Vggt1BHasTheOfficialKeyAndParameterCounts) {
  // VGGT.md §7.5, computed from modules built on the meta device (no memory allocated).
  std::map<std::string, Count> by_module;
  Count total;
  for (const auto& [key, shape] : VggtStateDictShapes(VggtConfig::Vggt1B())) {
    const int64_t numel = NumElements(shape);
    std::string module = key.substr(0, key.find('.'));
    if (module == "aggregator") {
      const std::string rest = key.substr(module.size() + 1);
      module += "." + rest.substr(0, rest.find('.'));
      if (module == "aggregator.camera_token" || module == "aggregator.register_token") {
        module = "aggregator.tokens";
      }
      by_module["aggregator"].tensors += 1;
      by_module["aggregator"].parameters += numel;
    }
    by_module[module].tensors += 1;
    by_module[module].parameters += numel;
    total.tensors += 1;
    total.parameters += numel;
  }
  const std::map<std::string, Count> expected = {
      {"aggregator.patch_embed", {344, 304372736}},
      {"aggregator.frame_blocks", {432, 302364672}},
      {"aggregator.global_blocks", {432, 302364672}},
      {"aggregator.tokens", {2, 10240}},
      {"aggregator", {1210, 909112320}},
      {"camera_head", {69, 216174610}},
      {"depth_head", {62, 32654562}},
      {"point_head", {62, 32654628}},
  };
  ASSERT_EQ(by_module.size(), expected.size());
  for (const auto& [module, count] : expected) {
    EXPECT_EQ(by_module[module].tensors, count.tensors) << module;
    EXPECT_EQ(by_module[module].parameters, count.parameters) << module;
  }
  // The ported part; with the track head kept aside (394 tensors, 65,941,396 values) it is the
  // whole checkpoint: 1,797 tensors, 1,256,537,516 values.
  EXPECT_EQ(total.tensors, 1403);
  EXPECT_EQ(total.parameters, 1190596120);
  EXPECT_EQ(total.tensors + 394, 1797);
  EXPECT_EQ(total.parameters + 65941396, 1256537516);
}

TEST(VggtConfig, TinyStateDictHasTheFixtureKeysAndShapes) {
  ASSERT_OK_AND_ASSIGN(SafetensorsFile file, SafetensorsFile::Open(test_util::TinyWeightsPath()));
  const auto shapes = VggtStateDictShapes(TinyFixtureDims());
  EXPECT_EQ(shapes.size(), 347u);
  EXPECT_EQ(file.size(), 347u);
  for (const auto& [key, shape] : shapes) {
    ASSERT_OK_AND_ASSIGN(TensorView view, file.Get(key));
    EXPECT_EQ(view.info->shape, shape) << key;
  }
}

TEST(VggtConfig, JsonRoundTrips) {
  for (const VggtConfig& config : {VggtConfig::Vggt1B(), VggtConfig::Small(), TinyFixtureDims()}) {
    ASSERT_OK_AND_ASSIGN(VggtConfig parsed, VggtConfig::FromJson(config.ToJson()));
    EXPECT_EQ(parsed, config) << config.ToJson();
  }
}

TEST(VggtConfig, FromJsonNamesUnknownMissingAndMistypedKeys) {
  std::string json = TinyFixtureDims().ToJson();
  const std::string with_extra = "{\"patch_szie\": 14," + json.substr(1);
  EXPECT_THAT(VggtConfig::FromJson(with_extra).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("unknown key 'patch_szie'")));
  EXPECT_THAT(VggtConfig::FromJson("{\"img_size\": 126}").status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("missing key 'patch_size'")));
  const std::string mistyped = "{\"img_size\": \"126\"," + json.substr(json.find(',') + 1);
  EXPECT_THAT(VggtConfig::FromJson(mistyped).status(),
              StatusIs(StatusCode::kInvalidArgument,
                       AllOf(HasSubstr("'img_size'"), HasSubstr("expected an integer"))));
  EXPECT_THAT(VggtConfig::FromJson("[1, 2]").status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("expected an object")));
  EXPECT_THAT(VggtConfig::FromJson("{not json").status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("does not parse")));
}

TEST(VggtConfig, PresetsByName) {
  ASSERT_OK_AND_ASSIGN(const VggtConfig big, VggtConfig::FromPreset("vggt_1b"));
  EXPECT_EQ(big, VggtConfig::Vggt1B());
  ASSERT_OK_AND_ASSIGN(const VggtConfig tiny, VggtConfig::FromPreset("tiny"));
  EXPECT_EQ(tiny, VggtConfig::Tiny());
  EXPECT_EQ(tiny.img_size, 112);
  EXPECT_THAT(VggtConfig::FromPreset("huge").status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("vggt_1b, small or tiny")));
}

TEST(VggtConfig, ValidateNamesTheViolatedField) {
  EXPECT_OK(VggtConfig::Vggt1B().Validate());
  EXPECT_OK(VggtConfig::Small().Validate());
  EXPECT_OK(VggtConfig::Tiny().Validate());
  EXPECT_OK(TinyFixtureDims().Validate());

  VggtConfig c = TinyFixtureDims();
  c.num_heads = 3;
  EXPECT_THAT(c.Validate(), StatusIs(StatusCode::kInvalidArgument,
                                     AllOf(HasSubstr("VggtConfig.num_heads"), HasSubstr("64"))));
  c = TinyFixtureDims();
  c.num_heads = 8;  // head dim 8 is fine, 64/32 = 2 is not
  EXPECT_OK(c.Validate());
  c.num_heads = 32;
  EXPECT_THAT(c.Validate(), StatusIs(StatusCode::kInvalidArgument,
                                     AllOf(HasSubstr("VggtConfig.num_heads"), HasSubstr("RoPE"))));
  c = TinyFixtureDims();
  c.img_size = 130;
  EXPECT_THAT(c.Validate(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("VggtConfig.img_size: 130")));
  c = TinyFixtureDims();
  c.dino_embed_dim = 32;
  EXPECT_THAT(c.Validate(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("VggtConfig.dino_embed_dim")));
  c = TinyFixtureDims();
  c.dpt_layers = {0, 1, 2, 4};
  EXPECT_THAT(c.Validate(),
              StatusIs(StatusCode::kInvalidArgument, AllOf(HasSubstr("VggtConfig.dpt_layers[3]"),
                                                           HasSubstr("outside [0, depth = 4)"))));
  c = TinyFixtureDims();
  c.dpt_out_channels = {16, 32, 64};
  EXPECT_THAT(c.Validate(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("VggtConfig.dpt_out_channels")));
  c = TinyFixtureDims();
  c.camera_heads = 3;
  EXPECT_THAT(c.Validate(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("VggtConfig.camera_heads")));
  c = TinyFixtureDims();
  c.depth = 0;
  EXPECT_THAT(c.Validate(), StatusIs(StatusCode::kInvalidArgument,
                                     HasSubstr("VggtConfig.depth: must be positive, got 0")));
  c = TinyFixtureDims();
  c.dpt_features = 20;
  EXPECT_THAT(c.Validate(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("VggtConfig.dpt_features: 20")));
}

TEST(VggtConfig, SmallModelIsDeterministicBySeedAndTrainsEveryHead) {
  const VggtConfig config = VggtConfig::Small();
  ASSERT_OK_AND_ASSIGN(std::shared_ptr<Vggt> a, CreateVggt(config, 11));
  ASSERT_OK_AND_ASSIGN(std::shared_ptr<Vggt> b, CreateVggt(config, 11));
  ASSERT_OK_AND_ASSIGN(std::shared_ptr<Vggt> c, CreateVggt(config, 12));
  int64_t parameters = 0;
  const auto pa = a->named_parameters();
  const auto pb = b->named_parameters();
  const auto pc = c->named_parameters();
  bool any_differs = false;
  for (size_t i = 0; i < pa.size(); ++i) {
    parameters += pa[i].value().numel();
    EXPECT_TRUE(at::equal(pa[i].value(), pb[i].value())) << pa[i].key();
    EXPECT_TRUE(at::isfinite(pa[i].value()).all().item<bool>()) << pa[i].key();
    any_differs = any_differs || !at::equal(pa[i].value(), pc[i].value());
  }
  EXPECT_TRUE(any_differs);
  std::printf("[small] %zu tensors, %lld parameters\n", pa.size(),
              static_cast<long long>(parameters));
  EXPECT_LT(parameters, 5000000);

  // One training step's worth of gradients on 2 frames of 56x70.
  colon3r::ManualSeedCpu(3);
  const at::Tensor images = at::rand({1, 2, 3, 56, 70});
  ASSERT_OK_AND_ASSIGN(VggtOutput out, a->Forward(images));
  EXPECT_EQ(out.depth.sizes(), (at::IntArrayRef{1, 2, 56, 70, 1}));
  EXPECT_EQ(out.world_points.sizes(), (at::IntArrayRef{1, 2, 56, 70, 3}));
  EXPECT_EQ(out.pose_enc.sizes(), (at::IntArrayRef{1, 2, 9}));
  EXPECT_TRUE(out.depth_conf.gt(1).all().item<bool>());
  EXPECT_TRUE(out.depth.gt(0).all().item<bool>());
  // Iteration k of the camera head sees the detached sum of steps < k, so only the first
  // iteration reaches empty_pose_tokens: every iteration enters the loss (as in VGGT's).
  at::Tensor loss = out.depth.mean() + out.world_points.abs().mean() + out.depth_conf.mean() +
                    out.world_points_conf.mean();
  for (const at::Tensor& pose : out.pose_enc_list) loss = loss + pose.abs().mean();
  loss.backward();
  for (const auto& item : a->named_parameters()) {
    if (item.key() == "aggregator.patch_embed.mask_token") continue;  // unused in forward
    const at::Tensor& grad = item.value().grad();
    ASSERT_TRUE(grad.defined()) << item.key();
    EXPECT_TRUE(at::isfinite(grad).all().item<bool>()) << item.key();
  }
}

}  // namespace
}  // namespace colon3r::model
