// Specifications of the single-process trainer (pipeline/trainer.hpp): a run stopped with
// TrainOptions.stop_after and started again reproduces the uninterrupted run bit for bit (log
// lines and final weights), for stage 1 (TrainSource) and stage 2 (Adapt, teacher and gate
// included), also after a log line cut by a kill; the gradient routing of METHOD.md Eq. 4 (a
// target-only step leaves the camera and point heads bit-identical); configuration errors name
// the field.
#include "colon3r/pipeline/trainer.hpp"

#include <ATen/ATen.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <string>
#include <vector>

#include "colon3r/adaptation/run.hpp"
#include "colon3r/core/safetensors.hpp"
#include "colon3r/data/simulator.hpp"
#include "colon3r/data/windows.hpp"
#include "colon3r/geometry/camera_models.hpp"
#include "colon3r/geometry/cross_view.hpp"
#include "colon3r/idl/colon3r_config.pb.h"
#include "colon3r/model/lora.hpp"
#include "colon3r/model/parameter_groups.hpp"
#include "colon3r/model/vggt.hpp"
#include "colon3r/model/vggt_config.hpp"
#include "colon3r/tensor/tensor_io.hpp"
#include "colon3r/testing/paths.hpp"
#include "colon3r/testing/status_matchers.hpp"
#include "colon3r/training/adamw.hpp"
#include "colon3r/training/target_losses.hpp"
#include "colon3r/training/vggt_losses.hpp"

namespace colon3r::pipeline {
namespace {

namespace fs = std::filesystem;
using ::colon3r::testing::StatusIs;
using ::colon3r::testing::TempDir;
using ::testing::AllOf;
using ::testing::HasSubstr;

constexpr int kWidth = 112, kHeight = 84;  // the tiny model's input size: no resizing
constexpr int kFrames = 12;                // 3 non-overlapping 4-frame windows per sequence

// `frames` frames of a simulator domain written in `format` at `out`.
void Simulate(const std::string& domain, data::DatasetFormat format, uint64_t seed,
              const std::string& out) {
  ASSERT_OK_AND_ASSIGN(data::SimulatorOptions options, data::LoadSimulatorPreset(domain));
  options.threads = 2;
  ASSERT_OK_AND_ASSIGN(const data::ColonSimulator sim, data::ColonSimulator::Create(options, seed));
  ASSERT_OK_AND_ASSIGN(data::Sequence seq, sim.Render(kFrames, kWidth, kHeight));
  seq.name = fs::path(out).filename().string();
  ASSERT_OK(data::WriteDataset(format, seq, out));
}

std::vector<std::string> ReadLines(const std::string& path) {
  std::vector<std::string> lines;
  std::ifstream in(path);
  std::string line;
  while (std::getline(in, line)) lines.push_back(line);
  return lines;
}

std::vector<nlohmann::json> ParseLines(const std::vector<std::string>& lines) {
  std::vector<nlohmann::json> out;
  for (const std::string& line : lines) out.push_back(nlohmann::json::parse(line));
  return out;
}

// Every tensor of two safetensors files equal (same keys, shapes, dtypes and bits).
void ExpectSameTensors(const std::string& a, const std::string& b) {
  ASSERT_OK_AND_ASSIGN(const auto ta, ReadSafetensorsFile(a));
  ASSERT_OK_AND_ASSIGN(const auto tb, ReadSafetensorsFile(b));
  ASSERT_FALSE(ta.empty());
  std::set<std::string> ka, kb;
  for (const auto& [k, t] : ta) ka.insert(k);
  for (const auto& [k, t] : tb) kb.insert(k);
  ASSERT_EQ(ka, kb);
  int differ = 0;
  for (const auto& [k, t] : ta) {
    const at::Tensor& u = tb.at(k);
    if (t.scalar_type() != u.scalar_type() || !at::equal(t, u)) {
      ADD_FAILURE() << "tensor " << k << " differs between " << a << " and " << b;
      if (++differ > 5) return;
    }
  }
}

// Both logs have the same lines, text for text (every double printed round-trip exactly by
// nlohmann::json, so equal text is equal bits); on a difference, the first differing line.
void ExpectSameLog(const std::string& expected_path, const std::string& actual_path,
                   int64_t updates) {
  const std::vector<std::string> expected = ReadLines(expected_path);
  const std::vector<std::string> actual = ReadLines(actual_path);
  ASSERT_EQ(expected.size(), static_cast<size_t>(updates)) << expected_path;
  ASSERT_EQ(actual.size(), expected.size()) << actual_path;
  for (size_t i = 0; i < expected.size(); ++i) {
    ASSERT_EQ(actual[i], expected[i]) << "line " << i + 1 << " of " << actual_path;
  }
  // The same through the parsed values: update numbers 1..N, every number compared with ==.
  const auto je = ParseLines(expected);
  const auto ja = ParseLines(actual);
  for (size_t i = 0; i < je.size(); ++i) {
    EXPECT_EQ(je[i]["update"].get<int64_t>(), static_cast<int64_t>(i + 1));
    for (const auto& [key, value] : je[i].items()) {
      ASSERT_TRUE(ja[i].contains(key)) << key << " at line " << i + 1;
      if (value.is_number_float()) {
        EXPECT_EQ(ja[i][key].get<double>(), value.get<double>()) << key << " at line " << i + 1;
      } else {
        EXPECT_EQ(ja[i][key], value) << key << " at line " << i + 1;
      }
    }
  }
}

class TrainerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    Simulate("phantom", data::DatasetFormat::kC3vd, 1, data_ + "/phantom");
    if (HasFatalFailure()) return;
    Simulate("synthetic", data::DatasetFormat::kSimcol3d, 2, data_ + "/synthetic");
  }

