// Specifications of map quality (ATE, chamfer, coverage) and of the map directory's readers:
// a map made of the ground truth itself is perfect whatever Sim(3) it is expressed in; removing
// half of it halves the coverage; a perturbed trajectory raises the ATE by the perturbation; the
// PLY / TUM readers read what an independent writer wrote and name the line or element of a bad
// file.
#include "colon3r/mapping/map_evaluation.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <random>
#include <string>
#include <vector>

#include "colon3r/data/simulator.hpp"
#include "colon3r/mapping/map_io.hpp"
#include "colon3r/testing/paths.hpp"
#include "colon3r/testing/status_matchers.hpp"
#include "map_test_util.hpp"

namespace colon3r::mapping {
namespace {

using ::colon3r::testing::ArbitrarySim3;
using ::colon3r::testing::GroundTruthMap;
using ::colon3r::testing::MapFromGroundTruth;
using ::colon3r::testing::StatusIs;
using ::colon3r::testing::TempDir;
using ::testing::AllOf;
using ::testing::HasSubstr;

constexpr int kFrames = 48, kWidth = 40, kHeight = 32;

// The phantom domain (C3VD-like Scaramuzza camera), rendered once for every test.
const data::Sequence& Phantom() {
  static const data::Sequence* const seq = [] {
    auto options = data::LoadSimulatorPreset("phantom");
    auto sim = options.ok() ? data::ColonSimulator::Create(*options, 5)
                            : Result<data::ColonSimulator>(options.status());
    auto rendered =
        sim.ok() ? sim->Render(kFrames, kWidth, kHeight) : Result<data::Sequence>(sim.status());
    return new data::Sequence(rendered.ok() ? *std::move(rendered) : data::Sequence());
  }();
  return *seq;
}

const MapGroundTruth& PhantomGroundTruth() {
  static const MapGroundTruth* const gt = [] {
    auto built = BuildMapGroundTruth(Phantom(), MapEvalOptions().gt_sample_voxel_cm);
    return new MapGroundTruth(built.ok() ? *std::move(built) : MapGroundTruth());
  }();
  return *gt;
}

class MapEvaluation : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_EQ(Phantom().size(), static_cast<size_t>(kFrames)) << "the simulator did not render";
    ASSERT_GT(PhantomGroundTruth().surface.cols(), 1000);
    map_ = MapFromGroundTruth(Phantom(), ArbitrarySim3());
    ASSERT_GT(map_.world_points.cols(), 0);
  }
  GroundTruthMap map_;
};

TEST_F(MapEvaluation, GroundTruthMapInAnySim3IsPerfect) {
  ASSERT_OK_AND_ASSIGN(const MapQuality q,
                       EvaluateMap(map_.cloud, map_.trajectory, PhantomGroundTruth(), {}));
  EXPECT_EQ(q.frames_matched, kFrames);
  EXPECT_EQ(q.gt_frames, kFrames);
  EXPECT_EQ(q.map_points, map_.world_points.cols());
  EXPECT_LT(q.ate_cm, 1e-4);
  // The alignment undoes the arbitrary similarity (relative error of float32 map points).
  EXPECT_NEAR(q.gt_from_map.s * ArbitrarySim3().s, 1.0, 1e-6);
  EXPECT_LT((q.gt_from_map.R * ArbitrarySim3().R - Eigen::Matrix3d::Identity()).norm(), 1e-6);
  // Every pixel's point lies in a GT voxel and every voxel centroid within its diagonal
  // (0.17 cm) of a pixel's point: distances are a fraction of the 1 mm voxel, coverage is full.
  EXPECT_LT(q.accuracy_cm, 0.05);
  EXPECT_LT(q.completeness_cm, 0.05);
  EXPECT_LT(q.chamfer_cm, 0.05);
  EXPECT_GT(q.chamfer_cm, 0.0);
  EXPECT_DOUBLE_EQ(q.coverage, 1.0);
}

