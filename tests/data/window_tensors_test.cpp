// WindowTensors: the Sequence -> tensor conversion every trainer and evaluator uses.
#include "colon3r/data/window_tensors.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "colon3r/data/simulator.hpp"
#include "colon3r/geometry/se3.hpp"
#include "colon3r/testing/status_matchers.hpp"

namespace colon3r::data {
namespace {

using ::colon3r::testing::StatusIs;

Sequence Render(const std::string& domain, int frames, int w, int h) {
  auto options = LoadSimulatorPreset(domain);
  EXPECT_OK(options);
  auto sim = ColonSimulator::Create(*options, 3);
  EXPECT_OK(sim);
  auto seq = sim->Render(frames, w, h);
  EXPECT_OK(seq);
  return *seq;
}

// z of the world (first-camera) points seen from camera k must be the depth of camera k.
void ExpectConsistent(const WindowTensors& w) {
  ASSERT_TRUE(w.has_depth() && w.has_poses() && w.world_points.defined());
  const at::Tensor first = w.extrinsics[0].to(at::kDouble);
  EXPECT_TRUE(at::allclose(first, at::eye(3, 4, at::kDouble), 0, 1e-6));
  for (int64_t k = 0; k < w.frames(); ++k) {
    const at::Tensor pts = w.world_points[k].reshape({-1, 3}).to(at::kDouble);
    const at::Tensor cam = geometry::TransformPoints(w.extrinsics[k].to(at::kDouble), pts);
    const at::Tensor z = cam.select(-1, 2).view({w.height(), w.width()});
    const at::Tensor valid = w.valid[k];
    ASSERT_GT(valid.sum().item<int64_t>(), w.height() * w.width() / 4);
    const double err = (z.masked_select(valid) - w.depth[k].to(at::kDouble).masked_select(valid))
                           .abs()
                           .max()
                           .item<double>();
    EXPECT_LT(err, 1e-3) << "frame " << k;
  }
}

TEST(WindowTensors, PinholeSimulatorWindowIsConsistent) {
  const Sequence seq = Render("synthetic", 4, 140, 112);
  ASSERT_OK_AND_ASSIGN(const WindowTensors w, PrepareWindow(seq, {.image_size = 112}, 5));
  EXPECT_EQ(w.start, 5);
  EXPECT_EQ(w.images.sizes(), (at::IntArrayRef{4, 3, 84, 112}));
  EXPECT_EQ(w.images.scalar_type(), at::kFloat);
  EXPECT_GE(w.images.min().item<float>(), 0.0f);
  EXPECT_LE(w.images.max().item<float>(), 1.0f);
  ASSERT_TRUE(w.intrinsics.defined());
  EXPECT_EQ(w.intrinsics.sizes(), (at::IntArrayRef{4, 3, 3}));
  ExpectConsistent(w);
}

TEST(WindowTensors, ScaramuzzaIsResampledToPinhole) {
  const Sequence seq = Render("phantom", 3, 140, 112);
  ASSERT_EQ(seq.camera.model, CameraSpec::Model::kScaramuzza);
  ASSERT_OK_AND_ASSIGN(const WindowTensors w, PrepareWindow(seq, {.image_size = 112}));
  ASSERT_TRUE(w.intrinsics.defined());
  ExpectConsistent(w);
  // Without resampling the camera stays omnidirectional: no K, but world points still exact.
  ASSERT_OK_AND_ASSIGN(const WindowTensors raw, ToWindowTensors(seq));
  EXPECT_FALSE(raw.intrinsics.defined());
  ExpectConsistent(raw);
}

TEST(WindowTensors, WithoutGroundTruthOnlyImages) {
  Sequence seq = Render("invivo", 2, 70, 56);
  seq.depth_cm.clear();
  seq.valid.clear();
  seq.world_to_camera.clear();
  ASSERT_OK_AND_ASSIGN(const WindowTensors w, ToWindowTensors(seq));
  EXPECT_FALSE(w.has_depth());
  EXPECT_FALSE(w.has_poses());
  EXPECT_FALSE(w.world_points.defined());
}

TEST(WindowTensors, BadFramesNamed) {
  Sequence seq = Render("invivo", 2, 70, 56);
  seq.rgb[1] = cv::Mat(10, 10, CV_8UC3, cv::Scalar::all(0));
  EXPECT_THAT(ToWindowTensors(seq), StatusIs(StatusCode::kInvalidArgument, ::testing::HasSubstr("frame 1")));
  Sequence empty;
  empty.name = "nothing";
  EXPECT_THAT(ToWindowTensors(empty), StatusIs(StatusCode::kInvalidArgument, ::testing::HasSubstr("nothing")));
}

}  // namespace
}  // namespace colon3r::data