  // Tiny model from scratch, 4-frame windows of both source domains, 6 stage-1 updates with a
  // state file every 2, one intra-op thread (bitwise reproducibility).
  config::Colon3rConfig Config(const std::string& run_dir) const {
    config::Colon3rConfig c;
    c.mutable_logging()->set_level("warn");
    c.set_seed(7);
    c.mutable_model()->set_preset("tiny");
    c.mutable_model()->set_image_size(kWidth);
    c.mutable_window()->set_frames(4);
    config::SourceConfig* source = c.mutable_source();
    source->set_updates(6);
    source->mutable_optimizer()->set_peak_lr(1e-3);
    source->mutable_optimizer()->set_warmup_updates(2);
    c.mutable_optimizer()->set_peak_lr(3e-4);
    c.mutable_optimizer()->set_warmup_updates(2);
    c.mutable_lora()->set_rank(4);
    c.mutable_lora()->set_alpha(4);
    c.mutable_lora()->set_last_global_blocks(4);
    config::AdaptationConfig* a = c.mutable_adaptation();
    a->set_updates(5);
    a->set_source_microbatches(2);
    a->set_mode("colon3r");
    a->mutable_gate()->set_hold_updates(2);
    a->mutable_gate()->set_ema_momentum(0.9);
    config::DatasetConfig* phantom = c.mutable_data()->add_source();
    phantom->set_format("c3vd");
    phantom->set_root(data_ + "/phantom");
    config::DatasetConfig* synthetic = c.mutable_data()->add_source();
    synthetic->set_format("simcol3d");
    synthetic->set_root(data_ + "/synthetic");
    c.mutable_data()->mutable_target()->set_format("video");
    c.mutable_data()->mutable_target()->set_root(data_ + "/invivo");
    c.mutable_run()->set_dir(run_dir);
    c.mutable_run()->set_checkpoint_every(2);
    c.mutable_run()->set_threads(1);
    return c;
  }

  TempDir dir_;
  std::string data_ = dir_.File("data");
};

// ---------------------------------------------------------------- stage 1