TEST_F(MapEvaluation, SequenceOverloadEqualsPrebuiltGroundTruth) {
  ASSERT_OK_AND_ASSIGN(const MapQuality a,
                       EvaluateMap(map_.cloud, map_.trajectory, PhantomGroundTruth(), {}));
  ASSERT_OK_AND_ASSIGN(const MapQuality b, EvaluateMap(map_.cloud, map_.trajectory, Phantom(), {}));
  EXPECT_EQ(a.gt_points, b.gt_points);
  EXPECT_DOUBLE_EQ(a.chamfer_cm, b.chamfer_cm);
  EXPECT_DOUBLE_EQ(a.coverage, b.coverage);
  EXPECT_DOUBLE_EQ(a.ate_cm, b.ate_cm);
}

TEST_F(MapEvaluation, HalfTheMapRemovedHalvesCoverage) {
  // Cut the world at the median GT sample along the GT surface's longest axis.
  const Eigen::Matrix3Xd& gt = PhantomGroundTruth().surface;
  const Eigen::Vector3d extent = gt.rowwise().maxCoeff() - gt.rowwise().minCoeff();
  Eigen::Index axis = 0;
  extent.maxCoeff(&axis);
  std::vector<double> along;
  for (Eigen::Index i = 0; i < gt.cols(); ++i) along.push_back(gt(axis, i));
  std::nth_element(along.begin(), along.begin() + along.size() / 2, along.end());
  const double median = along[along.size() / 2];

  std::vector<int64_t> keep;
  for (Eigen::Index i = 0; i < map_.world_points.cols(); ++i) {
    if (map_.world_points(axis, i) < median) keep.push_back(i);
  }
  const at::Tensor index = at::tensor(keep, at::kLong);
  FusedCloud half{map_.cloud.points.index_select(0, index),
                  map_.cloud.colors.index_select(0, index),
                  map_.cloud.confidence.index_select(0, index)};
  ASSERT_OK_AND_ASSIGN(const MapQuality q,
                       EvaluateMap(half, map_.trajectory, PhantomGroundTruth(), {}));
  // Samples within the 2 mm threshold of the cut are covered from the kept side too.
  EXPECT_GT(q.coverage, 0.45);
  EXPECT_LT(q.coverage, 0.60);
  EXPECT_LT(q.accuracy_cm, 0.05);     // what is left is still on the surface
  EXPECT_GT(q.completeness_cm, 0.5);  // the other half is centimetres from it
  EXPECT_LT(q.ate_cm, 1e-4);          // the trajectory is untouched
}

TEST_F(MapEvaluation, ZigZagTrajectoryRaisesAteByItsAmplitude) {
  // Alternate +-d (world cm) along a fixed direction: no similarity absorbs it, so the ATE is at
  // most d (the unperturbed alignment) and at least d * sqrt(1 - 7 / (3 * frames)) (a Sim(3)
  // has 7 degrees of freedom).
  const double d = 0.05;
  const Eigen::Vector3d direction = Eigen::Vector3d(1, 2, -1).normalized();
  std::vector<FramePose> shifted = map_.trajectory;
  for (size_t k = 0; k < shifted.size(); ++k) {
    const double sign = k % 2 == 0 ? 1.0 : -1.0;
    shifted[k].map_from_camera.t += ArbitrarySim3().s * sign * d * (ArbitrarySim3().R * direction);
  }
  ASSERT_OK_AND_ASSIGN(const MapQuality q,
                       EvaluateMap(map_.cloud, shifted, PhantomGroundTruth(), {}));
  EXPECT_LE(q.ate_cm, d * (1 + 1e-6));
  EXPECT_GE(q.ate_cm, d * std::sqrt(1 - 7.0 / (3 * kFrames)));
  EXPECT_NEAR(q.ate_max_cm, d, 0.2 * d);
}

