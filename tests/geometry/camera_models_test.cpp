#include "colon3r/geometry/camera_models.hpp"
#include "colon3r/tensor/torch_compat.hpp"

#include <Eigen/LU>

#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include "colon3r/geometry/scaramuzza.hpp"
#include "colon3r/testing/status_matchers.hpp"

namespace colon3r::geometry {
namespace {

using ::colon3r::testing::StatusIs;
using ::testing::HasSubstr;

constexpr double kPi = 3.14159265358979323846;

double MaxAbs(const at::Tensor& t) { return t.numel() ? t.abs().max().item<double>() : 0.0; }

at::Tensor Bools(std::vector<int64_t> values) {
  return at::tensor(values, at::kLong).to(at::kBool);
}

at::Tensor TwoPinholeIntrinsics() {
  return at::tensor({500.0, 0.0, 320.0, 0.0, 480.0, 240.0, 0.0, 0.0, 1.0,  //
                     250.0, 0.0, 300.5, 0.0, 260.0, 250.5, 0.0, 0.0, 1.0},
                    at::kDouble)
      .reshape({2, 3, 3});
}

ScaramuzzaParams WithStretch(ScaramuzzaParams p, ScaramuzzaParams::Stretch stretch) {
  p.stretch = stretch;
  return p;
}

// Pixels every `step` columns/rows plus the last column/row, so all four corners are included.
at::Tensor StridedPixels(int64_t width, int64_t height, int64_t step) {
  std::vector<double> us, vs;
  for (int64_t u = 0; u < width; u += step) us.push_back(static_cast<double>(u));
  if (us.back() != static_cast<double>(width - 1)) us.push_back(static_cast<double>(width - 1));
  for (int64_t v = 0; v < height; v += step) vs.push_back(static_cast<double>(v));
  if (vs.back() != static_cast<double>(height - 1)) vs.push_back(static_cast<double>(height - 1));
  std::vector<double> flat;
  for (double v : vs) {
    for (double u : us) {
      flat.push_back(u);
      flat.push_back(v);
    }
  }
  return at::tensor(flat, at::kDouble).reshape({1, -1, 2});
}

TEST(PinholeCameras, RoundTripsPixelsAndDepthWithPerRowIntrinsics) {
  ASSERT_OK_AND_ASSIGN(PinholeCameras camera,
                       PinholeCameras::Create(TwoPinholeIntrinsics(), 640, 480));
  EXPECT_EQ(camera.Name(), "pinhole");
  colon3r::ManualSeedCpu(11);
  const at::Tensor pixels =
      at::rand({3, 50, 2}, at::kDouble) * at::tensor({639.0, 479.0}, at::kDouble);
  const at::Tensor depth = 0.5 + 10.0 * at::rand({3, 50}, at::kDouble);
  const at::Tensor frames = at::tensor({1, 0, 1}, at::kLong);
  const at::Tensor points = camera.Unproject(pixels, depth, frames);
  ASSERT_EQ(points.sizes(), (std::vector<int64_t>{3, 50, 3}));
  // Row 1 uses frame 0: x = (u - cx) / fx * d.
  const double u = pixels[1][7][0].item<double>(), d = depth[1][7].item<double>();
  EXPECT_NEAR(points[1][7][0].item<double>(), (u - 320.0) / 500.0 * d, 1e-12);
  EXPECT_NEAR(points[1][7][2].item<double>(), d, 1e-12);
  const Projection projection = camera.Project(points, frames);
  EXPECT_TRUE(projection.valid.all().item<bool>());
  EXPECT_LT(MaxAbs(projection.pixels - pixels), 1e-9);
  EXPECT_LT(MaxAbs(projection.depth - depth), 1e-12);
  // Projecting row 1 with frame 1's intrinsics instead must not reproduce the pixels.
  const Projection wrong = camera.Project(points, at::tensor({1, 1, 1}, at::kLong));
  EXPECT_GT(MaxAbs(wrong.pixels[1] - pixels[1]), 1.0);
}

TEST(PinholeCameras, KeepsFloat32AndMarksPointsBehindTheCameraInvalid) {
  ASSERT_OK_AND_ASSIGN(PinholeCameras camera,
                       PinholeCameras::Create(TwoPinholeIntrinsics().to(at::kFloat), 640, 480));
  const at::Tensor points =
      at::tensor({0.1f, 0.2f, 2.0f, 0.1f, 0.2f, 0.0f, 0.1f, 0.2f, -3.0f}, at::kFloat)
          .reshape({1, 3, 3});
  const Projection projection = camera.Project(points, at::tensor({0}, at::kLong));
  EXPECT_EQ(projection.pixels.scalar_type(), at::kFloat);
  EXPECT_TRUE(projection.valid[0][0].item<bool>());
  EXPECT_FALSE(projection.valid[0][1].item<bool>());
  EXPECT_FALSE(projection.valid[0][2].item<bool>());
  EXPECT_TRUE(at::isfinite(projection.pixels).all().item<bool>());
  EXPECT_NEAR(projection.pixels[0][0][0].item<float>(), 500.0f * 0.05f + 320.0f, 1e-4);
}

TEST(PinholeCameras, RejectsMalformedIntrinsicsNamingTheField) {
  EXPECT_THAT(PinholeCameras::Create(at::eye(3, at::kDouble), 640, 480).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("intrinsics: expected [S,3,3]")));
  at::Tensor k = TwoPinholeIntrinsics();
  k[1][0][0] = -1.0;
  EXPECT_THAT(PinholeCameras::Create(k, 640, 480).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("fx of frame 1")));
  EXPECT_THAT(PinholeCameras::Create(TwoPinholeIntrinsics(), 0, 480).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("width > 0")));
}