TEST_F(TrainerTest, SourceRunStoppedAndResumedEqualsTheUninterruptedRun) {
  const config::Colon3rConfig a = Config(dir_.File("a"));
  ASSERT_OK_AND_ASSIGN(const TrainResult ra, TrainSource(a));
  EXPECT_EQ(ra.name, "theta0");
  EXPECT_EQ(ra.updates_done, 6);
  EXPECT_EQ(ra.resumed_from, 0);
  EXPECT_EQ(ra.log_path, dir_.File("a") + "/logs/theta0.jsonl");
  EXPECT_EQ(ra.weights_path, dir_.File("a") + "/checkpoints/theta0.safetensors");
  ASSERT_TRUE(fs::is_regular_file(ra.weights_path));
  EXPECT_TRUE(fs::is_regular_file(ra.state_path));
  {
    const auto lines = ParseLines(ReadLines(ra.log_path));
    ASSERT_EQ(lines.size(), 6u);
    for (const auto& j : lines) {
      EXPECT_EQ(j["stage"], "train-source");
      ASSERT_TRUE(j.contains("objective")) << j.dump();
      EXPECT_TRUE(std::isfinite(j["objective"].get<double>())) << j.dump();
      EXPECT_GE(j["window"].get<int64_t>(), 0);
      EXPECT_LT(j["window"].get<int64_t>(), 6);  // 3 + 3 windows of 4 frames
    }
  }

  const config::Colon3rConfig b = Config(dir_.File("b"));
  TrainOptions stop;
  stop.stop_after = 3;
  ASSERT_OK_AND_ASSIGN(const TrainResult rb1, TrainSource(b, stop));
  EXPECT_EQ(rb1.updates_done, 3);
  EXPECT_TRUE(rb1.weights_path.empty()) << "stopped early: no final weights";
  EXPECT_FALSE(fs::exists(dir_.File("b") + "/checkpoints/theta0.safetensors"));
  ASSERT_TRUE(fs::is_regular_file(rb1.state_path));
  ASSERT_EQ(ReadLines(rb1.log_path).size(), 3u);

  ASSERT_OK_AND_ASSIGN(const TrainResult rb2, TrainSource(b));
  EXPECT_EQ(rb2.resumed_from, 3) << "the state file written at the stop";
  EXPECT_EQ(rb2.updates_done, 6);
  EXPECT_EQ(rb2.final_loss, ra.final_loss);
  ExpectSameLog(ra.log_path, rb2.log_path, 6);
  ASSERT_TRUE(fs::is_regular_file(rb2.weights_path));
  ExpectSameTensors(ra.weights_path, rb2.weights_path);
  ExpectSameTensors(ra.state_path, rb2.state_path);

  // Started once more, the finished run has nothing left to do and says so.
  ASSERT_OK_AND_ASSIGN(const TrainResult rb3, TrainSource(b));
  EXPECT_EQ(rb3.resumed_from, 6);
  EXPECT_EQ(rb3.updates_done, 6);
  EXPECT_EQ(rb3.weights_path, rb2.weights_path);
  ExpectSameLog(ra.log_path, rb3.log_path, 6);
  ExpectSameTensors(ra.weights_path, rb3.weights_path);
}

TEST_F(TrainerTest, SourceResumeAfterALogLineCutByAKillReproducesTheLog) {
  const config::Colon3rConfig a = Config(dir_.File("a"));
  ASSERT_OK_AND_ASSIGN(const TrainResult ra, TrainSource(a));
  const std::vector<std::string> expected = ReadLines(ra.log_path);
  ASSERT_EQ(expected.size(), 6u);

  // A kill during update 4, after the checkpoint of update 2: the state file is at 2, the log
  // has the (complete) line of update 3 and half of the line of update 4.
  const config::Colon3rConfig b = Config(dir_.File("b"));
  TrainOptions stop;
  stop.stop_after = 2;
  ASSERT_OK_AND_ASSIGN(const TrainResult rb1, TrainSource(b, stop));
  const std::string saved = dir_.File("state_at_2.safetensors");
  fs::copy_file(rb1.state_path, saved);
  stop.stop_after = 3;
  ASSERT_OK_AND_ASSIGN(const TrainResult rb2, TrainSource(b, stop));
  EXPECT_EQ(rb2.resumed_from, 2);
  fs::copy_file(saved, rb2.state_path, fs::copy_options::overwrite_existing);
  {
    std::ofstream log(rb2.log_path, std::ios::app);
    log << expected[3].substr(0, expected[3].size() / 2);  // no newline: cut mid-write
  }
  ASSERT_EQ(ReadLines(rb2.log_path).size(), 4u);

  ASSERT_OK_AND_ASSIGN(const TrainResult rb3, TrainSource(b));
  EXPECT_EQ(rb3.resumed_from, 2);
  EXPECT_EQ(rb3.updates_done, 6);
  ExpectSameLog(ra.log_path, rb3.log_path, 6);
  ExpectSameTensors(ra.weights_path, rb3.weights_path);
}