TEST_F(MapEvaluation, NoisyTrajectoryAteMatchesNoiseLevel) {
  // Isotropic Gaussian noise sigma per axis (fixed seed): E[ATE^2] = 3 sigma^2 (1 - 7 / 3F).
  const double sigma = 0.03;
  std::mt19937 rng(11);
  std::normal_distribution<double> noise(0.0, sigma * ArbitrarySim3().s);
  std::vector<FramePose> noisy = map_.trajectory;
  for (FramePose& pose : noisy) {
    pose.map_from_camera.t += Eigen::Vector3d(noise(rng), noise(rng), noise(rng));
  }
  ASSERT_OK_AND_ASSIGN(const MapQuality q,
                       EvaluateMap(map_.cloud, noisy, PhantomGroundTruth(), {}));
  const double expected = sigma * std::sqrt(3.0 * (1 - 7.0 / (3 * kFrames)));
  EXPECT_NEAR(q.ate_cm / expected, 1.0, 0.2) << "ate " << q.ate_cm << " expected " << expected;
  // The cloud shares the trajectory's alignment, so the trajectory's error moves it too: over a
  // 2.4 cm path the noise tilts the fit, and points up to 12 cm ahead move by millimetres.
  ASSERT_OK_AND_ASSIGN(const MapQuality exact,
                       EvaluateMap(map_.cloud, map_.trajectory, PhantomGroundTruth(), {}));
  EXPECT_GT(q.chamfer_cm, exact.chamfer_cm);
  EXPECT_LT(q.coverage, exact.coverage);
}

TEST_F(MapEvaluation, UnmatchedTimestampsAreAFailedPrecondition) {
  std::vector<FramePose> late = map_.trajectory;
  for (FramePose& pose : late) pose.timestamp += 100.0;
  EXPECT_THAT(EvaluateMap(map_.cloud, late, PhantomGroundTruth(), {}),
              StatusIs(StatusCode::kFailedPrecondition,
                       AllOf(HasSubstr("0 of 48 trajectory cameras"), HasSubstr("at least 3"))));
}

TEST_F(MapEvaluation, InvalidOptionsAndInputsNameTheField) {
  MapEvalOptions options;
  options.coverage_threshold_cm = 0;
  EXPECT_THAT(EvaluateMap(map_.cloud, map_.trajectory, PhantomGroundTruth(), options),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("coverage_threshold_cm = 0")));
  options = {};
  options.min_matched_frames = 2;
  EXPECT_THAT(options.Validate(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("min_matched_frames = 2")));
  FusedCloud empty{at::empty({0, 3}, at::kFloat), at::empty({0, 3}, at::kByte),
                   at::empty({0}, at::kFloat)};
  EXPECT_THAT(EvaluateMap(empty, map_.trajectory, PhantomGroundTruth(), {}),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("no points")));
  data::Sequence no_depth = Phantom();
  no_depth.depth_cm.clear();
  EXPECT_THAT(EvaluateMap(map_.cloud, map_.trajectory, no_depth, {}),
              StatusIs(StatusCode::kFailedPrecondition, HasSubstr("no ground-truth depth")));
}

// ---- Readers ----

void WriteBytes(const std::string& path, const std::string& bytes) {
  std::ofstream(path, std::ios::binary) << bytes;
}

FusedCloud SmallCloud(int64_t n) {
  FusedCloud c{at::empty({n, 3}, at::kFloat), at::empty({n, 3}, at::kByte),
               at::empty({n}, at::kFloat)};
  for (int64_t i = 0; i < n; ++i) {
    for (int k = 0; k < 3; ++k) {
      c.points[i][k] = 0.25f * static_cast<float>(i) - 1.5f * static_cast<float>(k) + 1e-3f;
      c.colors[i][k] = static_cast<uint8_t>((37 * i + 91 * k) % 256);
    }
    c.confidence[i] = 1.0f + 0.5f * static_cast<float>(i);
  }
  return c;
}

TEST(ReadPointCloudPly, ReadsBackWhatAnIndependentWriterWrote) {
  TempDir dir;
  const FusedCloud written = SmallCloud(17);
  ASSERT_TRUE(testing::WritePlyFile(dir.File("map.ply"), written));
  ASSERT_OK_AND_ASSIGN(const FusedCloud read, ReadPointCloudPly(dir.File("map.ply")));
  EXPECT_TRUE(read.points.equal(written.points));
  EXPECT_TRUE(read.colors.equal(written.colors));
  EXPECT_TRUE(read.confidence.equal(written.confidence));
}