// CreateUnread checks on the host what Create does there and counts the focal lengths instead
// of reading them; its cameras project as Create's.
TEST(PinholeCameras, CreateUnreadCountsBadFocalLengthsAndChecksTheRest) {
  at::Tensor bad_focal;
  ASSERT_OK_AND_ASSIGN(const PinholeCameras good,
                       PinholeCameras::CreateUnread(TwoPinholeIntrinsics(), 640, 480, &bad_focal));
  EXPECT_EQ(bad_focal.dim(), 0);
  EXPECT_EQ(bad_focal.item<int64_t>(), 0);
  EXPECT_TRUE(at::equal(good.intrinsics(), TwoPinholeIntrinsics()));
  at::Tensor k = TwoPinholeIntrinsics();
  k[1][0][0] = -1.0;
  k[0][1][1] = std::numeric_limits<double>::infinity();
  ASSERT_TRUE(PinholeCameras::CreateUnread(k, 640, 480, &bad_focal).ok());
  EXPECT_EQ(bad_focal.item<int64_t>(), 2);
  EXPECT_THAT(PinholeCameras::CreateUnread(at::eye(3, at::kDouble), 640, 480, &bad_focal).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("intrinsics: expected [S,3,3]")));
  EXPECT_THAT(PinholeCameras::CreateUnread(TwoPinholeIntrinsics(), 640, 0, &bad_focal).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("height > 0")));
}

TEST(ScaramuzzaParams, C3vdV1HoldsTheOfficialCalibrationAndValidates) {
  const ScaramuzzaParams p = ScaramuzzaParams::C3vdV1();
  EXPECT_EQ(p.width, 1350);
  EXPECT_EQ(p.height, 1080);
  EXPECT_DOUBLE_EQ(p.cx, 678.544839263292);
  EXPECT_DOUBLE_EQ(p.cy, 542.975887548343);
  EXPECT_DOUBLE_EQ(p.a0, 769.243600037458);
  EXPECT_DOUBLE_EQ(p.a2, -8.12770624150226e-4);
  EXPECT_DOUBLE_EQ(p.a3, 6.25674244578925e-7);
  EXPECT_DOUBLE_EQ(p.a4, -1.19662182144280e-9);
  EXPECT_DOUBLE_EQ(p.c, 0.999986882249990);
  EXPECT_DOUBLE_EQ(p.d, 0.00288273829525059);
  EXPECT_DOUBLE_EQ(p.e, -0.00296316513429569);
  EXPECT_EQ(p.stretch, ScaramuzzaParams::Stretch::kRenderer);
  EXPECT_OK(p.Validate());
}