TEST_F(TrainerTest, FreshIgnoresTheStateFile) {
  const config::Colon3rConfig c = Config(dir_.File("a"));
  TrainOptions stop;
  stop.stop_after = 2;
  ASSERT_OK(TrainSource(c, stop));
  TrainOptions fresh;
  fresh.resume = false;
  fresh.stop_after = 1;
  ASSERT_OK_AND_ASSIGN(const TrainResult r, TrainSource(c, fresh));
  EXPECT_EQ(r.resumed_from, 0);
  EXPECT_EQ(r.updates_done, 1);
  EXPECT_EQ(ReadLines(r.log_path).size(), 1u) << "the log starts over too";
}

TEST_F(TrainerTest, ResumeRefusesAStateFileOfAnotherConfiguration) {
  config::Colon3rConfig c = Config(dir_.File("a"));
  TrainOptions stop;
  stop.stop_after = 2;
  ASSERT_OK(TrainSource(c, stop));
  c.mutable_source()->mutable_optimizer()->set_peak_lr(2e-3);
  EXPECT_THAT(TrainSource(c).status(),
              StatusIs(StatusCode::kFailedPrecondition, HasSubstr("another configuration")));
}

// ---------------------------------------------------------------- stage 2

class AdaptTest : public TrainerTest {
 protected:
  void SetUp() override {
    TrainerTest::SetUp();
    if (HasFatalFailure()) return;
    Simulate("invivo", data::DatasetFormat::kVideo, 3, data_ + "/invivo");
    if (HasFatalFailure()) return;
    // Theta_0: a short stage 1 shared by every stage-2 run of the test.
    config::Colon3rConfig c = Config(dir_.File("theta0_run"));
    c.mutable_source()->set_updates(2);
    auto r = TrainSource(c);
    ASSERT_OK(r);
    theta0_ = dir_.File("theta0_fixed_camera.safetensors");
    WithFixedCamera(r->weights_path, theta0_);
  }

  // Two stage-1 updates leave a degenerate field of view (fx = inf): such a teacher supervises
  // nothing (w = 0, "teacher output not finite"), and the target terms would be trivially
  // reproducible. Theta_0 with the camera head's last layer set to a constant output (identity
  // poses, FoV 1.6 rad: 4 iterations of 1/4 each) gives a finite teacher, so that L_cv, S_k, the
  // gate's decisions and the EMA all take part in the runs compared.
  static void WithFixedCamera(const std::string& in, const std::string& out) {
    std::map<std::string, std::string> metadata;
    {
      ASSERT_OK_AND_ASSIGN(const SafetensorsFile file, SafetensorsFile::Open(in));
      metadata = file.metadata();
    }
    ASSERT_OK_AND_ASSIGN(auto tensors, ReadSafetensorsFile(in));
    const std::string w = "camera_head.pose_branch.fc2.weight";
    const std::string b = "camera_head.pose_branch.fc2.bias";
    ASSERT_TRUE(tensors.count(w) && tensors.count(b));
    ASSERT_EQ(tensors.at(b).numel(), 9);
    tensors[w] = at::zeros_like(tensors.at(w));
    tensors[b] = at::tensor({0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.25, 0.4, 0.4},
                            tensors.at(b).options());
    std::vector<std::pair<std::string, at::Tensor>> list(tensors.begin(), tensors.end());
    ASSERT_OK(WriteSafetensorsFile(out, list, metadata));
  }

  TrainOptions Init() const {
    TrainOptions o;
    o.init_weights = theta0_;
    return o;
  }

  std::string theta0_;
};