TEST(ReadPointCloudPly, AsciiWithDoublesExtraPropertiesAndOtherElements) {
  TempDir dir;
  WriteBytes(dir.File("a.ply"),
             "ply\r\nformat ascii 1.0\ncomment made by hand\nelement camera 1\nproperty float f\n"
             "element vertex 2\nproperty double x\nproperty double y\nproperty double z\n"
             "property float nx\nend_header\n"
             "7.5\n"
             "1.5 -2 3e-1 0.1\n4 5 6 0\n");
  ASSERT_OK_AND_ASSIGN(const FusedCloud c, ReadPointCloudPly(dir.File("a.ply")));
  ASSERT_EQ(c.points.size(0), 2);
  EXPECT_FLOAT_EQ(c.points[0][0].item<float>(), 1.5f);
  EXPECT_FLOAT_EQ(c.points[0][2].item<float>(), 0.3f);
  EXPECT_FLOAT_EQ(c.points[1][1].item<float>(), 5.0f);
  EXPECT_EQ(c.colors.sum().item<int64_t>(), 0);             // no colours: black
  EXPECT_FLOAT_EQ(c.confidence.sum().item<float>(), 2.0f);  // no confidence: 1
}

TEST(ReadPointCloudPly, BinarySkipsScalarElementsBeforeTheVertices) {
  TempDir dir;
  std::string bytes =
      "ply\nformat binary_little_endian 1.0\nelement meta 2\nproperty int id\n"
      "element vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n";
  const int32_t ids[2] = {7, 8};
  const float xyz[3] = {1.0f, 2.0f, 3.0f};
  bytes.append(reinterpret_cast<const char*>(ids), sizeof(ids));
  bytes.append(reinterpret_cast<const char*>(xyz), sizeof(xyz));
  bytes += "element face data follows, ignored";
  WriteBytes(dir.File("b.ply"), bytes);
  ASSERT_OK_AND_ASSIGN(const FusedCloud c, ReadPointCloudPly(dir.File("b.ply")));
  ASSERT_EQ(c.points.size(0), 1);
  EXPECT_FLOAT_EQ(c.points[0][2].item<float>(), 3.0f);
}

TEST(ReadPointCloudPly, BadHeaderLinesAreNamed) {
  TempDir dir;
  const std::string path = dir.File("bad.ply");
  const std::string start = "ply\nformat binary_little_endian 1.0\nelement vertex 1\n";
  WriteBytes(path, start + "property int128 x\nend_header\n");
  EXPECT_THAT(ReadPointCloudPly(path),
              StatusIs(StatusCode::kDataLoss,
                       AllOf(HasSubstr(path + " line 4"), HasSubstr("unknown property type"),
                             HasSubstr("int128"))));
  WriteBytes(path, "ply\nformat binary_big_endian 1.0\nend_header\n");
  EXPECT_THAT(ReadPointCloudPly(path),
              StatusIs(StatusCode::kDataLoss,
                       AllOf(HasSubstr(path + " line 2"), HasSubstr("binary_big_endian"))));
  WriteBytes(path, start + "property int x\nproperty float y\nproperty float z\nend_header\n");
  EXPECT_THAT(
      ReadPointCloudPly(path),
      StatusIs(StatusCode::kDataLoss, AllOf(HasSubstr(path + " line 4"), HasSubstr("property 'x'"),
                                            HasSubstr("is int, expected float or double"))));
  WriteBytes(path, start + "property float x\nproperty float z\nend_header\n");
  EXPECT_THAT(ReadPointCloudPly(path),
              StatusIs(StatusCode::kDataLoss,
                       AllOf(HasSubstr(path + " line 3"), HasSubstr("no property 'y'"))));
  WriteBytes(path, start + "property float x\n");
  EXPECT_THAT(ReadPointCloudPly(path),
              StatusIs(StatusCode::kDataLoss, HasSubstr("without 'end_header'")));
  WriteBytes(path, "PLY\n");
  EXPECT_THAT(ReadPointCloudPly(path),
              StatusIs(StatusCode::kDataLoss,
                       AllOf(HasSubstr(path + " line 1"), HasSubstr("expected 'ply'"))));
  EXPECT_THAT(ReadPointCloudPly(dir.File("missing.ply")),
              StatusIs(StatusCode::kNotFound, HasSubstr("missing.ply")));
}

