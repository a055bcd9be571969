#include "colon3r/model/checkpoint_manifest.hpp"

#include <ATen/ATen.h>
#include <c10/core/GradMode.h>
#include <google/protobuf/util/message_differencer.h>

#include <map>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "colon3r/core/check.hpp"
#include "colon3r/model/checkpoint.hpp"
#include "colon3r/model/lora.hpp"
#include "colon3r/tensor/tensor_io.hpp"
#include "colon3r/tensor/torch_compat.hpp"
#include "colon3r/testing/paths.hpp"
#include "colon3r/testing/status_matchers.hpp"
#include "test_util.hpp"

namespace colon3r::model {
namespace {

using ::colon3r::testing::StatusIs;
using ::colon3r::testing::TempDir;
using ::google::protobuf::util::MessageDifferencer;
using ::testing::AllOf;
using ::testing::HasSubstr;

LoraOptions SmallLora(double alpha = 6) {
  LoraOptions options;
  options.rank = 3;
  options.alpha = alpha;
  options.last_global_blocks = 2;
  return options;
}

std::shared_ptr<Vggt> TinyModel(std::optional<LoraOptions> lora = std::nullopt) {
  auto loaded = LoadVggt(test_util::TinyWeightsPath(), at::kDouble);
  COLON3R_CHECK(loaded.ok()) << loaded.status();
  std::shared_ptr<Vggt> model = *loaded;
  if (lora.has_value()) {
    COLON3R_CHECK(ApplyLora(*model, *lora, 31).ok()) << "ApplyLora";
    colon3r::ManualSeedCpu(32);
    c10::NoGradGuard no_grad;
    for (auto& item : model->named_parameters()) {
      if (IsLoraKey(item.key())) item.value().add_(at::randn_like(item.value()) * 0.05);
    }
  }
  return model;
}

CheckpointManifest ExampleManifest() {
  CheckpointManifest m;
  m.set_step(1234);
  m.set_stage(checkpoint::STAGE_ADAPT);
  m.set_created_utc("2025-01-31T12:00:00Z");
  m.set_parent("runs/source/theta0.safetensors");
  checkpoint::DataProvenance* source = m.add_data();
  source->set_dataset("simulator/synthetic");
  source->set_format("simulator");
  source->set_path("configs/simulator/synthetic.pbtxt");
  source->set_seed(7);
  source->set_frames(800);
  source->set_domain("source");
  checkpoint::DataProvenance* target = m.add_data();
  target->set_dataset("C3VD");
  target->set_format("c3vd");
  target->set_path("/data/c3vd");
  target->set_seed(8);
  target->set_frames(4000);
  target->set_domain("target");
  return m;
}

TEST(Checkpoint, RoundTripsLoraTensorsBitExactlyAndTheManifest) {
  TempDir dir;
  auto model = TinyModel(SmallLora());
  const std::string path = dir.File("adapted.safetensors");
  ASSERT_OK(SaveCheckpoint(path, *model, ExampleManifest()));

  ASSERT_OK_AND_ASSIGN(Checkpoint loaded, LoadCheckpoint(path, at::kDouble));
  const auto expected = model->named_parameters();
  const auto actual = loaded.model->named_parameters();
  ASSERT_EQ(actual.size(), expected.size());
  for (const auto& item : expected) {
    ASSERT_TRUE(actual.contains(item.key())) << item.key();
    EXPECT_TRUE(at::equal(actual[item.key()], item.value())) << item.key();
  }
  ASSERT_OK_AND_ASSIGN(std::optional<LoraOptions> lora, AppliedLora(*loaded.model));
  ASSERT_TRUE(lora.has_value());
  EXPECT_EQ(*lora, SmallLora());

  const CheckpointManifest& m = loaded.manifest;
  ASSERT_OK_AND_ASSIGN(CheckpointManifest completed, CompleteManifest(*model, ExampleManifest()));
  EXPECT_TRUE(MessageDifferencer::Equals(m, completed)) << m.DebugString();
  EXPECT_EQ(m.step(), 1234);
  EXPECT_EQ(m.stage(), checkpoint::STAGE_ADAPT);
  EXPECT_EQ(m.created_utc(), "2025-01-31T12:00:00Z");
  EXPECT_EQ(m.parent(), "runs/source/theta0.safetensors");
  ASSERT_EQ(m.data_size(), 2);
  EXPECT_EQ(m.data(1).dataset(), "C3VD");
  EXPECT_EQ(m.data(1).path(), "/data/c3vd");
  EXPECT_EQ(m.data(0).seed(), 7u);
  EXPECT_EQ(m.data(1).frames(), 4000);
  EXPECT_EQ(m.model_config_json(), model->config().ToJson());
  EXPECT_EQ(m.lora().rank(), 3);
  EXPECT_EQ(m.lora().alpha(), 6.0);
  EXPECT_EQ(m.lora().last_global_blocks(), 2);
  EXPECT_EQ(m.torch_version(), TorchVersionString());
  EXPECT_FALSE(m.colon3r_version().empty());

  // One file: the manifest is text in the header next to the config.
  ASSERT_OK_AND_ASSIGN(SafetensorsFile file, SafetensorsFile::Open(path));
  EXPECT_EQ(file.metadata().count(kManifestMetadataKey), 1u);
  EXPECT_EQ(file.metadata().count(kConfigMetadataKey), 1u);
  EXPECT_THAT(file.metadata().at(kManifestMetadataKey), HasSubstr("stage: STAGE_ADAPT"));
}

TEST(Checkpoint, FillsTheCreationTimeWhenUnset) {
  auto model = TinyModel();
  CheckpointManifest m = ExampleManifest();
  m.clear_created_utc();
  ASSERT_OK_AND_ASSIGN(CheckpointManifest completed, CompleteManifest(*model, m));
  EXPECT_EQ(completed.created_utc().size(), 20u);  // 2025-01-31T12:00:00Z
  EXPECT_EQ(completed.created_utc().back(), 'Z');
  EXPECT_FALSE(completed.has_lora());
}

TEST(Checkpoint, LoraKeysIntoAModelWithoutLoraAreAnErrorNamingThem) {
  TempDir dir;
  auto adapted = TinyModel(SmallLora());
  const std::string path = dir.File("adapted.safetensors");
  ASSERT_OK(SaveCheckpoint(path, *adapted, ExampleManifest()));

  auto plain = TinyModel();
  const at::Tensor before = plain->depth_head().parameters()[0].clone();
  const auto expected_error = StatusIs(
      StatusCode::kInvalidArgument,
      AllOf(HasSubstr("LoRA adapters do not match"), HasSubstr("8 LoRA key(s) only in the file"),
            HasSubstr("aggregator.global_blocks.3.attn.qkv.lora_A"),
            HasSubstr("aggregator.global_blocks.2.attn.proj.lora_B")));
  EXPECT_THAT(LoadCheckpointInto(path, *plain), expected_error);
  EXPECT_THAT(LoadVggtWeights(path, *plain), expected_error);
  EXPECT_THAT(LoadVggt(path, at::kDouble), expected_error);
  EXPECT_TRUE(at::equal(plain->depth_head().parameters()[0], before));  // unchanged
}

TEST(Checkpoint, AModelWithLoraRefusesAFileWithoutItNamingTheMissingKeys) {
  TempDir dir;
  auto plain = TinyModel();
  const std::string path = dir.File("plain.safetensors");
  CheckpointManifest m = ExampleManifest();
  m.set_stage(checkpoint::STAGE_SOURCE);
  ASSERT_OK(SaveCheckpoint(path, *plain, m));
  ASSERT_OK_AND_ASSIGN(Checkpoint loaded, LoadCheckpoint(path, at::kDouble));
  EXPECT_FALSE(HasLora(*loaded.model));
  EXPECT_FALSE(loaded.manifest.has_lora());

  auto adapted = TinyModel(SmallLora());
  const auto expected_error = StatusIs(
      StatusCode::kInvalidArgument,
      AllOf(HasSubstr("LoRA adapters do not match"), HasSubstr("8 LoRA key(s) only in the model"),
            HasSubstr("aggregator.global_blocks.3.attn.proj.lora_B")));
  EXPECT_THAT(LoadCheckpointInto(path, *adapted), expected_error);
  EXPECT_THAT(LoadVggtWeights(path, *adapted), expected_error);
}

TEST(Checkpoint, RefusesLoraOptionsThatDifferFromTheFile) {
  TempDir dir;
  auto adapted = TinyModel(SmallLora(/*alpha=*/6));
  const std::string path = dir.File("adapted.safetensors");
  ASSERT_OK(SaveCheckpoint(path, *adapted, ExampleManifest()));
  // Same tensors, another scale: only the manifest can tell.
  auto other_alpha = TinyModel(SmallLora(/*alpha=*/12));
  EXPECT_THAT(
      LoadCheckpointInto(path, *other_alpha),
      StatusIs(StatusCode::kInvalidArgument,
               AllOf(HasSubstr("manifest.lora"), HasSubstr("alpha 6"), HasSubstr("alpha 12"))));
  LoraOptions rank4 = SmallLora();
  rank4.rank = 4;
  EXPECT_THAT(LoadCheckpointInto(path, *TinyModel(rank4)),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("rank 3")));
}

TEST(Checkpoint, RefusesAManifestThatContradictsTheModel) {
  auto plain = TinyModel();
  CheckpointManifest m = ExampleManifest();
  *m.mutable_lora() = ToLoraConfig(SmallLora());
  EXPECT_THAT(CompleteManifest(*plain, m),
              StatusIs(StatusCode::kInvalidArgument,
                       HasSubstr("CheckpointManifest.lora = {rank 3, alpha 6, last_global_blocks "
                                 "2}: the model has no LoRA adapters")));
  m = ExampleManifest();
  m.set_model_config_json("{}");
  EXPECT_THAT(SaveCheckpoint("/nonexistent/x.safetensors", *plain, m),
              StatusIs(StatusCode::kInvalidArgument,
                       HasSubstr("CheckpointManifest.model_config_json = {}")));
}

TEST(Checkpoint, PlainWeightsHaveNoManifestAndBadManifestsAreRefused) {
  EXPECT_THAT(ReadCheckpointManifest(test_util::TinyWeightsPath()),
              StatusIs(StatusCode::kNotFound, HasSubstr("no \"manifest\"")));
  EXPECT_THAT(LoadCheckpoint(test_util::TinyWeightsPath()),
              StatusIs(StatusCode::kNotFound, HasSubstr("use LoadVggt")));

  TempDir dir;
  const std::string path = dir.File("bad.safetensors");
  ASSERT_OK(SaveVggtWeights(path, *TinyModel(), std::nullopt,
                            {{kManifestMetadataKey, "step: 3\nbogus_field: 1\n"}}));
  EXPECT_THAT(ReadCheckpointManifest(path),
              StatusIs(StatusCode::kInvalidArgument,
                       AllOf(HasSubstr("__metadata__ manifest:2"), HasSubstr("bogus_field"))));
  EXPECT_THAT(SaveVggtWeights(path, *TinyModel(), std::nullopt, {{kConfigMetadataKey, "{}"}}),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("must not contain \"config\"")));
}

TEST(Checkpoint, AMergedModelSavesThePlainVggtStateDict) {
  TempDir dir;
  auto model = TinyModel(SmallLora());
  MergeLora(*model);
  const std::string path = dir.File("merged.safetensors");
  ASSERT_OK(SaveCheckpoint(path, *model, ExampleManifest()));
  ASSERT_OK_AND_ASSIGN(std::shared_ptr<Vggt> plain, LoadVggt(path, at::kDouble));
  EXPECT_FALSE(HasLora(*plain));
  for (const auto& item : model->named_parameters()) {
    EXPECT_TRUE(at::equal(plain->named_parameters()[item.key()], item.value())) << item.key();
  }
  ASSERT_OK_AND_ASSIGN(CheckpointManifest m, ReadCheckpointManifest(path));
  EXPECT_FALSE(m.has_lora());
}

}  // namespace
}  // namespace colon3r::model