TEST_F(AdaptTest, ColonRunStoppedAndResumedEqualsTheUninterruptedRun) {
  const config::Colon3rConfig a = Config(dir_.File("a"));
  ASSERT_OK_AND_ASSIGN(const TrainResult ra, Adapt(a, Init()));
  EXPECT_EQ(ra.name, "colon3r");
  EXPECT_EQ(ra.updates_done, 5);
  EXPECT_EQ(ra.log_path, dir_.File("a") + "/logs/colon3r.jsonl");
  EXPECT_EQ(ra.weights_path, dir_.File("a") + "/checkpoints/colon3r.safetensors");
  ASSERT_TRUE(fs::is_regular_file(ra.weights_path));
  EXPECT_EQ(ra.accepted + ra.rejected, 3) << "gate decisions for k = 3..5 (K_h = 2)";
  EXPECT_GE(ra.teacher_version, 1) << "the sync at K_h";
  {
    const auto lines = ParseLines(ReadLines(ra.log_path));
    ASSERT_EQ(lines.size(), 5u);
    const char* expected_action[] = {"hold", "sync"};
    for (size_t i = 0; i < lines.size(); ++i) {
      const nlohmann::json& j = lines[i];
      for (const char* key : {"l_src", "l_cv", "l_anc", "lambda_t", "s_k", "delta_scale", "action",
                              "teacher_version", "loss", "source_windows", "target_window"}) {
        EXPECT_TRUE(j.contains(key)) << key << " in " << j.dump();
      }
      EXPECT_EQ(j["source_windows"].size(), 2u);
      if (i < 2) {
        EXPECT_EQ(j["action"], expected_action[i]);
        EXPECT_TRUE(j["delta_scale"].is_null()) << "no Delta_scale before K_h";
      } else {
        EXPECT_THAT(j["action"].get<std::string>(), ::testing::AnyOf("accept", "reject"));
        EXPECT_TRUE(j["delta_scale"].is_number()) << j.dump();
      }
    }
    EXPECT_EQ(lines.back()["teacher_version"].get<int64_t>(), ra.teacher_version);
    // The target terms are live: the teacher supervises (S_k > 0, L_cv > 0) and updates.
    double max_s_k = 0, max_l_cv = 0;
    for (const auto& j : lines) {
      max_s_k = std::max(max_s_k, j["s_k"].get<double>());
      max_l_cv = std::max(max_l_cv, j["l_cv"].get<double>());
    }
    EXPECT_GT(max_s_k, 0.0);
    EXPECT_GT(max_l_cv, 0.0);
  }
  EXPECT_GE(ra.accepted, 1) << "an EMA update of the teacher after K_h";

  const config::Colon3rConfig b = Config(dir_.File("b"));
  TrainOptions stop = Init();
  stop.stop_after = 3;
  ASSERT_OK_AND_ASSIGN(const TrainResult rb1, Adapt(b, stop));
  EXPECT_EQ(rb1.updates_done, 3);
  EXPECT_TRUE(rb1.weights_path.empty());
  EXPECT_FALSE(fs::exists(dir_.File("b") + "/checkpoints/colon3r.safetensors"));
  ASSERT_EQ(ReadLines(rb1.log_path).size(), 3u);

  ASSERT_OK_AND_ASSIGN(const TrainResult rb2, Adapt(b, Init()));
  EXPECT_EQ(rb2.resumed_from, 3);
  EXPECT_EQ(rb2.updates_done, 5);
  EXPECT_EQ(rb2.accepted, ra.accepted);
  EXPECT_EQ(rb2.rejected, ra.rejected);
  EXPECT_EQ(rb2.teacher_version, ra.teacher_version);
  EXPECT_EQ(rb2.final_loss, ra.final_loss);
  ExpectSameLog(ra.log_path, rb2.log_path, 5);
  ExpectSameTensors(ra.weights_path, rb2.weights_path);
  ExpectSameTensors(ra.state_path, rb2.state_path);  // student, AdamW and teacher

  // Started once more, the finished run has nothing left to do and says so.
  ASSERT_OK_AND_ASSIGN(const TrainResult rb3, Adapt(b, Init()));
  EXPECT_EQ(rb3.resumed_from, 5);
  EXPECT_EQ(rb3.updates_done, 5);
  EXPECT_EQ(rb3.weights_path, rb2.weights_path);
  EXPECT_EQ(rb3.teacher_version, ra.teacher_version);
  ExpectSameLog(ra.log_path, rb3.log_path, 5);
  ExpectSameTensors(ra.weights_path, rb3.weights_path);
}

