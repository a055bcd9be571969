#include "colon3r/geometry/cross_view.hpp"
#include "colon3r/tensor/torch_compat.hpp"

#include <Eigen/Geometry>

#include <cmath>
#include <limits>
#include <vector>

#include "colon3r/geometry/depth.hpp"
#include "colon3r/geometry/se3.hpp"
#include "colon3r/testing/status_matchers.hpp"

namespace colon3r::geometry {
namespace {

using ::colon3r::testing::StatusIs;
using ::testing::HasSubstr;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kPi = 3.14159265358979323846;

// ---- Scenes with known geometry -------------------------------------------------------------

PinholeCameras MakePinhole(int64_t frames, int64_t width = 48, int64_t height = 40,
                           double focal = 40.0) {
  const at::Tensor k =
      at::tensor({focal, 0.0, (width - 1) / 2.0, 0.0, focal, (height - 1) / 2.0, 0.0, 0.0, 1.0},
                 at::kDouble)
          .reshape({1, 3, 3})
          .repeat({frames, 1, 1});
  return PinholeCameras::Create(k, width, height).value();
}

// The C3VD v1 camera at a tenth of its resolution (135x108): same field of view (a_k scaled so
// that z(rho) / rho is unchanged for rho -> rho / 10).
ScaramuzzaCamera MakeMiniC3vd() {
  ScaramuzzaParams p = ScaramuzzaParams::C3vdV1();
  const double k = 0.1;
  p.width = 135;
  p.height = 108;
  p.cx *= k;
  p.cy *= k;
  p.a0 *= k;
  p.a2 /= k;
  p.a3 /= k * k;
  p.a4 /= k * k * k;
  return ScaramuzzaCamera::Create(p).value();
}

Eigen::Matrix3d Rot(double degrees, const Eigen::Vector3d& axis) {
  return Eigen::AngleAxisd(degrees * kPi / 180.0, axis.normalized()).toRotationMatrix();
}

// World-to-camera pose of a camera at `centre` with camera-to-world rotation R^T.
SE3 CameraAt(const Eigen::Vector3d& centre,
             const Eigen::Matrix3d& r = Eigen::Matrix3d::Identity()) {
  SE3 pose;
  pose.R = r;
  pose.t = -(r * centre);
  return pose;
}

at::Tensor Stack(const std::vector<SE3>& poses) {
  std::vector<at::Tensor> rows;
  for (const SE3& pose : poses) rows.push_back(SE3ToTensor(pose));
  return at::stack(rows);
}

enum class Surface { kPlane, kSphere };
struct SurfaceSpec {
  Surface kind = Surface::kPlane;
  Eigen::Vector3d vec = Eigen::Vector3d::UnitZ();  // plane normal n / sphere centre
  double scalar = 10.0;                            // plane offset c (n.X = c) / sphere radius
};

// Camera-axis depth [N,M] at pixels [N,M,2] of frames [N] by ray casting `surface`; NaN where the
// pixel's ray misses it or points backwards (z(rho) < 0 rays of the Scaramuzza model).
at::Tensor RayCast(const CameraModel& camera, const at::Tensor& extrinsics,
                   const at::Tensor& pixels, const at::Tensor& frames, const SurfaceSpec& surface) {
  const at::Tensor ones = at::ones(pixels.sizes().slice(0, 2), at::kDouble);
  // q has z = 1; the pixel's true ray is +q where the round trip reproduces the pixel.
  const at::Tensor q = camera.Unproject(pixels, ones, frames);
  const Projection back = camera.Project(q, frames);
  const at::Tensor forward = back.valid & ((back.pixels - pixels).abs().amax(-1) < 1e-6);
  const at::Tensor e = extrinsics.index_select(0, frames);
  const at::Tensor r = e.narrow(-1, 0, 3);
  const at::Tensor centre =
      -at::matmul(r.transpose(1, 2), e.narrow(-1, 3, 1)).squeeze(-1);  // [N,3]
  const at::Tensor dir = at::matmul(q, r);                             // rows of R^T q
  const at::Tensor v = at::tensor({surface.vec.x(), surface.vec.y(), surface.vec.z()}, at::kDouble);
  at::Tensor depth;
  if (surface.kind == Surface::kPlane) {
    depth = (surface.scalar - at::matmul(centre, v).unsqueeze(1)) / at::matmul(dir, v);
  } else {
    const at::Tensor oc = (centre - v).unsqueeze(1);  // [N,1,3]
    const at::Tensor a = (dir * dir).sum(-1), b = 2.0 * (dir * oc).sum(-1);
    const at::Tensor c = (oc * oc).sum(-1) - surface.scalar * surface.scalar;
    depth = (-b + at::sqrt(b * b - 4.0 * a * c)) / (2.0 * a);
  }
  return at::where(forward & at::isfinite(depth) & (depth > 0), depth, at::full_like(depth, kNaN));
}

// Depth maps [S,H,W] of every frame of the window.
at::Tensor RayCastMaps(const CameraModel& camera, const at::Tensor& extrinsics,
                       const SurfaceSpec& surface) {
  const int64_t s = extrinsics.size(0), h = camera.height(), w = camera.width();
  const at::Tensor pixels =
      PixelGrid(h, w, at::kDouble).reshape({1, h * w, 2}).expand({s, h * w, 2});
  return RayCast(camera, extrinsics, pixels, at::arange(s, at::kLong), surface).reshape({s, h, w});
}

// Depth that camera j sees along the continuous pixel u' of each pair: [P,H,W].
at::Tensor RayCastAtTransferredPixels(const CameraModel& camera, const at::Tensor& extrinsics,
                                      const CrossViewTransfer& transfer,
                                      const SurfaceSpec& surface) {
  const int64_t p = transfer.pixels.size(0), h = camera.height(), w = camera.width();
  at::Tensor pixels = transfer.pixels.reshape({p, h * w, 2});
  pixels = at::where(transfer.valid.reshape({p, h * w, 1}), pixels, at::full_like(pixels, 1.0));
  return RayCast(camera, extrinsics, pixels, transfer.pairs.dst, surface).reshape({p, h, w});
}

double MaxAbsWhere(const at::Tensor& values, const at::Tensor& mask) {
  const at::Tensor selected = values.masked_select(mask);
  return selected.numel() ? selected.abs().max().item<double>() : 0.0;
}

double Fraction(const at::Tensor& mask) { return mask.to(at::kDouble).mean().item<double>(); }

// ---- Pairs and error messages ---------------------------------------------------------------

TEST(AllDirectedPairs, ListsEveryOrderedPairOnceInSourceMajorOrder) {
  const PairIndex three = AllDirectedPairs(3);
  EXPECT_TRUE(at::equal(three.src, at::tensor({0, 0, 1, 1, 2, 2}, at::kLong)));
  EXPECT_TRUE(at::equal(three.dst, at::tensor({1, 2, 0, 2, 0, 1}, at::kLong)));
  const PairIndex eight = AllDirectedPairs(8);
  EXPECT_EQ(eight.src.size(0), 56);
  EXPECT_FALSE(at::eq(eight.src, eight.dst).any().item<bool>());
  EXPECT_EQ(AllDirectedPairs(1).src.size(0), 0);
}

TEST(TransferAllPairs, NamesTheTensorWhoseShapeDisagrees) {
  const PinholeCameras camera = MakePinhole(3);
  const at::Tensor depth = at::ones({3, 40, 48}, at::kDouble);
  EXPECT_THAT(TransferAllPairs(depth, at::zeros({2, 3, 4}, at::kDouble), camera).status(),
              StatusIs(StatusCode::kInvalidArgument,
                       HasSubstr("extrinsics: expected [S,3,4] with S=3, got [2,3,4]")));
  EXPECT_THAT(
      TransferAllPairs(at::ones({3, 40, 47}, at::kDouble), at::zeros({3, 3, 4}, at::kDouble),
                       camera)
          .status(),
      StatusIs(StatusCode::kInvalidArgument, HasSubstr("depth: expected [S,H,W] with H=40, W=48")));
  EXPECT_THAT(TransferAllPairs(depth, at::zeros({3, 3, 4}, at::kDouble), MakePinhole(2)).status(),
              StatusIs(StatusCode::kInvalidArgument,
                       HasSubstr("intrinsics: expected [S,3,3] with S=3, got [2,3,3]")));
}

// ---- Geometry ---------------------------------------------------------------------------------

// A plane fronto-parallel to every camera (all share one orientation) has a constant depth map
// in each view, which bilinear sampling reproduces exactly: the true depth leaves zero residual
// r = D_j(u') - d~ for the pinhole and for the omnidirectional C3VD model.
TEST(TransferAllPairs, TrueDepthOfAFrontoParallelPlaneGivesZeroResidual) {
  const at::Tensor extrinsics =
      Stack({CameraAt({0.0, 0.0, 0.0}), CameraAt({0.4, -0.2, 0.5}), CameraAt({-0.3, 0.3, -0.6})});
  const SurfaceSpec plane{Surface::kPlane, Eigen::Vector3d::UnitZ(), 10.0};
  const PinholeCameras pinhole = MakePinhole(3);
  const ScaramuzzaCamera omni = MakeMiniC3vd();
  for (const CameraModel* camera : std::vector<const CameraModel*>{&pinhole, &omni}) {
    const at::Tensor depth = RayCastMaps(*camera, extrinsics, plane);
    ASSERT_OK_AND_ASSIGN(const CrossViewTransfer transfer,
                         TransferAllPairs(depth, extrinsics, *camera));
    ASSERT_EQ(transfer.valid.sizes(), (std::vector<int64_t>{6, camera->height(), camera->width()}));
    const at::Tensor sampled =
        SampleBilinear(depth.index_select(0, transfer.pairs.dst), transfer.pixels);
    const at::Tensor usable = transfer.valid & at::isfinite(sampled);
    const at::Tensor seen = at::isfinite(depth).index_select(0, transfer.pairs.src);
    for (int64_t p = 0; p < 6; ++p) {
      EXPECT_GT(Fraction(usable[p]) / Fraction(seen[p]), 0.6) << camera->Name() << " pair " << p;
    }
    EXPECT_LT(MaxAbsWhere(sampled - transfer.depth, usable), 1e-9) << camera->Name();
  }
}

// For pure translations and a fronto-parallel plane, scaling every depth by s (poses unchanged)
// gives X_j = s X_i + t_rel, d~ = s D_i + t_z and D_j(u') = s (D_i + t_z): the residual is exactly
// r = (s - 1) t_z of the pair's relative translation.
TEST(TransferAllPairs, ScalingAllDepthsGivesTheAnalyticResidual) {
  const std::vector<Eigen::Vector3d> centres = {
      {0.0, 0.0, 0.0}, {0.4, -0.2, 0.5}, {-0.3, 0.3, -0.6}};
  const at::Tensor extrinsics =
      Stack({CameraAt(centres[0]), CameraAt(centres[1]), CameraAt(centres[2])});
  const PinholeCameras camera = MakePinhole(3);
  const at::Tensor depth =
      RayCastMaps(camera, extrinsics, {Surface::kPlane, Eigen::Vector3d::UnitZ(), 10.0});
  const double s = 1.5;
  ASSERT_OK_AND_ASSIGN(const CrossViewTransfer transfer,
                       TransferAllPairs(s * depth, extrinsics, camera));
  const at::Tensor sampled =
      SampleBilinear((s * depth).index_select(0, transfer.pairs.dst), transfer.pixels);
  const at::Tensor residual = sampled - transfer.depth;
  for (int64_t p = 0; p < 6; ++p) {
    const int64_t i = transfer.pairs.src[p].item<int64_t>(),
                  j = transfer.pairs.dst[p].item<int64_t>();
    const double t_z = centres[i].z() - centres[j].z();  // t_rel = t_j - t_i = C_i - C_j
    ASSERT_NE(t_z, 0.0);
    const at::Tensor usable = transfer.valid[p] & at::isfinite(sampled[p]);
    EXPECT_GT(Fraction(usable), 0.5) << "pair " << p;
    EXPECT_LT(MaxAbsWhere(residual[p] - (s - 1.0) * t_z, usable), 1e-9) << "pair " << p;
  }
}

// A tilted plane seen by rotated cameras: d~ equals the depth camera j sees at the continuous u'
// (exact geometry), and since a plane's inverse depth is affine in pinhole pixel coordinates,
// bilinear sampling of 1/D_j reproduces 1/d~ exactly.
TEST(TransferAllPairs, TiltedPlaneTransfersToTheDepthSeenInTheTargetView) {
  const at::Tensor extrinsics =
      Stack({CameraAt({0.0, 0.0, 0.0}), CameraAt({0.5, 0.1, 0.3}, Rot(6.0, {0.0, 1.0, 0.2})),
             CameraAt({-0.4, -0.3, 0.2}, Rot(-5.0, {1.0, 0.3, 0.0}))});
  const SurfaceSpec plane{Surface::kPlane, Eigen::Vector3d(0.2, -0.1, 1.0).normalized(), 8.0};
  const PinholeCameras camera = MakePinhole(3);
  const at::Tensor depth = RayCastMaps(camera, extrinsics, plane);
  ASSERT_OK_AND_ASSIGN(const CrossViewTransfer transfer,
                       TransferAllPairs(depth, extrinsics, camera));
  const at::Tensor exact = RayCastAtTransferredPixels(camera, extrinsics, transfer, plane);
  EXPECT_GT(Fraction(transfer.valid), 0.7);
  EXPECT_LT(MaxAbsWhere((exact - transfer.depth) / transfer.depth, transfer.valid), 1e-12);
  const at::Tensor inverse =
      SampleBilinear((1.0 / depth).index_select(0, transfer.pairs.dst), transfer.pixels);
  EXPECT_LT(MaxAbsWhere((inverse - 1.0 / transfer.depth) * transfer.depth, transfer.valid), 1e-9);
}

// Three C3VD-like omnidirectional cameras inside a sphere (a crude colon): from the inside every
// surface point is visible from every camera, so d~ must equal the depth camera j sees along u'.
TEST(TransferAllPairs, SphereSeenFromInsideByOmnidirectionalCamerasTransfersExactly) {
  const ScaramuzzaCamera camera = MakeMiniC3vd();
  const at::Tensor extrinsics =
      Stack({CameraAt({0.0, 0.0, 0.0}), CameraAt({0.8, -0.4, 1.0}, Rot(10.0, {0.0, 1.0, 0.0})),
             CameraAt({-0.6, 0.5, 2.0}, Rot(-12.0, {1.0, 0.5, 0.0}))});
  const SurfaceSpec sphere{Surface::kSphere, Eigen::Vector3d(0.0, 0.0, 6.0), 10.0};
  const at::Tensor depth = RayCastMaps(camera, extrinsics, sphere);
  ASSERT_OK_AND_ASSIGN(const CrossViewTransfer transfer,
                       TransferAllPairs(depth, extrinsics, camera));
  const at::Tensor exact = RayCastAtTransferredPixels(camera, extrinsics, transfer, sphere);
  const at::Tensor seen = at::isfinite(depth).index_select(0, transfer.pairs.src);
  EXPECT_GT(Fraction(transfer.valid) / Fraction(seen), 0.6);
  const at::Tensor checked = transfer.valid & at::isfinite(exact);
  EXPECT_GT(Fraction(checked) / Fraction(transfer.valid), 0.99);
  EXPECT_LT(MaxAbsWhere((exact - transfer.depth) / transfer.depth, checked), 1e-9);
  // Bilinear sampling of the true depth map only approximates a curved surface's depth.
  const at::Tensor sampled =
      SampleBilinear(depth.index_select(0, transfer.pairs.dst), transfer.pixels);
  const at::Tensor usable = transfer.valid & at::isfinite(sampled);
  const at::Tensor relative =
      ((sampled - transfer.depth) / transfer.depth).abs().masked_select(usable);
  EXPECT_LT(relative.mean().item<double>(), 1e-3);
}

// Camera 1 sits at camera 0's centre but looks the other way: the plane in front of camera 0 is
// behind it, so nothing transfers between them (pinhole and omnidirectional alike, although the
// omnidirectional model projects many of those points: d~ < 0 is what rules them out).
TEST(TransferAllPairs, PointsBehindTheTargetCameraAreInvalid) {
  const at::Tensor extrinsics =
      Stack({CameraAt({0.0, 0.0, 0.0}), CameraAt({0.0, 0.0, 0.0}, Rot(180.0, {0.0, 1.0, 0.0})),
             CameraAt({0.3, 0.0, 0.2})});
  const SurfaceSpec plane{Surface::kPlane, Eigen::Vector3d::UnitZ(), 10.0};
  const PinholeCameras pinhole = MakePinhole(3);
  const ScaramuzzaCamera omni = MakeMiniC3vd();
  for (const CameraModel* camera : std::vector<const CameraModel*>{&pinhole, &omni}) {
    at::Tensor depth = RayCastMaps(*camera, extrinsics, plane);
    // Give camera 1 a valid-looking depth map anyway, so only the geometry can reject it.
    depth[1] = at::where(at::isfinite(depth[0]), depth[0], at::full_like(depth[0], 5.0));
    ASSERT_OK_AND_ASSIGN(const CrossViewTransfer transfer,
                         TransferAllPairs(depth, extrinsics, *camera));
    const at::Tensor seen0 = at::isfinite(depth[0]);
    // Pair 0 is (0,1): X_j = R_y(180) X_0, z = -Z_0 < 0.
    EXPECT_FALSE(transfer.valid[0].any().item<bool>()) << camera->Name();
    EXPECT_TRUE((transfer.depth[0].masked_select(seen0) < 0).all().item<bool>()) << camera->Name();
    // The model itself accepts many of those points (omnidirectional: up to ~178 degrees).
    const at::Tensor behind =
        TransformPoints(RelativePose(extrinsics[0], extrinsics[1]),
                        DepthToCameraPoints(depth, *camera)[0].reshape({-1, 3}))
            .unsqueeze(0);
    const double accepted = Fraction(camera->Project(behind, at::tensor({1}, at::kLong))
                                         .valid.reshape(seen0.sizes())
                                         .masked_select(seen0));
    if (camera->Name() == "scaramuzza") {
      EXPECT_GT(accepted, 0.9);
    } else {
      EXPECT_EQ(accepted, 0.0);
    }
    // Pair 1 is (0,2): an ordinary pair still transfers.
    EXPECT_GT(Fraction(transfer.valid[1]) / Fraction(seen0), 0.5) << camera->Name();
  }
}

// ---- Differentiability ------------------------------------------------------------------------

TEST(SampleBilinear, UsesAlignCornersPixelCentresAndZeroPadding) {
  colon3r::ManualSeedCpu(4);
  const at::Tensor maps = at::rand({2, 4, 5}, at::kDouble);
  const at::Tensor pixels =
      at::tensor({2.0, 1.0, 2.5, 1.5, 4.0, 3.0, -3.0, 1.0, kNaN, 1.0, 0.25, 2.0}, at::kDouble)
          .reshape({1, 6, 2})
          .repeat({2, 1, 1});
  const at::Tensor out = SampleBilinear(maps, pixels);
  ASSERT_EQ(out.sizes(), (std::vector<int64_t>{2, 6}));
  for (int64_t n = 0; n < 2; ++n) {
    EXPECT_NEAR(out[n][0].item<double>(), maps[n][1][2].item<double>(), 1e-14);
    EXPECT_NEAR(out[n][1].item<double>(),
                (maps[n][1][2] + maps[n][1][3] + maps[n][2][2] + maps[n][2][3]).item<double>() / 4,
                1e-14);
    EXPECT_NEAR(out[n][2].item<double>(), maps[n][3][4].item<double>(), 1e-14);  // last corner
    EXPECT_EQ(out[n][3].item<double>(), 0.0);                                    // outside
    EXPECT_EQ(out[n][4].item<double>(), 0.0);                                    // NaN pixel
    EXPECT_NEAR(out[n][5].item<double>(),
                (0.75 * maps[n][2][0] + 0.25 * maps[n][2][1]).item<double>(), 1e-14);
  }
}

// d(sum w * sample)/d maps and d/d pixels against central finite differences (tolerance 1e-7).
TEST(SampleBilinear, GradientFlowsToTheMapAndPixelsAsFiniteDifferencesPredict) {
  colon3r::ManualSeedCpu(9);
  const at::Tensor maps0 = at::rand({2, 5, 6}, at::kDouble);
  const at::Tensor pixels0 =
      at::rand({2, 7, 2}, at::kDouble) * at::tensor({4.6, 3.6}, at::kDouble) + 0.2;
  const at::Tensor weights = at::randn({2, 7}, at::kDouble);
  auto loss = [&](const at::Tensor& maps, const at::Tensor& pixels) {
    return (SampleBilinear(maps, pixels) * weights).sum();
  };
  at::Tensor maps = maps0.clone().requires_grad_(true);
  at::Tensor pixels = pixels0.clone().requires_grad_(true);
  loss(maps, pixels).backward();
  const double h = 1e-6;
  double map_error = 0.0, pixel_error = 0.0;
  for (int64_t k = 0; k < maps0.numel(); ++k) {
    at::Tensor plus = maps0.clone(), minus = maps0.clone();
    plus.view({-1})[k] += h;
    minus.view({-1})[k] -= h;
    const double fd = (loss(plus, pixels0) - loss(minus, pixels0)).item<double>() / (2 * h);
    map_error = std::max(map_error, std::abs(fd - maps.grad().view({-1})[k].item<double>()));
  }
  for (int64_t k = 0; k < pixels0.numel(); ++k) {
    at::Tensor plus = pixels0.clone(), minus = pixels0.clone();
    plus.view({-1})[k] += h;
    minus.view({-1})[k] -= h;
    const double fd = (loss(maps0, plus) - loss(maps0, minus)).item<double>() / (2 * h);
    pixel_error = std::max(pixel_error, std::abs(fd - pixels.grad().view({-1})[k].item<double>()));
  }
  EXPECT_GT(maps.grad().abs().sum().item<double>(), 0.0);
  EXPECT_LT(map_error, 1e-7);
  EXPECT_LT(pixel_error, 1e-7);
}

// The transfer is differentiable in depth and extrinsics, through the Scaramuzza root too.
TEST(TransferAllPairs, GradientWithRespectToDepthAndExtrinsicsMatchesFiniteDifferences) {
  const ScaramuzzaCamera camera = MakeMiniC3vd();
  const at::Tensor extrinsics0 =
      Stack({CameraAt({0.0, 0.0, 0.0}), CameraAt({0.3, -0.2, 0.4}, Rot(8.0, {0.2, 1.0, 0.0}))});
  const at::Tensor depth0 =
      RayCastMaps(camera, extrinsics0, {Surface::kSphere, Eigen::Vector3d(0.0, 0.0, 6.0), 10.0});
  const at::Tensor weights =
      at::linspace(-1.0, 1.0, 2 * 108 * 135 * 3, at::kDouble).reshape({2, 108, 135, 3});
  ASSERT_OK_AND_ASSIGN(const CrossViewTransfer reference,
                       TransferAllPairs(depth0, extrinsics0, camera));
  const at::Tensor valid = reference.valid.unsqueeze(-1);
  // Outputs (u', v', d~) where the reference transfer is valid; finite differences are taken
  // entry-wise before weighting so unchanged entries cancel exactly.
  auto outputs = [&](const at::Tensor& depth, const at::Tensor& extrinsics) {
    const CrossViewTransfer t = TransferAllPairs(depth, extrinsics, camera).value();
    const at::Tensor out = at::cat({t.pixels, t.depth.unsqueeze(-1)}, -1);
    return at::where(valid, out, at::zeros_like(out));
  };
  at::Tensor depth = depth0.clone().requires_grad_(true);
  at::Tensor extrinsics = extrinsics0.clone().requires_grad_(true);
  (outputs(depth, extrinsics) * weights).sum().backward();
  ASSERT_TRUE(at::isfinite(depth.grad()).all().item<bool>());
  ASSERT_TRUE(at::isfinite(extrinsics.grad()).all().item<bool>());
  const double h = 1e-6;
  auto central = [&](const at::Tensor& plus, const at::Tensor& minus) {
    return ((plus - minus) * weights).sum().item<double>() / (2 * h);
  };
  for (const auto& [v, u] :
       std::vector<std::pair<int64_t, int64_t>>{{54, 67}, {20, 30}, {90, 110}}) {
    ASSERT_TRUE(reference.valid[0][v][u].item<bool>());
    at::Tensor plus = depth0.clone(), minus = depth0.clone();
    plus[0][v][u] += h;
    minus[0][v][u] -= h;
    const double fd = central(outputs(plus, extrinsics0), outputs(minus, extrinsics0));
    const double ad = depth.grad()[0][v][u].item<double>();
    EXPECT_NE(ad, 0.0);
    EXPECT_NEAR(ad, fd, 1e-6 * (1.0 + std::abs(fd))) << "depth (" << v << "," << u << ")";
  }
  for (int64_t k = 0; k < 24; k += 5) {
    at::Tensor plus = extrinsics0.clone(), minus = extrinsics0.clone();
    plus.view({-1})[k] += h;
    minus.view({-1})[k] -= h;
    const double fd = central(outputs(depth0, plus), outputs(depth0, minus));
    const double ad = extrinsics.grad().view({-1})[k].item<double>();
    EXPECT_NEAR(ad, fd, 1e-5 * (1.0 + std::abs(fd))) << "extrinsics entry " << k;
  }
}

// ---- Masks ------------------------------------------------------------------------------------

TEST(SpecularMask, FlagsBrightUnsaturatedPixelsOnly) {
  // white, pinkish highlight, grey, bright yellow (saturated), black.
  const std::vector<std::vector<double>> rgb = {
      {1.0, 1.0, 1.0}, {1.0, 0.92, 0.92}, {0.5, 0.5, 0.5}, {1.0, 1.0, 0.0}, {0.0, 0.0, 0.0}};
  at::Tensor images = at::zeros({1, 3, 1, 5}, at::kDouble);
  for (int64_t k = 0; k < 5; ++k) {
    for (int64_t c = 0; c < 3; ++c) images[0][c][0][k] = rgb[k][c];
  }
  EXPECT_TRUE(at::equal(SpecularMask(images)[0][0],
                        at::tensor(std::vector<int64_t>{1, 1, 0, 0, 0}).to(at::kBool)));
}

// Camera 1 is 1 unit right of camera 0, both facing a plane at depth 10: u' = u - f/10 = u - 4 px
// for pair (0,1), so columns u < 5 leave the 1-px border of view 1.
TEST(CrossViewMask, MasksOutOfViewOccludedAndSpecularPixels) {
  const PinholeCameras camera = MakePinhole(2);
  const at::Tensor extrinsics = Stack({CameraAt({0.0, 0.0, 0.0}), CameraAt({1.0, 0.0, 0.0})});
  const at::Tensor depth =
      RayCastMaps(camera, extrinsics, {Surface::kPlane, Eigen::Vector3d::UnitZ(), 10.0});
  ASSERT_OK_AND_ASSIGN(const CrossViewTransfer transfer,
                       TransferAllPairs(depth, extrinsics, camera));
  EXPECT_NEAR(transfer.pixels[0][30][20][0].item<double>(), 16.0, 1e-12);
  at::Tensor sampled = SampleBilinear(depth.index_select(0, transfer.pairs.dst), transfer.pixels);
  const at::Tensor images = at::full({2, 3, 40, 48}, 0.5, at::kDouble);

  const at::Tensor geometric = CrossViewMask(transfer, sampled, at::Tensor());
  EXPECT_TRUE(geometric[0][20][20].item<bool>());
  EXPECT_FALSE(geometric[0][20][2].item<bool>());   // u' = -2: out of view
  EXPECT_TRUE(geometric[0][20][6].item<bool>());    // u' = 2
  EXPECT_FALSE(geometric[0][20][4].item<bool>());   // u' = 0: inside the image, not the border
  EXPECT_FALSE(geometric[1][20][44].item<bool>());  // pair (1,0): u' = 48
  EXPECT_TRUE(CrossViewMask(transfer, sampled, images).equal(geometric));

  // Occlusion: view 1 sees a surface at 5 in front of the transferred point (d~ = 10).
  sampled[0][20][30] = 5.0;
  sampled[0][20][31] = 10.0 / 1.05;  // within the 1.1 ratio: not occluded
  sampled[0][20][32] = kNaN;         // no target depth
  sampled[0][20][33] = 0.0;
  // Specular: pixel (v=10, u=25) of view 0, and pixel (v=30, u=16) of view 1 = u' of (30, 20).
  at::Tensor shiny = images.clone();
  shiny[0].select(1, 10).select(1, 25).fill_(1.0);
  shiny[1].select(1, 30).select(1, 16).fill_(1.0);
  const at::Tensor mask = CrossViewMask(transfer, sampled, shiny);
  EXPECT_FALSE(mask[0][20][30].item<bool>());
  EXPECT_TRUE(mask[0][20][31].item<bool>());
  EXPECT_FALSE(mask[0][20][32].item<bool>());
  EXPECT_FALSE(mask[0][20][33].item<bool>());
  EXPECT_FALSE(mask[0][10][25].item<bool>());  // specular in i
  EXPECT_TRUE(mask[0][10][26].item<bool>());
  EXPECT_FALSE(mask[0][30][20].item<bool>());  // specular at round(u') in j
  EXPECT_TRUE(mask[0][30][21].item<bool>());
  EXPECT_FALSE(mask[1][30][16].item<bool>());  // the same pixel as a source of pair (1,0)
  // Nothing else changed.
  const int64_t changed = (mask != geometric).sum().item<int64_t>();
  EXPECT_EQ(changed, 7);
}

}  // namespace
}  // namespace colon3r::geometry

