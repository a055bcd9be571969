#include "colon3r/mapping/global_map.hpp"

#include <gtest/gtest.h>

#include <ATen/ATen.h>

#include "synthetic_scene.hpp"

namespace colon3r::mapping {
namespace {

using testing::MakeSim3;
using testing::MakeWindow;
using testing::SyntheticScene;

MapOptions SmallOptions() {
  MapOptions o;
  o.window_frames = 6;
  o.stride = 3;
  o.min_correspondences = 32;
  o.voxel_cm = 0.05;
  o.surface = false;
  return o;
}

// Window k covers frames [3k, 3k + 6) in its own frame G_k (scale 0.5 .. 2).
std::vector<geometry::Sim3> WindowFrames() {
  return {MakeSim3(1.0, 0.3, {0, 1, 0}, {1, 2, 3}), MakeSim3(0.5, -0.7, {1, 1, 0}, {-4, 0, 2}),
          MakeSim3(2.0, 1.9, {0, 0, 1}, {10, -3, 0}), MakeSim3(1.3, 2.8, {1, -1, 2}, {0, 6, -9})};
}

TEST(GlobalMap, ChainingRecoversTheKnownSim3sDespiteGrossOutliers) {
  const SyntheticScene scene;
  const std::vector<geometry::Sim3> g = WindowFrames();
  GlobalMap map(SmallOptions());
  for (size_t k = 0; k < g.size(); ++k) {
    auto link = map.AddWindow(MakeWindow(scene, 3 * static_cast<int>(k), 6, g[k], 0.2, k));
    ASSERT_TRUE(link.ok()) << link.status();
    EXPECT_FALSE(link->new_fragment) << k;
    // map_from_window_k = G_0 G_k^-1: the map is window 0's frame.
    const geometry::Sim3 expected = g[0] * g[k].Inverse();
    EXPECT_NEAR(link->map_from_window.s / expected.s, 1.0, 1e-5) << k;
    EXPECT_LT(geometry::RotationAngle(link->map_from_window.R * expected.R.transpose()), 1e-5) << k;
    EXPECT_LT((link->map_from_window.t - expected.t).norm(), 1e-4) << k;
    if (k > 0) {
      // Two windows' outliers (20% each) hit ~36% of the correspondences; RANSAC drops them.
      EXPECT_GT(link->inliers, link->correspondences / 2) << k;
      EXPECT_LT(link->inliers, link->correspondences * 9 / 10) << k;
      EXPECT_LT(link->residual_cm, 1e-4) << k;
    }
  }
  const std::vector<FramePose> trajectory = map.Trajectory();
  ASSERT_EQ(trajectory.size(), 15u);  // frames 0..14
  for (const FramePose& pose : trajectory) {
    const int f = static_cast<int>(pose.frame_id);
    const geometry::SE3 truth = scene.WorldFromCamera(f);
    EXPECT_LT((pose.map_from_camera.t - g[0].Apply(truth.t)).norm(), 1e-4) << f;
    EXPECT_LT(geometry::RotationAngle(pose.map_from_camera.R.transpose() * g[0].R * truth.R), 1e-5)
        << f;
    EXPECT_DOUBLE_EQ(pose.timestamp, 0.1 * f);
    EXPECT_EQ(pose.fragment, 0);
  }
  const MapSummary s = map.Summary();
  EXPECT_EQ(s.windows, 4);
  EXPECT_EQ(s.frames, 15);
  EXPECT_EQ(s.fragments, 1);
  EXPECT_GT(s.points, 0);
  EXPECT_LT(s.drift_cm, 4e-4);
  EXPECT_TRUE((s.extent_max.array() > s.extent_min.array()).all());
}

TEST(GlobalMap, AWindowWithoutSharedFramesStartsAFragmentAtThePreviousPose) {
  const SyntheticScene scene;
  GlobalMap map(SmallOptions());
  const geometry::Sim3 g0 = MakeSim3(1.0, 0.3, {0, 1, 0}, {1, 2, 3});
  ASSERT_TRUE(map.AddWindow(MakeWindow(scene, 0, 6, g0)).ok());
  auto link = map.AddWindow(MakeWindow(scene, 10, 6, MakeSim3(2.0, 1.0, {1, 0, 0}, {5, 5, 5})));
  ASSERT_TRUE(link.ok()) << link.status();
  EXPECT_TRUE(link->new_fragment);
  EXPECT_EQ(link->correspondences, 0);
  EXPECT_EQ(link->map_from_window.s, 1.0);  // window 0's map_from_window: the identity
  EXPECT_TRUE(link->map_from_window.R.isIdentity(0));
  const MapSummary s = map.Summary();
  EXPECT_EQ(s.fragments, 2);
  EXPECT_EQ(s.frames, 12);
  EXPECT_EQ(map.Trajectory().back().fragment, 1);
  EXPECT_EQ(map.Trajectory().front().fragment, 0);
}

TEST(GlobalMap, TooFewInliersStartsAFragment) {
  const SyntheticScene scene;
  MapOptions o = SmallOptions();
  o.min_correspondences = o.max_correspondences = 4096;  // more than 3 shared frames offer
  GlobalMap map(o);
  ASSERT_TRUE(map.AddWindow(MakeWindow(scene, 0, 6, geometry::Sim3())).ok());
  auto link = map.AddWindow(MakeWindow(scene, 3, 6, geometry::Sim3()));
  ASSERT_TRUE(link.ok());
  EXPECT_TRUE(link->new_fragment);
  EXPECT_GT(link->correspondences, 0);
}

TEST(GlobalMap, FusingTwoIdenticalWindowsEqualsFusingOne) {
  const SyntheticScene scene;
  const WindowPrediction window = MakeWindow(scene, 0, 6, MakeSim3(1.5, 0.4, {1, 2, 3}, {1, 0, 0}));
  GlobalMap once(SmallOptions()), twice(SmallOptions());
  ASSERT_TRUE(once.AddWindow(window).ok());
  ASSERT_TRUE(twice.AddWindow(window).ok());
  auto link = twice.AddWindow(window);
  ASSERT_TRUE(link.ok());
  EXPECT_EQ(link->inliers, link->correspondences);
  const FusedCloud a = once.Cloud(), b = twice.Cloud();
  ASSERT_EQ(a.points.size(0), b.points.size(0));
  ASSERT_GT(a.points.size(0), 100);
  // Same voxels in the same order, same means (float rounding), same colours; weights double.
  EXPECT_LT((a.points - b.points).abs().max().item<float>(), 1e-5f);
  EXPECT_TRUE(at::equal(a.colors, b.colors));
  EXPECT_TRUE(at::allclose(2 * a.confidence, b.confidence, 1e-6));
  EXPECT_EQ(twice.Summary().frames, once.Summary().frames);
}

TEST(GlobalMap, ThePointBoundCoarsensTheGrid) {
  const SyntheticScene scene;
  MapOptions o = SmallOptions();
  o.voxel_cm = 0.01;
  o.max_points = 200;
  GlobalMap map(o);
  for (int k = 0; k < 3; ++k) {
    ASSERT_TRUE(map.AddWindow(MakeWindow(scene, 3 * k, 6, geometry::Sim3())).ok());
    EXPECT_LE(map.Summary().points, 200);
  }
  const MapSummary s = map.Summary();
  EXPECT_GT(s.voxel_cm, o.voxel_cm);
  const double doublings = std::log2(s.voxel_cm / o.voxel_cm);
  EXPECT_NEAR(doublings, std::round(doublings), 1e-9);
  EXPECT_EQ(map.Cloud().points.size(0), s.points);
}

TEST(GlobalMap, RejectsMalformedWindowsNamingTheField) {
  const SyntheticScene scene;
  GlobalMap map(SmallOptions());
  WindowPrediction w = MakeWindow(scene, 0, 6, geometry::Sim3());
  w.confidence = w.confidence.slice(1, 0, 5);
  Status s = map.AddWindow(w).status();
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("confidence"), std::string::npos) << s;

  w = MakeWindow(scene, 0, 6, geometry::Sim3());
  w.frame_ids[3] = 1;
  s = map.AddWindow(w).status();
  EXPECT_NE(s.message().find("frame_ids[3]"), std::string::npos) << s;

  ASSERT_TRUE(map.AddWindow(MakeWindow(scene, 0, 6, geometry::Sim3())).ok());
  w = MakeWindow(scene, 3, 6, geometry::Sim3());
  w.sequence = "other";
  s = map.AddWindow(w).status();
  EXPECT_NE(s.message().find("'other'"), std::string::npos) << s;
  EXPECT_EQ(map.Summary().windows, 1);
}

TEST(MapOptions, ValidateNamesTheField) {
  MapOptions o;
  o.tsdf_truncation_cm = o.tsdf_voxel_cm;
  EXPECT_NE(o.Validate().message().find("tsdf_truncation_cm"), std::string::npos);
  o = MapOptions();
  o.max_correspondences = o.min_correspondences - 1;
  EXPECT_NE(o.Validate().message().find("max_correspondences"), std::string::npos);
  EXPECT_TRUE(MapOptions().Validate().ok());
}

}  // namespace
}  // namespace colon3r::mapping