TEST_F(AdaptTest, SourceOnlyWritesItsWeightsAndLogWithoutTargetTerms) {
  config::Colon3rConfig c = Config(dir_.File("a"));
  c.mutable_adaptation()->set_mode("source_only");
  c.mutable_data()->clear_target();  // not needed without target terms
  ASSERT_OK_AND_ASSIGN(const TrainResult r, Adapt(c, Init()));
  EXPECT_EQ(r.name, "source_only");
  EXPECT_EQ(r.updates_done, 5);
  EXPECT_EQ(r.weights_path, dir_.File("a") + "/checkpoints/source_only.safetensors");
  ASSERT_TRUE(fs::is_regular_file(r.weights_path));
  const auto lines = ParseLines(ReadLines(dir_.File("a") + "/logs/source_only.jsonl"));
  ASSERT_EQ(lines.size(), 5u);
  for (const auto& j : lines) {
    EXPECT_EQ(j["mode"], "source_only");
    EXPECT_FALSE(j.contains("l_cv")) << j.dump();
    EXPECT_EQ(j["loss"].get<double>(), j["l_src"].get<double>());
  }
  // Plain VGGT names (LoRA merged), the keys of Theta_0, and trained: some tensor moved.
  ASSERT_OK_AND_ASSIGN(const auto trained, ReadSafetensorsFile(r.weights_path));
  ASSERT_OK_AND_ASSIGN(const auto init, ReadSafetensorsFile(theta0_));
  ASSERT_EQ(trained.size(), init.size());
  int changed = 0;
  for (const auto& [k, t] : init) {
    ASSERT_TRUE(trained.count(k)) << k;
    EXPECT_FALSE(model::IsLoraKey(k)) << k;
    if (!at::equal(trained.at(k), t)) ++changed;
  }
  EXPECT_GT(changed, 0);
}

TEST(AdaptModeTest, AnUnknownModeIsAnInvalidArgumentNamingTheField) {
  TempDir dir;
  config::Colon3rConfig c;
  c.mutable_run()->set_dir(dir.File("run"));
  c.mutable_adaptation()->set_mode("nonsense");
  EXPECT_THAT(Adapt(c).status(),
              StatusIs(StatusCode::kInvalidArgument,
                       AllOf(HasSubstr("adaptation.mode"), HasSubstr("nonsense"))));
  EXPECT_EQ(AdaptationRunName("pixel"), "colon3r");
  EXPECT_EQ(AdaptationRunName("source_only"), "source_only");
}

TEST(AdaptModeTest, AnUnknownTargetCameraIsAnInvalidArgumentNamingTheField) {
  TempDir dir;
  config::Colon3rConfig c;
  c.mutable_run()->set_dir(dir.File("run"));
  c.mutable_adaptation()->set_target_camera("fisheye");
  EXPECT_THAT(Adapt(c).status(),
              StatusIs(StatusCode::kInvalidArgument,
                       AllOf(HasSubstr("adaptation.target_camera"), HasSubstr("fisheye"))));
}

// ---------------------------------------------------------------- configuration errors

TEST_F(TrainerTest, MissingSourceDataIsAnInvalidArgumentNamingDataSource) {
  config::Colon3rConfig c = Config(dir_.File("a"));
  c.mutable_data()->clear_source();
  EXPECT_THAT(TrainSource(c).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("data.source")));
}

TEST_F(TrainerTest, UnlabeledSourceDataIsRefused) {
  Simulate("synthetic", data::DatasetFormat::kVideo, 4, data_ + "/video/seq_a");
  ASSERT_FALSE(HasFatalFailure());
  ASSERT_OK(RemoveTree(data_ + "/video/seq_a/gt"));
  config::Colon3rConfig c = Config(dir_.File("a"));
  c.mutable_data()->clear_source();
  config::DatasetConfig* video = c.mutable_data()->add_source();
  video->set_format("video");
  video->set_root(data_ + "/video");
  EXPECT_THAT(TrainSource(c).status(),
              StatusIs(StatusCode::kInvalidArgument,
                       AllOf(HasSubstr("data.source"), HasSubstr("source data must be labeled"))));
}

// ---------------------------------------------------------------- gradient routing (Eq. 4)

bool HasPrefix(const std::string& s, const char* prefix) { return s.rfind(prefix, 0) == 0; }

std::map<std::string, at::Tensor> Snapshot(const model::Vggt& m) {
  std::map<std::string, at::Tensor> out;
  for (const auto& item : m.named_parameters(/*recurse=*/true)) {
    out.emplace(item.key(), item.value().detach().clone());
  }
  return out;
}

// Keys of the parameters that differ from `before`, by group prefix.
struct Changes {
  int camera = 0, point = 0, depth = 0, lora_b = 0, lora_b_total = 0, frozen = 0;
};
Changes Compare(const model::Vggt& m, const std::map<std::string, at::Tensor>& before) {
  Changes c;
  for (const auto& item : m.named_parameters(/*recurse=*/true)) {
    const std::string& k = item.key();
    const bool changed = !at::equal(item.value().detach(), before.at(k));
    const bool lora_b = k.size() > 7 && k.compare(k.size() - 7, 7, model::kLoraBSuffix) == 0;
    if (HasPrefix(k, "camera_head.")) {
      c.camera += changed;
    } else if (HasPrefix(k, "point_head.")) {
      c.point += changed;
    } else if (HasPrefix(k, "depth_head.")) {
      c.depth += changed;
    } else if (lora_b) {
      c.lora_b += changed;
      ++c.lora_b_total;
    } else if (!model::IsLoraKey(k)) {
      c.frozen += changed;  // aggregator base weights and patch embedding
    }
  }
  return c;
}