TEST(ScaramuzzaParams, ValidateNamesTheViolatedField) {
  ScaramuzzaParams p = ScaramuzzaParams::C3vdV1();
  p.a0 = 0.0;
  EXPECT_THAT(p.Validate(), StatusIs(StatusCode::kInvalidArgument, HasSubstr("a0: expected > 0")));
  p = ScaramuzzaParams::C3vdV1();
  p.c = 0.5, p.d = 1.0, p.e = 0.5;  // det [[c, e], [d, 1]] = c - e d = 0
  EXPECT_THAT(p.Validate(), StatusIs(StatusCode::kInvalidArgument, HasSubstr("stretch matrix")));
  p = ScaramuzzaParams::C3vdV1();
  p.height = 0;
  EXPECT_THAT(p.Validate(), StatusIs(StatusCode::kInvalidArgument, HasSubstr("height")));
  EXPECT_THAT(ScaramuzzaCamera::Create(p).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("height")));
}

TEST(ScaramuzzaCamera, StretchMatrixFollowsTheChosenConvention) {
  const ScaramuzzaParams p = ScaramuzzaParams::C3vdV1();
  const Eigen::Matrix2d renderer = StretchMatrix(p);
  const Eigen::Matrix2d ocam = StretchMatrix(WithStretch(p, ScaramuzzaParams::Stretch::kOCamCalib));
  EXPECT_DOUBLE_EQ(renderer(0, 1), p.e);
  EXPECT_DOUBLE_EQ(renderer(1, 0), p.d);
  EXPECT_DOUBLE_EQ(ocam(0, 1), p.d);
  EXPECT_DOUBLE_EQ(ocam(1, 0), p.e);
  // DATASETS.md §1.6: the two orders differ by about (d - e) |v - cy| ~ 3 px at the border.
  const Eigen::Vector3d corner_ray = ScaramuzzaUnprojectScalar(p, {0.0, 0.0}, 1.0);
  const auto a = ScaramuzzaProjectScalar(p, corner_ray);
  const auto b =
      ScaramuzzaProjectScalar(WithStretch(p, ScaramuzzaParams::Stretch::kOCamCalib), corner_ray);
  ASSERT_TRUE(a && b);
  EXPECT_GT((*a - *b).norm(), 1.0);
  EXPECT_LT((*a - *b).norm(), 8.0);
}

// Every 5th pixel of the 1350x1080 C3VD image plus its last row/column (all four corners).
// Beyond rho ~ 840 px (the corners) the C3VD rays point backwards (z(rho) < 0, > 90 degrees off
// axis), so a positive camera-axis depth cannot lie on them: the round trip uses a depth with the
// sign of the ray's z there, i.e. a point on the ray itself.
TEST(ScaramuzzaCamera, RoundTripsPixelsAllOverTheC3vdImageInBothStretchConventions) {
  for (const auto stretch :
       {ScaramuzzaParams::Stretch::kRenderer, ScaramuzzaParams::Stretch::kOCamCalib}) {
    const ScaramuzzaParams p = WithStretch(ScaramuzzaParams::C3vdV1(), stretch);
    ASSERT_OK_AND_ASSIGN(ScaramuzzaCamera camera, ScaramuzzaCamera::Create(p));
    const at::Tensor pixels = StridedPixels(p.width, p.height, 5);
    const int64_t m = pixels.size(1);
    colon3r::ManualSeedCpu(5);
    at::Tensor depth = 0.5 + 20.0 * at::rand({1, m}, at::kDouble);
    auto pixel_data = pixels.accessor<double, 3>();
    int backward_rays = 0;
    for (int64_t k = 0; k < m; ++k) {
      const Eigen::Vector2d uv(pixel_data[0][k][0], pixel_data[0][k][1]);
      const double rho = (StretchMatrix(p).inverse() * (uv - Eigen::Vector2d(p.cx, p.cy))).norm();
      if (ScaramuzzaZ(p, rho) < 0) {
        depth[0][k] = -depth[0][k];
        ++backward_rays;
      }
    }
    EXPECT_GT(backward_rays, 0);  // the corners
    const at::Tensor points = camera.Unproject(pixels, depth, at::Tensor());
    // The batched unprojection equals the scalar one.
    auto point_data = points.accessor<double, 3>();
    double unproject_error = 0.0;
    for (int64_t k = 0; k < m; k += 97) {
      const Eigen::Vector3d ref = ScaramuzzaUnprojectScalar(
          p, {pixel_data[0][k][0], pixel_data[0][k][1]}, depth[0][k].item<double>());
      for (int c = 0; c < 3; ++c) {
        unproject_error = std::max(
            unproject_error, std::abs(point_data[0][k][c] - ref(c)) / (1.0 + std::abs(ref(c))));
      }
    }
    EXPECT_LT(unproject_error, 1e-12);
    const Projection projection = camera.Project(points, at::Tensor());
    EXPECT_TRUE(projection.valid.all().item<bool>());
    EXPECT_LT(MaxAbs(projection.pixels - pixels), 1e-8) << "stretch " << static_cast<int>(stretch);
    EXPECT_LT(MaxAbs(projection.depth - depth), 1e-12);
  }
}