namespace colon3r::geometry {
namespace {

// On the GPU machine: the same transfer on CUDA tensors equals the CPU result (float64).
TEST(TransferAllPairsCuda, MatchesTheCpuResultOnTheGpu) {
  if (!at::hasCUDA()) GTEST_SKIP() << "no CUDA device in this build / machine";
  const at::Tensor extrinsics =
      Stack({CameraAt({0.0, 0.0, 0.0}), CameraAt({0.5, 0.1, 0.3}, Rot(6.0, {0.0, 1.0, 0.2})),
             CameraAt({-0.4, -0.3, 0.2}, Rot(-5.0, {1.0, 0.3, 0.0}))});
  const SurfaceSpec plane{Surface::kPlane, Eigen::Vector3d(0.2, -0.1, 1.0).normalized(), 8.0};
  const PinholeCameras cpu_camera = MakePinhole(3);
  const at::Tensor depth = RayCastMaps(cpu_camera, extrinsics, plane);
  ASSERT_OK_AND_ASSIGN(const CrossViewTransfer cpu, TransferAllPairs(depth, extrinsics, cpu_camera));
  ASSERT_OK_AND_ASSIGN(const PinholeCameras gpu_camera,
                       PinholeCameras::Create(cpu_camera.intrinsics().to(at::kCUDA), 48, 40));
  ASSERT_OK_AND_ASSIGN(const CrossViewTransfer gpu,
                       TransferAllPairs(depth.to(at::kCUDA), extrinsics.to(at::kCUDA), gpu_camera));
  EXPECT_TRUE(gpu.depth.is_cuda());
  EXPECT_TRUE(at::equal(gpu.valid.cpu(), cpu.valid));
  EXPECT_LT(MaxAbsWhere(gpu.depth.cpu() - cpu.depth, cpu.valid), 1e-12);
  EXPECT_LT(MaxAbsWhere((gpu.pixels.cpu() - cpu.pixels).abs().amax(-1), cpu.valid), 1e-9);
  const at::Tensor sampled_gpu =
      SampleBilinear(depth.to(at::kCUDA).index_select(0, gpu.pairs.dst), gpu.pixels);
  const at::Tensor sampled_cpu = SampleBilinear(depth.index_select(0, cpu.pairs.dst), cpu.pixels);
  EXPECT_LT(MaxAbsWhere(sampled_gpu.cpu() - sampled_cpu, cpu.valid), 1e-9);
}

}  // namespace
}  // namespace colon3r::geometry