class GradientRoutingTest : public ::testing::Test {
 protected:
  static constexpr int64_t kS = 3, kH = kHeight, kW = kWidth;

  void SetUp() override {
    at::manual_seed(0);
    ASSERT_OK_AND_ASSIGN(model_, model::CreateVggt(model::VggtConfig::Tiny(), 21));
    model::LoraOptions lora;
    lora.rank = 4;
    lora.alpha = 4;
    lora.last_global_blocks = static_cast<int>(model_->config().depth);
    ASSERT_OK(model::ApplyLora(*model_, lora, 5));
    ASSERT_OK(model::FreezeForAdaptation(*model_));
    model_->train();
    images_ = at::rand({1, kS, 3, kH, kW}, at::kFloat);

    // A teacher: a smooth wall 4-5 cm away seen by a camera moving slowly forward and sideways.
    const at::Tensor u = at::arange(kW, at::kFloat).view({1, 1, kW});
    const at::Tensor v = at::arange(kH, at::kFloat).view({1, kH, 1});
    teacher_depth_ = (4.0 + 0.5 * at::sin(u / 17.0) * at::cos(v / 13.0)).expand({kS, kH, kW})
                         .contiguous();
    extrinsics_ = at::zeros({kS, 3, 4}, at::kFloat);
    for (int64_t i = 0; i < kS; ++i) {
      extrinsics_[i].narrow(1, 0, 3).copy_(at::eye(3, at::kFloat));
      extrinsics_[i][0][3] = 0.05 * static_cast<double>(i);
      extrinsics_[i][2][3] = -0.1 * static_cast<double>(i);
    }
    intrinsics_ = at::zeros({kS, 3, 3}, at::kFloat);
    intrinsics_.select(1, 0).select(1, 0).fill_(80.0);
    intrinsics_.select(1, 1).select(1, 1).fill_(80.0);
    intrinsics_.select(1, 0).select(1, 2).fill_((kW - 1) / 2.0);
    intrinsics_.select(1, 1).select(1, 2).fill_((kH - 1) / 2.0);
    intrinsics_.select(1, 2).select(1, 2).fill_(1.0);
    ASSERT_OK_AND_ASSIGN(const geometry::PinholeCameras camera,
                         geometry::PinholeCameras::Create(intrinsics_, kW, kH));
    ASSERT_OK_AND_ASSIGN(transfer_,
                         geometry::TransferAllPairs(teacher_depth_, extrinsics_, camera));
    weights_ = transfer_.valid.to(at::kFloat);
    ASSERT_GT(weights_.sum().item<double>(), 100.0) << "the pairs overlap";
  }

  // L_tgt = L_cv + lambda_anc L_anc on the student's depth, plus a term that depends on the
  // camera and point heads' outputs: the target terms of the trainer do not reach those heads
  // through the graph at all, so only this makes the test able to fail if the routing let the
  // target loss update them (Eq. 4 forbids it, whatever the loss depends on).
  Result<at::Tensor> TargetLoss() {
    ASSIGN_OR_RETURN(model::VggtOutput out, model_->Forward(images_));
    const at::Tensor student_depth = out.depth.squeeze(0).squeeze(-1);
    ASSIGN_OR_RETURN(training::CrossViewLoss cv,
                     training::ComputeCrossViewLoss(student_depth, transfer_, weights_));
    ASSIGN_OR_RETURN(at::Tensor anc,
                     training::ComputeAnchorLoss(student_depth, teacher_depth_, {}));
    const at::Tensor leak = out.pose_enc.abs().mean() + out.world_points.abs().mean();
    return cv.loss + 0.05 * anc + leak;
  }