TEST(ScaramuzzaCamera, BatchedNewtonRootEqualsTheExactCompanionRoot) {
  for (const auto stretch :
       {ScaramuzzaParams::Stretch::kRenderer, ScaramuzzaParams::Stretch::kOCamCalib}) {
    const ScaramuzzaParams p = WithStretch(ScaramuzzaParams::C3vdV1(), stretch);
    ASSERT_OK_AND_ASSIGN(ScaramuzzaCamera camera, ScaramuzzaCamera::Create(p));
    // Directions from on-axis to 175 degrees off axis (in front of and behind the camera).
    std::mt19937 rng(1234);
    std::uniform_real_distribution<double> theta(0.0, 175.0 * kPi / 180.0), phi(-kPi, kPi),
        range(0.1, 50.0);
    std::vector<Eigen::Vector3d> pts;
    for (int k = 0; k < 2000; ++k) {
      const double t = theta(rng), f = phi(rng), r = range(rng);
      pts.emplace_back(r * std::sin(t) * std::cos(f), r * std::sin(t) * std::sin(f),
                       r * std::cos(t));
    }
    pts.emplace_back(1e-12, -2e-12, 3.0);  // nearly on the axis
    pts.emplace_back(2.0, 1.0, 0.0);       // exactly 90 degrees off axis
    std::vector<double> flat;
    for (const auto& x : pts) flat.insert(flat.end(), {x.x(), x.y(), x.z()});
    const at::Tensor points = at::tensor(flat, at::kDouble).reshape({1, -1, 3});
    const Projection projection = camera.Project(points, at::Tensor());
    auto uv = projection.pixels.accessor<double, 3>();
    auto valid = projection.valid.accessor<bool, 2>();
    double max_error = 0.0;
    for (size_t k = 0; k < pts.size(); ++k) {
      const auto exact = ScaramuzzaProjectScalar(p, pts[k]);
      ASSERT_TRUE(exact.has_value()) << "point " << k;
      ASSERT_TRUE(valid[0][k]) << "point " << k << " = " << pts[k].transpose();
      max_error = std::max(
          {max_error, std::abs(uv[0][k][0] - exact->x()), std::abs(uv[0][k][1] - exact->y())});
    }
    EXPECT_LT(max_error, 1e-9);
  }
}

TEST(ScaramuzzaCamera, ProjectsTheOpticalAxisToTheCentreAndRejectsTheRearAxis) {
  ASSERT_OK_AND_ASSIGN(ScaramuzzaCamera camera,
                       ScaramuzzaCamera::Create(ScaramuzzaParams::C3vdV1()));
  const at::Tensor points =
      at::tensor({0.0, 0.0, 4.0, 0.0, 0.0, -4.0, 0.0, 0.0, 0.0}, at::kDouble).reshape({1, 3, 3});
  const Projection projection = camera.Project(points, at::Tensor());
  EXPECT_TRUE(projection.valid[0][0].item<bool>());
  EXPECT_NEAR(projection.pixels[0][0][0].item<double>(), camera.params().cx, 1e-12);
  EXPECT_NEAR(projection.pixels[0][0][1].item<double>(), camera.params().cy, 1e-12);
  EXPECT_FALSE(projection.valid[0][1].item<bool>());
  EXPECT_FALSE(projection.valid[0][2].item<bool>());
  EXPECT_FALSE(ScaramuzzaProjectScalar(camera.params(), {0.0, 0.0, -4.0}).has_value());
}