TEST(ReadPointCloudPly, TruncatedDataNamesTheIncompleteVertex) {
  TempDir dir;
  ASSERT_TRUE(testing::WritePlyFile(dir.File("full.ply"), SmallCloud(10)));
  std::ifstream in(dir.File("full.ply"), std::ios::binary);
  const std::string full((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  // 19 bytes a vertex: cut inside vertex 7.
  WriteBytes(dir.File("cut.ply"), full.substr(0, full.size() - 2 * 19 - 5));
  EXPECT_THAT(ReadPointCloudPly(dir.File("cut.ply")),
              StatusIs(StatusCode::kDataLoss,
                       AllOf(HasSubstr("cut.ply"), HasSubstr("element vertex truncated"),
                             HasSubstr("10 vertices of 19 bytes"), HasSubstr("vertex 7 "))));
  WriteBytes(dir.File("cut.txt.ply"),
             "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
             "property float z\nend_header\n1 2 3\n4 5\n");
  EXPECT_THAT(ReadPointCloudPly(dir.File("cut.txt.ply")),
              StatusIs(StatusCode::kDataLoss, AllOf(HasSubstr("line 9 (vertex 1)"),
                                                    HasSubstr("expected 3 values, got 2"))));
}

TEST(ReadTumTrajectory, ReadsPosesSkippingComments) {
  TempDir dir;
  const std::string path = dir.File("trajectory.txt");
  WriteBytes(path,
             "# timestamp tx ty tz qx qy qz qw\n"
             "0.0 1 2 3 0 0 0 1\n"
             "\n"
             "  # a comment\n"
             "0.5 -1 0.25 4 0 0 0.7071067811865476 0.7071067811865476\r\n");
  ASSERT_OK_AND_ASSIGN(const std::vector<FramePose> poses, ReadTumTrajectory(path));
  ASSERT_EQ(poses.size(), 2u);
  EXPECT_EQ(poses[1].frame_id, 1);
  EXPECT_DOUBLE_EQ(poses[1].timestamp, 0.5);
  EXPECT_TRUE(poses[0].map_from_camera.R.isIdentity(1e-12));
  EXPECT_DOUBLE_EQ(poses[1].map_from_camera.t.y(), 0.25);
  // 90 degrees about z: x -> y.
  EXPECT_TRUE((poses[1].map_from_camera.R * Eigen::Vector3d::UnitX())
                  .isApprox(Eigen::Vector3d::UnitY(), 1e-12));
}

TEST(ReadTumTrajectory, RoundTripsTheTestWriter) {
  TempDir dir;
  const GroundTruthMap map = MapFromGroundTruth(Phantom(), ArbitrarySim3());
  ASSERT_TRUE(testing::WriteTumFile(dir.File("t.txt"), map.trajectory));
  ASSERT_OK_AND_ASSIGN(const std::vector<FramePose> poses, ReadTumTrajectory(dir.File("t.txt")));
  ASSERT_EQ(poses.size(), map.trajectory.size());
  for (size_t k = 0; k < poses.size(); ++k) {
    EXPECT_NEAR(poses[k].timestamp, map.trajectory[k].timestamp, 1e-9);
    EXPECT_LT((poses[k].map_from_camera.t - map.trajectory[k].map_from_camera.t).norm(), 1e-6);
    EXPECT_LT((poses[k].map_from_camera.R - map.trajectory[k].map_from_camera.R).norm(), 1e-9);
  }
}

TEST(ReadTumTrajectory, BadLinesNameFileAndLine) {
  TempDir dir;
  const std::string path = dir.File("trajectory.txt");
  WriteBytes(path, "# header\n0 1 2 3 0 0 0 1\n1 1 2 3 0 0 1\n");
  EXPECT_THAT(
      ReadTumTrajectory(path),
      StatusIs(StatusCode::kDataLoss,
               AllOf(HasSubstr(path + ":3"), HasSubstr("expected 8 numbers"), HasSubstr("got 7"))));
  WriteBytes(path, "0 1 2 3 zero 0 0 1\n");
  EXPECT_THAT(
      ReadTumTrajectory(path),
      StatusIs(StatusCode::kDataLoss, AllOf(HasSubstr(path + ":1"), HasSubstr("qx = 'zero'"))));
  WriteBytes(path, "0 1 2 3 0 0 0 0\n");
  EXPECT_THAT(ReadTumTrajectory(path),
              StatusIs(StatusCode::kDataLoss, AllOf(HasSubstr(path + ":1"), HasSubstr("norm"))));
}

}  // namespace
}  // namespace colon3r::mapping