  Result<at::Tensor> SourceLoss() {
    ASSIGN_OR_RETURN(model::VggtOutput out, model_->Forward(images_));
    training::VggtPredictions pred = adaptation::PredictionsOf(out);
    // Ground truth consistent with the teacher geometry (R = I, so X_world = X_cam - t).
    const at::Tensor u = at::arange(kW, at::kFloat).view({1, 1, kW}).expand({kS, kH, kW});
    const at::Tensor v = at::arange(kH, at::kFloat).view({1, kH, 1}).expand({kS, kH, kW});
    const at::Tensor z = teacher_depth_;
    const at::Tensor x = (u - (kW - 1) / 2.0) / 80.0 * z;
    const at::Tensor y = (v - (kH - 1) / 2.0) / 80.0 * z;
    const at::Tensor t = extrinsics_.select(2, 3).view({kS, 1, 1, 3});
    training::VggtBatch batch;
    batch.extrinsics = extrinsics_.unsqueeze(0);
    batch.intrinsics = intrinsics_.unsqueeze(0);
    batch.depths = teacher_depth_.unsqueeze(0);
    batch.world_points = (at::stack({x, y, z}, -1) - t).unsqueeze(0);
    batch.point_masks = at::ones({1, kS, kH, kW}, at::kBool);
    batch.images = images_;
    ASSIGN_OR_RETURN(auto losses, training::ComputeVggtLosses(pred, batch));
    return losses.at("objective");
  }

  void Step(const at::Tensor& loss, const std::vector<at::Tensor>& branch) {
    training::AdamWOptions options;  // weight decay 0.01: a zero gradient would show too
    training::AdamW adam(model::NamedTrainableParameters(*model_), options);
    adam.ZeroGrad();
    ASSERT_OK(model::AccumulateGradients(loss, branch));
    adam.Step(1e-3);
  }

  std::shared_ptr<model::Vggt> model_;
  at::Tensor images_, teacher_depth_, extrinsics_, intrinsics_, weights_;
  geometry::CrossViewTransfer transfer_;
};

TEST_F(GradientRoutingTest, ATargetOnlyStepLeavesCameraAndPointHeadsBitIdentical) {
  const auto before = Snapshot(*model_);
  ASSERT_OK_AND_ASSIGN(const at::Tensor loss, TargetLoss());
  ASSERT_TRUE(std::isfinite(loss.item<double>()));
  Step(loss, model::TargetBranchParameters(*model_));
  for (const auto& [k, p] : model::NamedTrainableParameters(*model_)) {
    if (HasPrefix(k, "camera_head.") || HasPrefix(k, "point_head.")) {
      EXPECT_FALSE(p.grad().defined()) << k << " got a gradient from the target terms";
    }
  }
  const Changes c = Compare(*model_, before);
  EXPECT_EQ(c.camera, 0) << "camera head tensors changed by a target-only step";
  EXPECT_EQ(c.point, 0) << "point head tensors changed by a target-only step";
  EXPECT_EQ(c.frozen, 0) << "frozen aggregator / patch embedding tensors changed";
  EXPECT_GT(c.depth, 0) << "the depth head is in the target branch";
  ASSERT_GT(c.lora_b_total, 0);
  EXPECT_EQ(c.lora_b, c.lora_b_total) << "every lora_B is in the target branch";
}

TEST_F(GradientRoutingTest, TheSameLossThroughEveryTrainableParameterMovesTheHeads) {
  // Control: without the routing, the target loss above would change the camera and point
  // heads, so the bit-identity of the previous test is the routing's doing.
  const auto before = Snapshot(*model_);
  ASSERT_OK_AND_ASSIGN(const at::Tensor loss, TargetLoss());
  Step(loss, model::TrainableParameters(*model_));
  const Changes c = Compare(*model_, before);
  EXPECT_GT(c.camera, 0);
  EXPECT_GT(c.point, 0);
  EXPECT_EQ(c.frozen, 0);
}

TEST_F(GradientRoutingTest, ASourceStepChangesTheCameraHead) {
  const auto before = Snapshot(*model_);
  ASSERT_OK_AND_ASSIGN(const at::Tensor loss, SourceLoss());
  ASSERT_TRUE(std::isfinite(loss.item<double>()));
  Step(loss, model::TrainableParameters(*model_));
  const Changes c = Compare(*model_, before);
  EXPECT_GT(c.camera, 0);
  EXPECT_GT(c.point, 0);
  EXPECT_GT(c.depth, 0);
  EXPECT_EQ(c.frozen, 0);
}

}  // namespace
}  // namespace colon3r::pipeline