TEST(ScaramuzzaCamera, Float32AgreesWithFloat64) {
  ASSERT_OK_AND_ASSIGN(ScaramuzzaCamera camera,
                       ScaramuzzaCamera::Create(ScaramuzzaParams::C3vdV1()));
  colon3r::ManualSeedCpu(8);
  const at::Tensor pixels = StridedPixels(1350, 1080, 37);
  const at::Tensor depth = 1.0 + at::rand({1, pixels.size(1)}, at::kDouble);
  const at::Tensor points = camera.Unproject(pixels, depth, at::Tensor());
  const Projection p64 = camera.Project(points, at::Tensor());
  const Projection p32 = camera.Project(points.to(at::kFloat), at::Tensor());
  EXPECT_EQ(p32.pixels.scalar_type(), at::kFloat);
  const at::Tensor both = p64.valid & p32.valid;
  EXPECT_TRUE(at::equal(p64.valid, p32.valid));
  EXPECT_LT(MaxAbs((p32.pixels.to(at::kDouble) - p64.pixels).masked_select(both.unsqueeze(-1))),
            5e-3);
}

// The projection differentiates through the root by the implicit-function theorem; compare with
// central finite differences (relative tolerance 1e-6) in front of and behind the image plane.
TEST(ScaramuzzaCamera, ProjectionGradientMatchesFiniteDifferences) {
  ASSERT_OK_AND_ASSIGN(ScaramuzzaCamera camera,
                       ScaramuzzaCamera::Create(ScaramuzzaParams::C3vdV1()));
  for (const Eigen::Vector3d& x0 :
       {Eigen::Vector3d(2.0, -1.0, 5.0), Eigen::Vector3d(3.0, 2.0, -1.0),
        Eigen::Vector3d(0.01, 0.02, 3.0)}) {
    for (int out = 0; out < 2; ++out) {
      at::Tensor points =
          at::tensor({x0.x(), x0.y(), x0.z()}, at::kDouble).reshape({1, 1, 3}).requires_grad_(true);
      const Projection projection = camera.Project(points, at::Tensor());
      ASSERT_TRUE(projection.valid.all().item<bool>());
      projection.pixels.select(-1, out).sum().backward();
      const at::Tensor grad = points.grad();
      for (int c = 0; c < 3; ++c) {
        const double h = 1e-6;
        Eigen::Vector3d plus = x0, minus = x0;
        plus(c) += h;
        minus(c) -= h;
        const double fd = ((*ScaramuzzaProjectScalar(camera.params(), plus))(out) -
                           (*ScaramuzzaProjectScalar(camera.params(), minus))(out)) /
                          (2 * h);
        const double ad = grad[0][0][c].item<double>();
        EXPECT_NEAR(ad, fd, 1e-6 * (1.0 + std::abs(fd)))
            << "point " << x0.transpose() << " output " << out << " coord " << c;
      }
    }
  }
}

TEST(PixelGrid, HoldsColumnThenRowAtPixelCentres) {
  const at::Tensor grid = PixelGrid(3, 4, at::kDouble);
  ASSERT_EQ(grid.sizes(), (std::vector<int64_t>{3, 4, 2}));
  EXPECT_EQ(grid[2][1][0].item<double>(), 1.0);  // u = column
  EXPECT_EQ(grid[2][1][1].item<double>(), 2.0);  // v = row
  EXPECT_EQ(grid[0][3][0].item<double>(), 3.0);
}

TEST(InImage, AppliesTheBorderOnAllFourSides) {
  const at::Tensor pixels =
      at::tensor({0.0, 0.0, 1.0, 1.0, 8.0, 5.0, 8.5, 5.0, 9.0, 6.0, NAN, 2.0}, at::kDouble)
          .reshape({6, 2});
  const at::Tensor none = InImage(pixels, 10, 7, 0.0);
  const at::Tensor one = InImage(pixels, 10, 7, 1.0);
  EXPECT_TRUE(at::equal(none, Bools({1, 1, 1, 1, 1, 0})));
  EXPECT_TRUE(at::equal(one, Bools({0, 1, 1, 0, 0, 0})));
}

}  // namespace
}  // namespace colon3r::geometry
