#include "colon3r/model/checkpoint.hpp"
#include "colon3r/tensor/torch_compat.hpp"

#include <ATen/ATen.h>

#include <map>
#include <string>
#include <utility>
#include <vector>

#include "colon3r/core/check.hpp"
#include "colon3r/tensor/tensor_io.hpp"
#include "colon3r/testing/paths.hpp"
#include "colon3r/testing/status_matchers.hpp"
#include "test_util.hpp"

namespace colon3r::model {
namespace {

using ::colon3r::testing::StatusIs;
using ::colon3r::testing::TempDir;
using ::testing::AllOf;
using ::testing::HasSubstr;
using ::testing::Not;

using TensorList = std::vector<std::pair<std::string, at::Tensor>>;

// The fixture weights as (name, tensor) plus its metadata.
struct Weights {
  TensorList tensors;
  std::map<std::string, std::string> metadata;
};

Weights ReadFixtureWeights() {
  Weights w;
  auto file = SafetensorsFile::Open(test_util::TinyWeightsPath());
  COLON3R_CHECK(file.ok()) << file.status();
  w.metadata = file->metadata();
  for (const std::string& name : file->names()) {
    auto t = ReadTensor(*file, name);
    COLON3R_CHECK(t.ok()) << t.status();
    w.tensors.emplace_back(name, *t);
  }
  return w;
}

std::string WriteWeights(const TempDir& dir, const std::string& name, const Weights& w) {
  const std::string path = dir.File(name);
  const Status status = WriteSafetensorsFile(path, w.tensors, w.metadata);
  COLON3R_CHECK(status.ok()) << status;
  return path;
}

std::shared_ptr<Vggt> TinyModel() {
  auto file = SafetensorsFile::Open(test_util::TinyWeightsPath());
  COLON3R_CHECK(file.ok()) << file.status();
  auto config = ReadVggtConfig(*file);
  COLON3R_CHECK(config.ok()) << config.status();
  return std::make_shared<Vggt>(*config);
}

TEST(VggtCheckpoint, LoadsTheFixtureStrictlyInBothPrecisions) {
  for (at::ScalarType dtype : {at::kFloat, at::kDouble}) {
    ASSERT_OK_AND_ASSIGN(std::shared_ptr<Vggt> model,
                         LoadVggt(test_util::TinyWeightsPath(), dtype));
    EXPECT_EQ(model->dtype(), dtype);
    EXPECT_TRUE(model->kept_tensors().empty());
    ASSERT_OK_AND_ASSIGN(auto reference, ReadSafetensorsFile(test_util::TinyWeightsPath()));
    for (const auto& item : model->named_parameters()) {
      ASSERT_TRUE(reference.count(item.key())) << item.key();
      EXPECT_TRUE(at::equal(item.value(), reference.at(item.key()).to(dtype))) << item.key();
    }
  }
}

TEST(VggtCheckpoint, ConfigFromMetadataAgreesWithTheTensorShapes) {
  ASSERT_OK_AND_ASSIGN(SafetensorsFile file, SafetensorsFile::Open(test_util::TinyWeightsPath()));
  ASSERT_OK_AND_ASSIGN(VggtConfig config, ReadVggtConfig(file));
  EXPECT_OK(ValidateConfigAgainstWeights(config, file));

  VggtConfig wrong = config;
  wrong.dpt_features = 16;
  EXPECT_THAT(
      ValidateConfigAgainstWeights(wrong, file),
      StatusIs(StatusCode::kInvalidArgument,
               AllOf(HasSubstr("tensor 'depth_head.scratch.layer1_rn.weight'"),
                     HasSubstr("has shape [32,16,3,3]"), HasSubstr("expects [16,16,3,3]"))));
  wrong = config;
  wrong.depth = 5;
  EXPECT_THAT(ValidateConfigAgainstWeights(wrong, file),
              StatusIs(StatusCode::kInvalidArgument,
                       AllOf(HasSubstr("36 missing key(s)"),
                             HasSubstr("aggregator.frame_blocks.4.attn.k_norm.bias"),
                             HasSubstr("0 unexpected key(s)"))));
}

TEST(VggtCheckpoint, StrictLoadingRejectsARenamedTensor) {
  TempDir dir;
  Weights w = ReadFixtureWeights();
  for (auto& [name, tensor] : w.tensors) {
    if (name == "camera_head.embed_pose.weight") name = "camera_head.embed_pose.weights";
  }
  const std::string path = WriteWeights(dir, "renamed.safetensors", w);
  auto model = TinyModel();
  EXPECT_THAT(LoadVggtWeights(path, *model),
              StatusIs(StatusCode::kInvalidArgument,
                       AllOf(HasSubstr("1 missing key(s) [camera_head.embed_pose.weight]"),
                             HasSubstr("1 unexpected key(s) [camera_head.embed_pose.weights]"))));
  EXPECT_THAT(LoadVggt(path).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("camera_head.embed_pose.weights")));
}

TEST(VggtCheckpoint, StrictLoadingRejectsAReshapedTensor) {
  TempDir dir;
  Weights w = ReadFixtureWeights();
  for (auto& [name, tensor] : w.tensors) {
    if (name == "aggregator.global_blocks.2.attn.qkv.weight") tensor = tensor.t().contiguous();
  }
  const std::string path = WriteWeights(dir, "reshaped.safetensors", w);
  auto model = TinyModel();
  ASSERT_OK(LoadVggtWeights(test_util::TinyWeightsPath(), *model));
  const at::Tensor before =
      model->named_parameters()["aggregator.global_blocks.2.attn.qkv.weight"].clone();
  EXPECT_THAT(LoadVggtWeights(path, *model),
              StatusIs(StatusCode::kInvalidArgument,
                       AllOf(HasSubstr("tensor 'aggregator.global_blocks.2.attn.qkv.weight'"),
                             HasSubstr("has shape [64,192]"), HasSubstr("expects [192,64]"))));
  EXPECT_TRUE(
      at::equal(before, model->named_parameters()["aggregator.global_blocks.2.attn.qkv.weight"]));
}

TEST(VggtCheckpoint, ErrorListsTheFirstTenUnexpectedKeysAndTheCount) {
  TempDir dir;
  Weights w = ReadFixtureWeights();
  for (int i = 0; i < 12; ++i) w.tensors.emplace_back("extra." + std::to_string(i), at::zeros({2}));
  const std::string path = WriteWeights(dir, "extra.safetensors", w);
  auto model = TinyModel();
  EXPECT_THAT(LoadVggtWeights(path, *model),
              StatusIs(StatusCode::kInvalidArgument,
                       AllOf(HasSubstr("0 missing key(s)"), HasSubstr("12 unexpected key(s)"),
                             HasSubstr("extra.0, extra.1"), HasSubstr(", ...]"),
                             Not(HasSubstr("extra.9, extra.10, extra.11")))));
}

TEST(VggtCheckpoint, AcceptsBfloat16AndFloat16Files) {
  TempDir dir;
  const Weights original = ReadFixtureWeights();
  for (at::ScalarType stored : {at::kBFloat16, at::kHalf}) {
    Weights w = original;
    for (auto& [name, tensor] : w.tensors) tensor = tensor.to(stored);
    const std::string path = WriteWeights(dir, std::string("w_") + c10::toString(stored), w);
    for (at::ScalarType dtype : {at::kFloat, at::kDouble}) {
      ASSERT_OK_AND_ASSIGN(std::shared_ptr<Vggt> model, LoadVggt(path, dtype));
      const auto params = model->named_parameters();
      for (const auto& [name, tensor] : original.tensors) {
        EXPECT_TRUE(at::equal(params[name], tensor.to(stored).to(dtype)))
            << name << " from " << c10::toString(stored);
      }
    }
  }
}

TEST(VggtCheckpoint, KeepsTrackHeadTensorsAsideAndSavesThemBack) {
  TempDir dir;
  Weights w = ReadFixtureWeights();
  colon3r::ManualSeedCpu(5);
  const at::Tensor query_ref = at::randn({1, 2, 388}).to(at::kBFloat16);
  const at::Tensor fmap_norm = at::randn({128});
  w.tensors.emplace_back("track_head.tracker.query_ref_token", query_ref);
  w.tensors.emplace_back("track_head.tracker.fmap_norm.weight", fmap_norm);
  const std::string path = WriteWeights(dir, "with_track.safetensors", w);

  ASSERT_OK_AND_ASSIGN(std::shared_ptr<Vggt> model, LoadVggt(path, at::kDouble));
  ASSERT_EQ(model->kept_tensors().size(), 2u);
  const at::Tensor& kept = model->kept_tensors().at("track_head.tracker.query_ref_token");
  EXPECT_EQ(kept.scalar_type(), at::kBFloat16);
  EXPECT_TRUE(at::equal(kept, query_ref));

  const std::string saved = dir.File("saved.safetensors");
  ASSERT_OK(SaveVggtWeights(saved, *model, at::kFloat));
  ASSERT_OK_AND_ASSIGN(SafetensorsFile file, SafetensorsFile::Open(saved));
  EXPECT_EQ(file.size(), 347u + 2u);
  ASSERT_OK_AND_ASSIGN(VggtConfig config, ReadVggtConfig(file));
  EXPECT_EQ(config, model->config());
  ASSERT_OK_AND_ASSIGN(auto read, ReadSafetensorsFile(saved));
  EXPECT_EQ(read.at("track_head.tracker.query_ref_token").scalar_type(), at::kBFloat16);
  EXPECT_TRUE(at::equal(read.at("track_head.tracker.query_ref_token"), query_ref));
  EXPECT_TRUE(at::equal(read.at("track_head.tracker.fmap_norm.weight"), fmap_norm));
  for (const auto& [name, tensor] : w.tensors) {
    ASSERT_TRUE(read.count(name)) << name;
    EXPECT_EQ(read.at(name).scalar_type(), tensor.scalar_type()) << name;
    EXPECT_TRUE(at::equal(read.at(name), tensor)) << name;
  }

  // Saved in float64 and reloaded: the same model.
  const std::string saved64 = dir.File("saved64.safetensors");
  ASSERT_OK(SaveVggtWeights(saved64, *model));
  ASSERT_OK_AND_ASSIGN(std::shared_ptr<Vggt> again, LoadVggt(saved64, at::kDouble));
  const auto a = model->named_parameters();
  const auto b = again->named_parameters();
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) EXPECT_TRUE(at::equal(a[i].value(), b[i].value()));
  EXPECT_EQ(again->kept_tensors().size(), 2u);
}

TEST(VggtCheckpoint, RefusesIntegerTensorsAndBadDtypes) {
  TempDir dir;
  Weights w = ReadFixtureWeights();
  for (auto& [name, tensor] : w.tensors) {
    if (name == "camera_head.empty_pose_tokens") tensor = tensor.to(at::kInt);
  }
  const std::string path = WriteWeights(dir, "int.safetensors", w);
  auto model = TinyModel();
  EXPECT_THAT(LoadVggtWeights(path, *model),
              StatusIs(StatusCode::kInvalidArgument,
                       AllOf(HasSubstr("camera_head.empty_pose_tokens"), HasSubstr("I32"))));
  EXPECT_THAT(LoadVggt(test_util::TinyWeightsPath(), at::kHalf).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("float32 or float64")));
  EXPECT_THAT(LoadVggt(dir.File("absent.safetensors")).status(), Not(::colon3r::testing::IsOk()));
}

}  // namespace
}  // namespace colon3r::model
