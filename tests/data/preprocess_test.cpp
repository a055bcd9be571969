#include "colon3r/data/preprocess.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <optional>
#include <set>

#include "colon3r/geometry/scaramuzza.hpp"
#include "colon3r/testing/status_matchers.hpp"
#include "io_fixtures.hpp"

namespace colon3r::data {
namespace {

using ::colon3r::testing::StatusIs;
using ::testing::HasSubstr;

PreprocessOptions Options(ResizeMode mode, int target) {
  PreprocessOptions o;
  o.mode = mode;
  o.target_size = target;
  return o;
}

// Projection of a camera-frame point through either model.
std::optional<Eigen::Vector2d> Project(const CameraSpec& c, const Eigen::Vector3d& x) {
  if (c.model == CameraSpec::Model::kPinhole) {
    if (x.z() <= 0) return std::nullopt;
    return Eigen::Vector2d(c.fx * x.x() / x.z() + c.cx, c.fy * x.y() / x.z() + c.cy);
  }
  geometry::ScaramuzzaParams p = c.scaramuzza;
  p.width = c.width;
  p.height = c.height;
  return geometry::ScaramuzzaProjectScalar(p, x);
}

std::vector<Eigen::Vector3d> TestPoints() {
  std::vector<Eigen::Vector3d> points;
  for (double x = -0.8; x <= 0.81; x += 0.4) {
    for (double y = -0.6; y <= 0.61; y += 0.3) points.emplace_back(x, y, 1.0 + 0.3 * x * x + y);
  }
  return points;
}

TEST(Preprocess, SizesFollowTheOfficialLoader) {
  struct Case {
    int w, h;
    ResizeMode mode;
    int target;
    int resized_w, resized_h, out_w, out_h, crop_top, pad_top, pad_left;
  };
  const Case cases[] = {
      {1350, 1080, ResizeMode::kCrop, 518, 518, 420, 518, 420, 0, 0, 0},
      {640, 480, ResizeMode::kCrop, 518, 518, 392, 518, 392, 0, 0, 0},  // VGGT.md: 392x518
      {480, 640, ResizeMode::kCrop, 518, 518, 686, 518, 518, 84, 0, 0},
      {1350, 1080, ResizeMode::kPad, 518, 518, 420, 518, 518, 0, 49, 0},
      {480, 640, ResizeMode::kPad, 518, 392, 518, 518, 518, 0, 0, 63},
      {56, 70, ResizeMode::kCrop, 28, 28, 28, 28, 28, 0, 0, 0},  // round(2.5) = 2
  };
  for (const Case& c : cases) {
    ASSERT_OK_AND_ASSIGN(const ImageTransform t,
                         ComputeVggtTransform(c.w, c.h, Options(c.mode, c.target)));
    EXPECT_EQ(t.resized_width, c.resized_w) << c.w << "x" << c.h;
    EXPECT_EQ(t.resized_height, c.resized_h) << c.w << "x" << c.h;
    EXPECT_EQ(t.out_width, c.out_w) << c.w << "x" << c.h;
    EXPECT_EQ(t.out_height, c.out_h) << c.w << "x" << c.h;
    EXPECT_EQ(t.crop_top, c.crop_top) << c.w << "x" << c.h;
    EXPECT_EQ(t.pad_top, c.pad_top) << c.w << "x" << c.h;
    EXPECT_EQ(t.pad_left, c.pad_left) << c.w << "x" << c.h;
  }
  EXPECT_THAT(ComputeVggtTransform(64, 48, Options(ResizeMode::kCrop, 500)),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("target_size = 500")));
}

// A 3D point projects, in the transformed camera, exactly where the transform moves its
// original projection: pinhole and both Scaramuzza stretch conventions, crop and pad, with
// anisotropic scales (the patch rounding changes the aspect).
TEST(Preprocess, TransformedCameraProjectsPointsWhereTheImageMovedThem) {
  std::vector<CameraSpec> cameras = {testing::SmallPinhole(48, 36),
                                     testing::SmallScaramuzza(48, 0.75),
                                     testing::SmallScaramuzza(48, 0.75)};
  cameras[2].scaramuzza.stretch = geometry::ScaramuzzaParams::Stretch::kOCamCalib;
  for (CameraSpec& c : cameras) {
    c.scaramuzza.d = 0.02;  // make the stretch matter
    c.scaramuzza.e = -0.03;
  }
  for (const CameraSpec& camera : cameras) {
    for (const auto& [mode, target] : {std::pair{ResizeMode::kCrop, 28},
                                       {ResizeMode::kCrop, 70},
                                       {ResizeMode::kPad, 56},
                                       {ResizeMode::kPad, 14}}) {
      ASSERT_OK_AND_ASSIGN(const ImageTransform t, ComputeVggtTransform(camera.width, camera.height,
                                                                        Options(mode, target)));
      ASSERT_OK_AND_ASSIGN(const CameraSpec moved, TransformCamera(camera, t));
      EXPECT_EQ(moved.width, t.out_width);
      EXPECT_EQ(moved.height, t.out_height);
      for (const Eigen::Vector3d& x : TestPoints()) {
        const auto before = Project(camera, x);
        const auto after = Project(moved, x);
        ASSERT_TRUE(before.has_value() && after.has_value());
        EXPECT_LE((*after - t.Apply(*before)).norm(), 1e-6)
            << "model " << static_cast<int>(camera.model) << " target " << target;
      }
    }
  }
}

// Content check: a dark blob drawn at the projection of X lands, after resize + crop / pad, at
// X's projection in the transformed camera.
TEST(Preprocess, ImageContentFollowsTheTransformedCamera) {
  const Eigen::Vector3d x(0.25, -0.15, 1.2);
  struct Case {
    CameraSpec camera;
    ResizeMode mode;
    int target;
  };
  const Case cases[] = {{testing::SmallPinhole(48, 64), ResizeMode::kCrop, 28},  // shrink + crop
                        {testing::SmallPinhole(64, 48), ResizeMode::kPad, 56},   // shrink + pad
                        {testing::SmallPinhole(32, 24), ResizeMode::kCrop, 56},  // enlarge
                        {testing::SmallScaramuzza(64, 0.75), ResizeMode::kCrop, 42},
                        {testing::SmallScaramuzza(64, 0.75), ResizeMode::kPad, 56}};
  for (const Case& c : cases) {
    const auto uv = Project(c.camera, x);
    ASSERT_TRUE(uv.has_value());
    Sequence seq;
    seq.camera = c.camera;
    cv::Mat rgb(c.camera.height, c.camera.width, CV_8UC3);
    for (int v = 0; v < rgb.rows; ++v) {
      for (int u = 0; u < rgb.cols; ++u) {
        const double r2 = (Eigen::Vector2d(u, v) - *uv).squaredNorm();
        rgb.at<cv::Vec3b>(v, u) =
            cv::Vec3b::all(static_cast<uchar>(std::lround(255 - 250 * std::exp(-r2 / 18.0))));
      }
    }
    seq.rgb = {rgb};
    ASSERT_OK_AND_ASSIGN(const Sequence out, PreprocessSequence(seq, Options(c.mode, c.target)));
    double sw = 0, su = 0, sv = 0;
    for (int v = 0; v < out.rgb[0].rows; ++v) {
      for (int u = 0; u < out.rgb[0].cols; ++u) {
        const double w = 255 - out.rgb[0].at<cv::Vec3b>(v, u)[0];
        sw += w;
        su += w * u;
        sv += w * v;
      }
    }
    const auto expected = Project(out.camera, x);
    ASSERT_TRUE(expected.has_value());
    EXPECT_NEAR(su / sw, expected->x(), 0.25) << "target " << c.target;
    EXPECT_NEAR(sv / sw, expected->y(), 0.25) << "target " << c.target;
  }
}

TEST(Preprocess, GroundTruthIsResampledByNearestNeighbourAndPaddedInvalid) {
  const Sequence seq = testing::MakeSequence(2, testing::SmallPinhole(32, 20));
  ASSERT_OK_AND_ASSIGN(const Sequence out, PreprocessSequence(seq, Options(ResizeMode::kPad, 28)));
  ASSERT_EQ(out.size(), 2u);
  EXPECT_EQ(out.rgb[0].cols, 28);
  EXPECT_EQ(out.rgb[0].rows, 28);
  std::set<float> values;
  for (int v = 0; v < 20; ++v) {
    for (int u = 0; u < 32; ++u) values.insert(seq.depth_cm[0].at<float>(v, u));
  }
  for (int v = 0; v < 28; ++v) {
    for (int u = 0; u < 28; ++u) {
      const float d = out.depth_cm[0].at<float>(v, u);
      EXPECT_TRUE(values.count(d)) << "interpolated depth " << d;
      EXPECT_EQ(out.valid[0].at<uchar>(v, u) != 0, d > 0);
    }
  }
  // 32 x 20 -> 28 x 14 (round(1.25) = 1 patch), padded with 7 rows above and below.
  ASSERT_OK_AND_ASSIGN(const ImageTransform t,
                       ComputeVggtTransform(32, 20, Options(ResizeMode::kPad, 28)));
  ASSERT_EQ(t.pad_top, 7);
  {
    EXPECT_EQ(out.rgb[0].at<cv::Vec3b>(0, 5), cv::Vec3b(255, 255, 255));
    EXPECT_EQ(out.depth_cm[0].at<float>(0, 5), 0.0f);
    EXPECT_EQ(out.valid[0].at<uchar>(0, 5), 0);
    EXPECT_EQ(out.normals[0].at<cv::Vec3f>(0, 5), cv::Vec3f(0, 0, 0));
  }
  EXPECT_EQ(out.world_to_camera, seq.world_to_camera);
}

// Scene for the resampling tests: the plane z = z0 + slope * x in the camera frame, coloured
// by its (x, y).
struct Plane {
  double z0 = 3.0, slope = 0.2;
  double DepthAlong(const Eigen::Vector3d& ray_z1) const { return z0 / (1 - slope * ray_z1.x()); }
  cv::Vec3b Colour(const Eigen::Vector3d& p) const {
    auto c = [](double v) { return static_cast<uchar>(std::clamp(std::lround(v), 0L, 255L)); };
    return cv::Vec3b(c(128 + 40 * p.x()), c(128 + 40 * p.y()), 90);
  }
};

Sequence RenderScaramuzza(const CameraSpec& camera, const Plane& plane) {
  Sequence seq;
  seq.camera = camera;
  cv::Mat rgb(camera.height, camera.width, CV_8UC3), depth(camera.height, camera.width, CV_32FC1);
  for (int v = 0; v < camera.height; ++v) {
    for (int u = 0; u < camera.width; ++u) {
      const Eigen::Vector3d ray =
          geometry::ScaramuzzaUnprojectScalar(camera.scaramuzza, Eigen::Vector2d(u, v), 1.0);
      // Rays beyond 90 degrees (z(rho) <= 0) see nothing of a plane in front of the camera.
      const auto back = geometry::ScaramuzzaProjectScalar(camera.scaramuzza, ray);
      const bool forward = back.has_value() && (*back - Eigen::Vector2d(u, v)).norm() < 1e-6;
      const double d = forward ? plane.DepthAlong(ray) : 0.0;
      depth.at<float>(v, u) = static_cast<float>(std::max(d, 0.0));
      rgb.at<cv::Vec3b>(v, u) = plane.Colour(ray * d);
    }
  }
  seq.rgb = {rgb};
  seq.depth_cm = {depth};
  seq.valid = {depth > 0};
  seq.world_to_camera = {testing::MakePose(Eigen::Vector3d::UnitZ(), 0.0, Eigen::Vector3d::Zero())};
  return seq;
}

TEST(Preprocess, ResamplingToAVirtualPinholeKeepsDepthAndColourConsistent) {
  const CameraSpec source = testing::SmallScaramuzza(48, 0.75);
  for (const Plane& plane : {Plane{3.0, 0.0}, Plane{3.0, 0.2}}) {
    const Sequence seq = RenderScaramuzza(source, plane);
    ASSERT_OK_AND_ASSIGN(const CameraSpec pinhole, MakeVirtualPinhole(source));
    EXPECT_EQ(pinhole.width, 48);
    EXPECT_NEAR(pinhole.fx, source.scaramuzza.a0, 1e-12);
    ASSERT_OK_AND_ASSIGN(const Sequence out, ResampleToPinhole(seq, pinhole));
    ASSERT_EQ(out.camera.model, CameraSpec::Model::kPinhole);
    int valid = 0;
    for (int v = 0; v < pinhole.height; ++v) {
      for (int u = 0; u < pinhole.width; ++u) {
        const float d = out.depth_cm[0].at<float>(v, u);
        if (d <= 0) continue;
        ++valid;
        const Eigen::Vector3d p((u - pinhole.cx) / pinhole.fx * d,
                                (v - pinhole.cy) / pinhole.fy * d, d);
        // Exactness: the value is the z-depth of the surface point seen at the nearest source
        // pixel of this pixel's ray.
        const auto src = geometry::ScaramuzzaProjectScalar(
            source.scaramuzza,
            Eigen::Vector3d((u - pinhole.cx) / pinhole.fx, (v - pinhole.cy) / pinhole.fy, 1.0));
        ASSERT_TRUE(src.has_value());
        const Eigen::Vector2d nearest(std::round(src->x()), std::round(src->y()));
        const Eigen::Vector3d ray =
            geometry::ScaramuzzaUnprojectScalar(source.scaramuzza, nearest, 1.0);
        EXPECT_NEAR(d, plane.DepthAlong(ray), 1e-5) << u << "," << v;
        if (plane.slope == 0) {
          EXPECT_EQ(d, 3.0f);
        }
        // And the pinhole back-projection stays close to the plane (the nearest source pixel is
        // <= 0.71 source pixels away; the fisheye's periphery is the coarse part).
        EXPECT_NEAR(p.z(), plane.z0 + plane.slope * p.x(), 0.05) << u << "," << v;
        const cv::Vec3b got = out.rgb[0].at<cv::Vec3b>(v, u), want = plane.Colour(p);
        for (int k = 0; k < 3; ++k) EXPECT_NEAR(got[k], want[k], 4) << u << "," << v;
      }
    }
    EXPECT_EQ(valid, pinhole.width * pinhole.height);  // the pinhole sees a part of the fisheye
  }
  // A pinhole wider than the source image leaves invalid, black borders.
  const Sequence seq = RenderScaramuzza(source, Plane{});
  VirtualPinholeOptions wide;
  wide.focal_px = 4;
  ASSERT_OK_AND_ASSIGN(const CameraSpec pinhole, MakeVirtualPinhole(source, wide));
  ASSERT_OK_AND_ASSIGN(const Sequence out, ResampleToPinhole(seq, pinhole));
  // Mid-left pixel: an 80 degree ray, outside the fisheye's +-63 degrees at mid-height.
  EXPECT_EQ(out.depth_cm[0].at<float>(18, 0), 0.0f);
  EXPECT_EQ(out.valid[0].at<uchar>(18, 0), 0);
  EXPECT_EQ(out.rgb[0].at<cv::Vec3b>(18, 0), cv::Vec3b(0, 0, 0));
  EXPECT_GT(out.depth_cm[0].at<float>(18, 24), 0.0f);
  EXPECT_THAT(ResampleToPinhole(out, pinhole),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("Scaramuzza")));
}

}  // namespace
}  // namespace colon3r::data
