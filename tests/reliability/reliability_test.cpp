#include "colon3r/reliability/reliability.hpp"

#include <Eigen/Geometry>

#include <cmath>
#include <cstdlib>
#include <limits>
#include <memory>
#include <string>
#include <tuple>
#include <vector>

#include "colon3r/geometry/depth.hpp"
#include "colon3r/geometry/se3.hpp"
#include "colon3r/tensor/torch_compat.hpp"
#include "colon3r/testing/status_matchers.hpp"

namespace colon3r::reliability {
namespace {

using ::colon3r::testing::StatusIs;
using ::testing::AllOf;
using ::testing::HasSubstr;

constexpr int64_t kWidth = 48;
constexpr int64_t kHeight = 40;
constexpr double kFocal = 40.0;
constexpr double kCx = (kWidth - 1) / 2.0;
constexpr double kCy = (kHeight - 1) / 2.0;
constexpr double kPi = 3.14159265358979323846;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// ---- Constructed windows with exact geometry -------------------------------------------------

at::Tensor Intrinsics(int64_t frames) {
  return at::tensor({kFocal, 0.0, kCx, 0.0, kFocal, kCy, 0.0, 0.0, 1.0}, at::kDouble)
      .reshape({1, 3, 3})
      .repeat({frames, 1, 1});
}

geometry::PinholeCameras MakePinhole(int64_t frames, int64_t width = kWidth) {
  return geometry::PinholeCameras::Create(Intrinsics(frames), width, kHeight).value();
}

std::shared_ptr<const geometry::CameraModel> Camera(int64_t frames) {
  return std::make_shared<geometry::PinholeCameras>(MakePinhole(frames));
}

Eigen::Matrix3d Rot(double degrees, const Eigen::Vector3d& axis) {
  return Eigen::AngleAxisd(degrees * kPi / 180.0, axis.normalized()).toRotationMatrix();
}

// World-to-camera pose of a camera at `centre` whose world-to-camera rotation is `r`.
geometry::SE3 CameraAt(const Eigen::Vector3d& centre,
                       const Eigen::Matrix3d& r = Eigen::Matrix3d::Identity()) {
  geometry::SE3 pose;
  pose.R = r;
  pose.t = -(r * centre);
  return pose;
}

at::Tensor Stack(const std::vector<geometry::SE3>& poses) {
  std::vector<at::Tensor> rows;
  for (const geometry::SE3& pose : poses) rows.push_back(geometry::SE3ToTensor(pose));
  return at::stack(rows);
}

// Exact camera-axis depth [S,H,W] of the world plane n . X = c, by ray casting every pixel.
at::Tensor PlaneDepth(const at::Tensor& extrinsics, const Eigen::Vector3d& n, double c) {
  const int64_t s = extrinsics.size(0);
  const at::Tensor grid = geometry::PixelGrid(kHeight, kWidth, at::kDouble);
  const at::Tensor q =
      at::stack({(grid.select(-1, 0) - kCx) / kFocal, (grid.select(-1, 1) - kCy) / kFocal,
                 at::ones({kHeight, kWidth}, at::kDouble)},
                -1)
          .reshape({1, kHeight * kWidth, 3});  // rays with z = 1
  const at::Tensor r = extrinsics.narrow(-1, 0, 3);
  const at::Tensor centre =
      -at::matmul(r.transpose(1, 2), extrinsics.narrow(-1, 3, 1)).squeeze(-1);  // [S,3]
  const at::Tensor dir = at::matmul(q, r);                                      // R^T q, [S,HW,3]
  const at::Tensor normal = at::tensor({n.x(), n.y(), n.z()}, at::kDouble);
  const at::Tensor depth = (c - at::matmul(centre, normal).unsqueeze(1)) / at::matmul(dir, normal);
  return depth.reshape({s, kHeight, kWidth});
}

// Grey images [S,3,H,W] of a texture painted on the world surface, so that every view agrees.
at::Tensor TexturedImages(const at::Tensor& depth, const at::Tensor& extrinsics) {
  const auto camera = Camera(depth.size(0));
  const at::Tensor world = geometry::DepthToWorldPoints(depth, extrinsics, *camera);
  const at::Tensor x = world.select(-1, 0), y = world.select(-1, 1);
  const at::Tensor g = 0.45 + 0.25 * at::sin(1.7 * x + 0.3) * at::cos(1.3 * y - 0.2);
  return g.unsqueeze(1).repeat({1, 3, 1, 1});
}

struct Window {
  at::Tensor images, depth, extrinsics;
  WindowGeometry Geometry() const {
    WindowGeometry g;
    g.depth = depth;
    g.extrinsics = extrinsics;
    g.intrinsics = Intrinsics(depth.size(0));
    return g;
  }
};

// The fronto-parallel plane z = 10 seen by cameras at `centres` without rotation (every depth map
// is exactly 10 - z_centre), textured.
Window FrontalPlane(const std::vector<Eigen::Vector3d>& centres) {
  std::vector<geometry::SE3> poses;
  for (const auto& c : centres) poses.push_back(CameraAt(c));
  Window w;
  w.extrinsics = Stack(poses);
  w.depth = PlaneDepth(w.extrinsics, Eigen::Vector3d::UnitZ(), 10.0);
  w.images = TexturedImages(w.depth, w.extrinsics);
  return w;
}

// A tilted plane seen by rotating, translating cameras; noise-free.
Window TiltedPlane(int64_t frames) {
  std::vector<geometry::SE3> poses;
  for (int64_t i = 0; i < frames; ++i) {
    const double k = static_cast<double>(i);
    poses.push_back(CameraAt(Eigen::Vector3d(0.15 * k, -0.05 * k, 0.1 * k),
                             Rot(1.5 * k, Eigen::Vector3d(0.2, 1.0, 0.1))));
  }
  Window w;
  w.extrinsics = Stack(poses);
  w.depth = PlaneDepth(w.extrinsics, Eigen::Vector3d(0.3, -0.2, 1.0).normalized(), 9.0);
  w.images = TexturedImages(w.depth, w.extrinsics);
  return w;
}

// Index of the directed pair (i, j) in geometry::AllDirectedPairs order.
int64_t PairOf(int64_t frames, int64_t i, int64_t j) {
  return i * (frames - 1) + (j < i ? j : j - 1);
}

bool MaskAt(const TeacherReliability& r, int64_t pair, int64_t v, int64_t u) {
  return r.mask[pair][v][u].item<bool>();
}

double At(const at::Tensor& t, int64_t pair, int64_t v, int64_t u) {
  return t[pair][v][u].item<double>();
}

TeacherReliability Teacher(const Window& w, const ReliabilityOptions& options = {}) {
  auto result = ComputeTeacherReliability(w.images, w.Geometry(), options);
  EXPECT_OK(result);
  return std::move(result).value();
}

// ---- Mask m ----------------------------------------------------------------------------------

// Background plane z = 10 and an occluding strip (world x in [-0.5, 0.5], any y) at z = 5;
// camera 0 at the origin, camera 1 at x = 1. In frame 0 the strip covers columns 20..27; the
// background seen in frame 0 at columns 16..19 (world x in [-1.875, -1.125]) lies behind the strip
// seen from camera 1, where it lands on columns 12..15 of the strip (depth 5).
Window OccluderScene() {
  Window w;
  const std::vector<double> centres = {0.0, 1.0};
  w.extrinsics = Stack({CameraAt({0, 0, 0}), CameraAt({1, 0, 0})});
  std::vector<at::Tensor> maps;
  for (double cx : centres) {
    const at::Tensor u = at::arange(kWidth, at::kDouble);
    const at::Tensor x_strip = cx + 5.0 * (u - kCx) / kFocal;
    const at::Tensor row = at::where((x_strip >= -0.5) & (x_strip <= 0.5), at::full_like(u, 5.0),
                                     at::full_like(u, 10.0));
    maps.push_back(row.unsqueeze(0).repeat({kHeight, 1}));
  }
  w.depth = at::stack(maps);
  w.images = TexturedImages(w.depth, w.extrinsics);
  return w;
}

TEST(TeacherReliability, PointBehindTheSurfaceSeenInJIsOccluded) {
  const Window w = OccluderScene();
  const TeacherReliability r = Teacher(w);
  const int64_t pair = PairOf(2, 0, 1);
  for (int64_t v = 5; v < kHeight - 5; ++v) {
    for (int64_t u = 16; u <= 19; ++u) {
      EXPECT_FALSE(MaskAt(r, pair, v, u)) << "occluded pixel u=" << u << " v=" << v;
      EXPECT_GT(At(r.transferred_depth, pair, v, u), 1.1 * At(r.target_depth, pair, v, u));
      EXPECT_EQ(At(r.w_pix, pair, v, u), 0.0);
    }
    // Visible background left of it and the strip itself transfer validly.
    for (int64_t u : {8, 12, 15, 20, 24, 27, 30}) {
      EXPECT_TRUE(MaskAt(r, pair, v, u)) << "visible pixel u=" << u << " v=" << v;
    }
  }
}

// Cameras at x = 0, 0.5, 1 over the plane z = 10: pairs shift by exactly 2 px per 0.5 cm.
Window IntegerShiftScene() { return FrontalPlane({{0, 0, 0}, {0.5, 0, 0}, {1.0, 0, 0}}); }

TEST(TeacherReliability, SpecularPixelIsMaskedOutAsSourceAndAsTarget) {
  Window w = IntegerShiftScene();
  const int64_t s = 3, u0 = 20, v0 = 20;
  const TeacherReliability clean = Teacher(w);
  w.images.select(0, 0).select(1, v0).select(1, u0).fill_(1.0);  // white pixel in frame 0
  const TeacherReliability r = Teacher(w);

  // Frame 0 as the source i.
  for (int64_t j : {1, 2}) {
    const int64_t pair = PairOf(s, 0, j);
    EXPECT_TRUE(MaskAt(clean, pair, v0, u0));
    EXPECT_FALSE(MaskAt(r, pair, v0, u0)) << "pair (0," << j << ")";
    EXPECT_TRUE(MaskAt(r, pair, v0, u0 + 1));
  }
  // Frame 0 as the target j: the pixels of i that land on (u0, v0).
  for (int64_t i : {1, 2}) {
    const int64_t pair = PairOf(s, i, 0);
    const at::Tensor uv = r.pixels[pair].round();
    const at::Tensor hits = (uv.select(-1, 0) == u0) & (uv.select(-1, 1) == v0);
    ASSERT_EQ(hits.sum().item<int64_t>(), 1) << "pair (" << i << ",0)";
    EXPECT_TRUE(clean.mask[pair].masked_select(hits).all().item<bool>());
    EXPECT_FALSE(r.mask[pair].masked_select(hits).any().item<bool>()) << "pair (" << i << ",0)";
    const at::Tensor next = (uv.select(-1, 0) == u0 + 1) & (uv.select(-1, 1) == v0);
    EXPECT_TRUE(r.mask[pair].masked_select(next).all().item<bool>());
  }
}

TEST(TeacherReliability, ProjectionOutOfViewIsMaskedOut) {
  const TeacherReliability r = Teacher(IntegerShiftScene());
  const int64_t s = 3;
  // (0,1): u' = u - 2; the 1-px border admits u' >= 1 (u = 3 lands on the border itself and
  // is left out: rounding decides it).
  const int64_t forward = PairOf(s, 0, 1);
  // (1,0): u' = u + 2; admits u' <= W - 2.
  const int64_t backward = PairOf(s, 1, 0);
  for (int64_t v = 2; v < kHeight - 2; ++v) {
    for (int64_t u = 0; u <= 2; ++u) EXPECT_FALSE(MaskAt(r, forward, v, u)) << u << "," << v;
    EXPECT_TRUE(MaskAt(r, forward, v, 4)) << v;
    for (int64_t u = kWidth - 3; u < kWidth; ++u) {
      EXPECT_FALSE(MaskAt(r, backward, v, u)) << u << "," << v;
    }
    EXPECT_TRUE(MaskAt(r, backward, v, kWidth - 5)) << v;
  }
  // Row 0 maps to row 0, inside the 1-px border.
  EXPECT_FALSE(MaskAt(r, forward, 0, 10));
  EXPECT_NEAR(At(r.pixels.select(-1, 0), forward, 10, 10), 8.0, 1e-9);
}

TEST(TeacherReliability, NonFiniteAndNonPositiveTeacherDepthIsMaskedOut) {
  Window w = IntegerShiftScene();
  w.depth[0][10][10] = kNaN;
  w.depth[0][10][11] = -1.0;
  w.depth[0][10][12] = 0.0;
  const TeacherReliability r = Teacher(w);
  for (int64_t u : {10, 11, 12}) EXPECT_FALSE(MaskAt(r, PairOf(3, 0, 1), 10, u)) << u;
  EXPECT_TRUE(MaskAt(r, PairOf(3, 0, 1), 10, 14));
  EXPECT_FALSE(r.teacher_valid);
  EXPECT_THAT(r.teacher_invalid_reason, HasSubstr("teacher depth has 3 of"));
}

// ---- Pixel terms -----------------------------------------------------------------------------

TEST(TeacherReliability, ExactConsistentGeometryGivesUnitDepthCycleAndGeoTerms) {
  const Window w = FrontalPlane({{0, 0, 0}, {0.1, 0.05, 0}, {0.2, -0.1, 0.3}, {-0.15, 0.1, -0.2}});
  const TeacherReliability r = Teacher(w);
  const at::Tensor m = r.mask;
  ASSERT_GT(m.to(at::kDouble).mean().item<double>(), 0.7);
  EXPECT_GT(r.eta_dep.masked_select(m).min().item<double>(), 1.0 - 1e-9);
  EXPECT_GT(r.eta_cyc.masked_select(m).min().item<double>(), 1.0 - 1e-9);
  EXPECT_LT(r.cycle_error.masked_select(m).max().item<double>(), 1e-9);
  EXPECT_TRUE(at::allclose(r.rho_geo, at::ones_like(r.rho_geo), 0, 1e-12)) << r.rho_geo;
  EXPECT_TRUE(r.h_pair.all().item<bool>());
}

TEST(TeacherReliability, DepthDisagreementLowersEtaDepAndRhoGeo) {
  Window w = IntegerShiftScene();
  w.depth[1].mul_(1.02);  // frame 1 sees the plane at 10.2 instead of 10
  TeacherReliability r = Teacher(w);
  const int64_t pair = PairOf(3, 0, 1);
  // d~ = 10 (from frame 0), D_1(u') = 10.2: eta_dep = exp(-0.2 / (0.05 * 10)).
  EXPECT_NEAR(At(r.eta_dep, pair, 20, 20), std::exp(-0.4), 1e-9);
  EXPECT_DOUBLE_EQ(r.rho_geo[pair].item<double>(), 1.0);  // 2% < 10%, cycle < 2 px

  w.depth[1].mul_(1.2 / 1.02);  // 20% off: every transfer fails the 10% test
  r = Teacher(w);
  EXPECT_DOUBLE_EQ(r.rho_geo[pair].item<double>(), 0.0);
  EXPECT_DOUBLE_EQ(r.rho_geo[PairOf(3, 0, 2)].item<double>(), 1.0);
}

TEST(TeacherReliability, RhoGeoRequiresForwardBackwardAgreement) {
  // Wide baseline (7 cm, 28 px at depth 10) and frame 1 seeing the plane k times deeper: the
  // relative depth error k - 1 stays below 10%, but the back-projection misses u by
  // e = 28 - 280 / (10 k) px: 2.3 px for k = 1.09 (fails the 2 px test), 1.3 px for k = 1.05.
  for (const double k : {1.09, 1.05}) {
    Window w = FrontalPlane({{0, 0, 0}, {7.0, 0, 0}});
    w.depth[1].mul_(k);
    const TeacherReliability r = Teacher(w);
    const int64_t pair = PairOf(2, 0, 1);
    ASSERT_TRUE(r.h_pair[pair].item<bool>());
    const double e = 28.0 - 280.0 / (10.0 * k);
    EXPECT_NEAR(At(r.cycle_error, pair, 20, 35), e, 1e-9) << k;
    EXPECT_DOUBLE_EQ(r.rho_geo[pair].item<double>(), e < 2.0 ? 1.0 : 0.0) << k;
  }
}

TEST(TeacherReliability, CycleErrorMeasuresTheBackProjection) {
  // Frame 1's depth scaled by 1.5 moves the back-projection of u' from j to i by a known amount:
  // frame 1 at x = 0.5 sees X = 0.5 + 15 (u1 - cx)/f at depth 15; frame 0 then sees it at
  // u'' = cx + f X / 15, so e = |u'' - u| with u1 = u - 2.
  Window w = IntegerShiftScene();
  w.depth[1].mul_(1.5);
  const TeacherReliability r = Teacher(w);
  const int64_t pair = PairOf(3, 0, 1);
  for (int64_t u : {10, 20, 30}) {
    const double u1 = static_cast<double>(u) - 2.0;
    const double x = 0.5 + 15.0 * (u1 - kCx) / kFocal;
    const double expected = std::abs(kCx + kFocal * x / 15.0 - static_cast<double>(u));
    EXPECT_NEAR(At(r.cycle_error, pair, 20, u), expected, 1e-9) << u;
    EXPECT_NEAR(At(r.eta_cyc, pair, 20, u), std::exp(-expected * expected / 2.0), 1e-9) << u;
  }
}

TEST(TeacherReliability, ConstantGreyGivesUnitAppearance) {
  Window w = TiltedPlane(4);
  w.images = at::full_like(w.images, 0.5);
  TeacherReliability r = Teacher(w);
  ASSERT_TRUE(r.mask.any().item<bool>());
  EXPECT_GT(r.eta_app.masked_select(r.mask).min().item<double>(), 1.0 - 1e-12);

  // Frame 1 darker by 0.3: eta_app = exp(-0.3 / 0.1) on every valid pixel of (0,1).
  w.images[1].fill_(0.2);
  r = Teacher(w);
  const int64_t pair = PairOf(4, 0, 1);
  const at::Tensor values = r.eta_app[pair].masked_select(r.mask[pair]);
  ASSERT_GT(values.numel(), 0);
  EXPECT_NEAR(values.min().item<double>(), std::exp(-3.0), 1e-9);
  EXPECT_NEAR(values.max().item<double>(), std::exp(-3.0), 1e-9);
}

TEST(TeacherReliability, EtaVisIsTheCosineBetweenNormalAndRayToCameraJ) {
  // Plane z = 10 (normal towards the cameras: -z); camera j at (0.5, 0, 0). At pixel u of frame 0
  // the point is X = (10 (u - cx)/f, 10 (v - cy)/f, 10), cos = 10 / |c_j - X|.
  const TeacherReliability r = Teacher(IntegerShiftScene());
  const int64_t pair = PairOf(3, 0, 1);
  for (int64_t u : {5, 23, 40}) {
    for (int64_t v : {3, 20, 36}) {
      const double x = 10.0 * (static_cast<double>(u) - kCx) / kFocal;
      const double y = 10.0 * (static_cast<double>(v) - kCy) / kFocal;
      const double expected = 10.0 / std::sqrt((0.5 - x) * (0.5 - x) + y * y + 100.0);
      EXPECT_NEAR(At(r.eta_vis, pair, v, u), expected, 1e-9) << u << "," << v;
    }
  }
}

TEST(TeacherReliability, EtaVisIsZeroForASurfaceSeenFromBehind) {
  // A camera facing the plane from the other side (rotated 180 degrees about y, at z = 20).
  Window w;
  w.extrinsics = Stack({CameraAt({0, 0, 0}), CameraAt({0, 0, 20}, Rot(180, {0, 1, 0}))});
  w.depth = PlaneDepth(w.extrinsics, Eigen::Vector3d::UnitZ(), 10.0);
  w.images = TexturedImages(w.depth, w.extrinsics);
  const TeacherReliability r = Teacher(w);
  const int64_t pair = PairOf(2, 0, 1);
  ASSERT_TRUE(r.mask[pair].any().item<bool>());
  EXPECT_EQ(r.eta_vis[pair].max().item<double>(), 0.0);
  EXPECT_EQ(r.w_pix[pair].max().item<double>(), 0.0);
}

TEST(TeacherReliability, EtaConfNormalisesByTheFrameMedian) {
  const Window w = IntegerShiftScene();
  WindowGeometry g = w.Geometry();
  g.depth_conf = at::full_like(w.depth, 2.0);
  g.depth_conf.select(0, 0).narrow(0, 10, 4).narrow(1, 10, 4).fill_(6.0);
  auto result = ComputeTeacherReliability(w.images, g, {});
  ASSERT_OK(result);
  const int64_t pair = PairOf(3, 0, 1);
  EXPECT_NEAR(At(result->eta_conf, pair, 20, 20), 2.0 / 4.0, 1e-12);
  EXPECT_NEAR(At(result->eta_conf, pair, 11, 11), 6.0 / 8.0, 1e-12);
  // Without confidences eta_conf = 1 on the mask.
  const TeacherReliability plain = Teacher(w);
  EXPECT_EQ(plain.eta_conf.masked_select(plain.mask).min().item<double>(), 1.0);
}

TEST(TeacherReliability, PixelWeightIsTheGeometricMeanOfTheFiveTerms) {
  const Window w = TiltedPlane(4);
  WindowGeometry g = w.Geometry();
  g.depth_conf = 1.0 + at::arange(w.depth.numel(), at::kDouble).reshape(w.depth.sizes()).fmod(7.0);
  auto r = ComputeTeacherReliability(w.images, g, {});
  ASSERT_OK(r);
  const at::Tensor expected =
      r->mask.to(at::kDouble) *
      (r->eta_conf * r->eta_dep * r->eta_cyc * r->eta_vis * r->eta_app).pow(0.2);
  EXPECT_TRUE(at::allclose(r->w_pix, expected, 1e-12, 1e-12));
  EXPECT_GT(r->w_pix.max().item<double>(), 0.5);
}

// ---- Pair terms ------------------------------------------------------------------------------

TEST(TeacherReliability, LargeMotionPairScoresLowerThanSmallMotionPair) {
  const Window w = FrontalPlane({{0, 0, 0}, {0.1, 0, 0}, {2.0, 0, 0}});
  const TeacherReliability r = Teacher(w);
  const int64_t small = PairOf(3, 0, 1), large = PairOf(3, 0, 2);
  ASSERT_TRUE(r.h_pair[small].item<bool>());
  ASSERT_TRUE(r.h_pair[large].item<bool>());
  EXPECT_DOUBLE_EQ(r.rho_sup[large].item<double>(), 1.0);  // still > 50% overlap
  EXPECT_LT(r.rho_mot[large].item<double>(), r.rho_mot[small].item<double>());
  EXPECT_LT(r.w_pair[large].item<double>(), r.w_pair[small].item<double>());
  // rho_mot = exp(-(t / med depth) / 0.3), med depth 10.
  EXPECT_NEAR(r.rho_mot[small].item<double>(), std::exp(-(0.1 / 10.0) / 0.3), 1e-9);
  EXPECT_NEAR(r.rho_mot[large].item<double>(), std::exp(-(2.0 / 10.0) / 0.3), 1e-9);
  // w_pair = beta + (1 - beta) (rho_sup rho_mot rho_geo)^(1/3).
  const double expected =
      0.1 + 0.9 * std::cbrt(r.rho_sup[large].item<double>() * r.rho_mot[large].item<double>() *
                            r.rho_geo[large].item<double>());
  EXPECT_NEAR(r.w_pair[large].item<double>(), expected, 1e-12);
}

TEST(TeacherReliability, RotationEntersRhoMotInDegrees) {
  Window w;
  w.extrinsics = Stack({CameraAt({0, 0, 0}), CameraAt({0, 0, 0}, Rot(10.0, {0, 1, 0}))});
  w.depth = PlaneDepth(w.extrinsics, Eigen::Vector3d::UnitZ(), 10.0);
  w.images = TexturedImages(w.depth, w.extrinsics);
  const TeacherReliability r = Teacher(w);
  const int64_t pair = PairOf(2, 0, 1);
  EXPECT_NEAR(r.rotation_deg[pair].item<double>(), 10.0, 1e-9);
  EXPECT_NEAR(r.translation[pair].item<double>(), 0.0, 1e-12);
  EXPECT_NEAR(r.rho_mot[pair].item<double>(), std::exp(-10.0 / 15.0), 1e-9);
}

TEST(TeacherReliability, PairWithoutOverlapHasZeroWeight) {
  const Window w = FrontalPlane({{0, 0, 0}, {0.1, 0, 0}, {30.0, 0, 0}});
  const TeacherReliability r = Teacher(w);
  EXPECT_TRUE(r.h_pair[PairOf(3, 0, 1)].item<bool>());
  EXPECT_FALSE(r.h_pair[PairOf(3, 0, 2)].item<bool>());
  EXPECT_EQ(r.coverage[PairOf(3, 0, 2)].item<double>(), 0.0);
  EXPECT_EQ(r.w_pair[PairOf(3, 0, 2)].item<double>(), 0.0);
  EXPECT_EQ(r.w_pair[PairOf(3, 2, 1)].item<double>(), 0.0);
}

// ---- Sequence gate and final weights ---------------------------------------------------------

// CombineWithStudent, and its device half's w_seq and weights checked against it (the training
// step uses them without reading the device).
Reliability Combine(const Window& w, const at::Tensor& student) {
  auto teacher = ComputeTeacherReliability(w.images, w.Geometry(), {});
  EXPECT_OK(teacher);
  auto result = CombineWithStudent(*teacher, student, {});
  EXPECT_OK(result);
  auto device = CombineOnDevice(*teacher, student, {});
  EXPECT_OK(device);
  if (device.ok() && result.ok()) {
    EXPECT_EQ(device->w_seq.item<double>(), result->w_seq ? 1.0 : 0.0) << result->reason;
    EXPECT_TRUE(at::equal(device->weights, result->weights));
    EXPECT_EQ(device->stats.numel(), 5 + 3 * teacher->frames);
  }
  return std::move(result).value();
}

TEST(CombineWithStudent, FinishRefusesStatisticsOfAnotherWindow) {
  const Window w = TiltedPlane(4);
  auto teacher = ComputeTeacherReliability(w.images, w.Geometry(), {});
  ASSERT_OK(teacher);
  auto device = CombineOnDevice(*teacher, w.depth, {});
  ASSERT_OK(device);
  EXPECT_THAT(FinishCombination(*teacher, *device, std::vector<double>(5 + 3 * 3, 1.0), {}),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("expected 5 + 3 x 4")));
}

TEST(CombineWithStudent, ConsistentWindowIsAccepted) {
  const Window w = TiltedPlane(4);
  const Reliability r = Combine(w, w.depth * 1.2);
  EXPECT_TRUE(r.c_img);
  EXPECT_TRUE(r.c_geo);
  EXPECT_NEAR(r.rho_n, 1.2, 1e-9);
  EXPECT_TRUE(r.w_seq) << r.reason;
  EXPECT_EQ(r.reason, "");
  EXPECT_GT(r.mean_weight, 0.3);
}

TEST(CombineWithStudent, WindowOfBlankFramesIsRejected) {
  Window w = TiltedPlane(4);
  w.images.zero_();
  const Reliability r = Combine(w, w.depth);
  EXPECT_FALSE(r.c_img);
  EXPECT_FALSE(r.w_seq);
  EXPECT_THAT(r.reason, AllOf(HasSubstr("blank or blurred frame 0 (0% of pixels with luminance "
                                        "in [0.05, 0.95] < 40%, Laplacian variance 0"),
                              HasSubstr("frame 3")));
  EXPECT_EQ(r.mean_weight, 0.0);
  EXPECT_EQ(r.weights.abs().max().item<double>(), 0.0);
}

TEST(CombineWithStudent, BlurredFrameIsRejected) {
  Window w = TiltedPlane(4);
  w.images[2].fill_(0.5);  // well exposed, but no structure at all
  const Reliability r = Combine(w, w.depth);
  EXPECT_FALSE(r.w_seq);
  EXPECT_THAT(r.reason, AllOf(HasSubstr("blank or blurred frame 2 (Laplacian variance "),
                              HasSubstr(" <= 0.0001)")));
  EXPECT_THAT(r.reason, ::testing::Not(HasSubstr("frame 1")));
}

TEST(CombineWithStudent, StudentWithScaleRatioThreeIsRejected) {
  const Window w = TiltedPlane(4);
  const Reliability r = Combine(w, w.depth * 3.0);
  EXPECT_NEAR(r.rho_n, 3.0, 1e-9);
  EXPECT_TRUE(r.c_img);
  EXPECT_TRUE(r.c_geo);
  EXPECT_FALSE(r.w_seq);
  EXPECT_THAT(r.reason, HasSubstr("scale ratio 3 outside [0.5, 2]"));
  EXPECT_EQ(r.mean_weight, 0.0);
  const Reliability small = Combine(w, w.depth * 0.4);
  EXPECT_FALSE(small.w_seq);
  EXPECT_THAT(small.reason, HasSubstr("scale ratio 0.4 outside"));
}

TEST(CombineWithStudent, NonFiniteStudentFailsCGeo) {
  const Window w = TiltedPlane(4);
  at::Tensor student = w.depth.clone();
  student[1][5][5] = kNaN;
  const Reliability r = Combine(w, student);
  EXPECT_FALSE(r.c_geo);
  EXPECT_FALSE(r.w_seq);
  EXPECT_THAT(r.reason, HasSubstr("student depth has 1 of"));
}

TEST(CombineWithStudent, TooFewOverlappingPairsFailCGeo) {
  // Two groups of frames 30 cm apart: only pairs within a group overlap (4 of 12).
  const Window w = FrontalPlane({{0, 0, 0}, {0.1, 0, 0}, {30, 0, 0}, {30.1, 0, 0}});
  const Reliability r = Combine(w, w.depth);
  EXPECT_NEAR(r.pair_pass_fraction, 4.0 / 12.0, 1e-12);
  EXPECT_FALSE(r.c_geo);
  EXPECT_FALSE(r.w_seq);
  EXPECT_THAT(r.reason, HasSubstr("only 4 of 12 pairs pass h_pair"));
}

TEST(CombineWithStudent, WeightsAreTheProductOfTheThreeLevelsAndMeanWeightIsTheirMean) {
  const Window w = TiltedPlane(4);
  const Reliability r = Combine(w, w.depth);
  ASSERT_TRUE(r.w_seq) << r.reason;
  const at::Tensor expected = r.teacher.w_pair.view({-1, 1, 1}) * r.teacher.w_pix;
  EXPECT_TRUE(at::allclose(r.weights, expected, 1e-12, 0));
  const double pairs_x_pixels = 12.0 * kHeight * kWidth;
  EXPECT_NEAR(r.mean_weight, expected.sum().item<double>() / pairs_x_pixels, 1e-12);
  EXPECT_EQ(r.weights.masked_select(~r.teacher.mask).abs().max().item<double>(), 0.0);
}

// ---- Range, gradients, dtypes, devices, errors -----------------------------------------------

// A messy window: tilted plane with a sinusoidal bump in the teacher depth, a NaN, confidences,
// and specular highlights.
struct MessyWindow {
  Window window;
  at::Tensor conf;
};

MessyWindow Messy() {
  MessyWindow m;
  m.window = TiltedPlane(5);
  const at::Tensor index =
      at::arange(m.window.depth.numel(), at::kDouble).reshape(m.window.depth.sizes());
  m.window.depth = m.window.depth * (1.0 + 0.08 * at::sin(0.37 * index));
  m.window.depth[2][7][9] = kNaN;
  m.window.images.select(0, 1).narrow(1, 12, 3).narrow(2, 30, 3).fill_(0.98);
  m.conf = 1.0 + 4.0 * (0.5 + 0.5 * at::cos(0.11 * index));
  return m;
}

void ExpectUnitInterval(const std::string& name, const at::Tensor& t) {
  ASSERT_TRUE(t.defined()) << name;
  const at::Tensor d = t.to(at::kDouble);
  EXPECT_TRUE(at::isfinite(d).all().item<bool>()) << name;
  EXPECT_GE(d.min().item<double>(), 0.0) << name;
  EXPECT_LE(d.max().item<double>(), 1.0) << name;
}

TEST(Reliability, EveryTermLiesInTheUnitInterval) {
  const MessyWindow m = Messy();
  WindowGeometry g = m.window.Geometry();
  g.depth_conf = m.conf;
  auto teacher = ComputeTeacherReliability(m.window.images, g, {});
  ASSERT_OK(teacher);
  auto r = CombineWithStudent(*teacher, m.window.depth.nan_to_num(1.0) * 1.1, {});
  ASSERT_OK(r);
  for (const auto& [name, term] : r->NamedTerms()) {
    ExpectUnitInterval(name, term);
    EXPECT_EQ(term.sizes().vec(), (std::vector<int64_t>{20, kHeight, kWidth})) << name;
  }
  for (const auto& [name, term] :
       std::vector<std::pair<std::string, at::Tensor>>{{"coverage", teacher->coverage},
                                                       {"rho_sup", teacher->rho_sup},
                                                       {"rho_mot", teacher->rho_mot},
                                                       {"rho_geo", teacher->rho_geo},
                                                       {"w_pair", teacher->w_pair},
                                                       {"exposed", teacher->exposed_fraction}}) {
    ExpectUnitInterval(name, term);
  }
  // The messy window is neither trivially accepted nor all zeros.
  EXPECT_GT(teacher->w_pix.max().item<double>(), 0.3);
  EXPECT_LT(teacher->eta_dep.masked_select(teacher->mask).min().item<double>(), 0.9);
  EXPECT_LT(teacher->rho_geo.min().item<double>(), 1.0);
  EXPECT_FALSE(teacher->teacher_valid);  // the NaN
  EXPECT_FALSE(r->w_seq);
  EXPECT_THAT(r->reason, HasSubstr("teacher depth has 1 of"));
}

TEST(Reliability, NoGradientFlowsEvenWhenInputsRequireGrad) {
  const MessyWindow m = Messy();
  WindowGeometry g = m.window.Geometry();
  g.depth = m.window.depth.nan_to_num(5.0).clone().set_requires_grad(true);
  g.extrinsics = m.window.extrinsics.clone().set_requires_grad(true);
  g.intrinsics = g.intrinsics.clone().set_requires_grad(true);
  g.depth_conf = m.conf.clone().set_requires_grad(true);
  const at::Tensor images = m.window.images.clone().set_requires_grad(true);
  const at::Tensor student = (g.depth.detach() * 1.0).set_requires_grad(true);
  auto teacher = ComputeTeacherReliability(images, g, {});
  ASSERT_OK(teacher);
  auto r = CombineWithStudent(*teacher, student * 1.0, {});
  ASSERT_OK(r);
  std::vector<std::pair<std::string, at::Tensor>> outputs = r->NamedTerms();
  for (const auto& [name, t] : std::vector<std::pair<std::string, at::Tensor>>{
           {"pixels", teacher->pixels},
           {"transferred_depth", teacher->transferred_depth},
           {"target_depth", teacher->target_depth},
           {"cycle_error", teacher->cycle_error},
           {"coverage", teacher->coverage},
           {"rho_sup", teacher->rho_sup},
           {"rho_mot", teacher->rho_mot},
           {"rho_geo", teacher->rho_geo},
           {"w_pair", teacher->w_pair},
           {"translation", teacher->translation},
           {"rotation_deg", teacher->rotation_deg},
           {"median_depth", teacher->median_depth},
           {"laplacian_variance", teacher->laplacian_variance},
           {"exposed_fraction", teacher->exposed_fraction}}) {
    outputs.emplace_back(name, t);
  }
  for (const auto& [name, t] : outputs) {
    EXPECT_FALSE(t.requires_grad()) << name;
    EXPECT_FALSE(t.grad_fn()) << name;
  }
  EXPECT_TRUE(r->w_seq) << r->reason;
  EXPECT_GT(r->mean_weight, 0.0);
}

TEST(Reliability, Float32AgreesWithFloat64) {
  const MessyWindow m = Messy();
  WindowGeometry g64 = m.window.Geometry();
  g64.depth = g64.depth.nan_to_num(5.0);
  g64.depth_conf = m.conf;
  WindowGeometry g32 = g64;
  g32.depth = g64.depth.to(at::kFloat);
  g32.depth_conf = m.conf.to(at::kFloat);
  g32.extrinsics = g64.extrinsics.to(at::kFloat);
  g32.intrinsics = g64.intrinsics.to(at::kFloat);
  auto t64 = ComputeTeacherReliability(m.window.images, g64, {});
  auto t32 = ComputeTeacherReliability(m.window.images.to(at::kFloat), g32, {});
  ASSERT_OK(t64);
  ASSERT_OK(t32);
  EXPECT_EQ(t32->w_pix.scalar_type(), at::kFloat);
  const at::Tensor same = t64->mask == t32->mask;
  EXPECT_GT(same.to(at::kDouble).mean().item<double>(), 0.999);
  const at::Tensor both = t64->mask & t32->mask;
  const at::Tensor diff = (t64->w_pix - t32->w_pix.to(at::kDouble)).abs().masked_select(both);
  EXPECT_LT(diff.max().item<double>(), 1e-3);
  EXPECT_TRUE(at::allclose(t64->w_pair, t32->w_pair.to(at::kDouble), 0, 5e-3));
  auto r64 = CombineWithStudent(*t64, g64.depth, {});
  auto r32 = CombineWithStudent(*t32, g32.depth, {});
  ASSERT_OK(r64);
  ASSERT_OK(r32);
  EXPECT_NEAR(r32->mean_weight, r64->mean_weight, 5e-3 * r64->mean_weight);
}

TEST(Reliability, ExplicitCameraModelMatchesIntrinsics) {
  const Window w = TiltedPlane(3);
  WindowGeometry g = w.Geometry();
  auto from_intrinsics = ComputeTeacherReliability(w.images, g, {});
  g.camera = Camera(3);
  g.intrinsics = at::Tensor();
  auto from_camera = ComputeTeacherReliability(w.images, g, {});
  ASSERT_OK(from_intrinsics);
  ASSERT_OK(from_camera);
  EXPECT_TRUE(at::equal(from_intrinsics->w_pix, from_camera->w_pix));
}

TEST(Reliability, CudaMatchesCpu) {
  if (!CudaAvailable()) GTEST_SKIP() << "no CUDA device";
  const MessyWindow m = Messy();
  WindowGeometry g = m.window.Geometry();
  g.depth = g.depth.nan_to_num(5.0);
  g.depth_conf = m.conf;
  auto cpu = ComputeTeacherReliability(m.window.images, g, {});
  WindowGeometry gc = g;
  gc.depth = g.depth.cuda();
  gc.depth_conf = g.depth_conf.cuda();
  gc.extrinsics = g.extrinsics.cuda();
  auto gpu = ComputeTeacherReliability(m.window.images.cuda(), gc, {});
  ASSERT_OK(cpu);
  ASSERT_OK(gpu);
  EXPECT_TRUE(gpu->w_pix.is_cuda());
  auto rc = CombineWithStudent(*cpu, g.depth, {});
  auto rg = CombineWithStudent(*gpu, gc.depth, {});
  ASSERT_OK(rc);
  ASSERT_OK(rg);
  EXPECT_TRUE(at::allclose(rc->weights, rg->weights.cpu(), 1e-9, 1e-9));
  EXPECT_NEAR(rc->mean_weight, rg->mean_weight, 1e-9);
}

// ---- The one-pass pixel terms (pair_pixels.hpp) against the operator path ---------------------

// Sets the process-wide switch for a scope.
class FusedPairPixelsScope {
 public:
  explicit FusedPairPixelsScope(bool enabled) { SetFusedPairPixels(enabled); }
  ~FusedPairPixelsScope() { SetFusedPairPixels(before_); }
  FusedPairPixelsScope(const FusedPairPixelsScope&) = delete;
  FusedPairPixelsScope& operator=(const FusedPairPixelsScope&) = delete;

 private:
  const bool before_ = FusedPairPixelsEnabled();
};

TeacherReliability TeacherOnPath(bool fused, const at::Tensor& images, const WindowGeometry& g) {
  const FusedPairPixelsScope scope(fused);
  auto result = ComputeTeacherReliability(images, g, {});
  EXPECT_OK(result);
  return std::move(result).value();
}

// `fused` equals `reference` within `tolerance`: the masks differ on at most `max_flips` pixels
// (a tie that rounding decides); on the pixels both masks keep, every term within `tolerance`
// and the transfer within `tolerance` relative; the pair terms within `tolerance` plus what the
// flipped pixels can move them; every term 0 and the cycle error +inf where the mask is 0.
void ExpectSamePairPixels(const TeacherReliability& fused, const TeacherReliability& reference,
                          double tolerance, int64_t max_flips) {
  ASSERT_EQ(fused.mask.sizes(), reference.mask.sizes());
  const at::Tensor fm = fused.mask.cpu(), rm = reference.mask.cpu();
  const int64_t flips = (fm != rm).sum().item<int64_t>();
  EXPECT_LE(flips, max_flips);
  ASSERT_GT(rm.sum().item<int64_t>(), rm.numel() / 10) << "too few valid transfers to compare";
  const at::Tensor both = fm & rm;
  const auto d = [](const at::Tensor& t) { return t.cpu().to(at::kDouble); };
  const std::vector<std::tuple<std::string, at::Tensor, at::Tensor>> terms = {
      {"eta_conf", fused.eta_conf, reference.eta_conf}, {"eta_dep", fused.eta_dep, reference.eta_dep},
      {"eta_cyc", fused.eta_cyc, reference.eta_cyc},    {"eta_vis", fused.eta_vis, reference.eta_vis},
      {"eta_app", fused.eta_app, reference.eta_app},    {"w_pix", fused.w_pix, reference.w_pix}};
  for (const auto& [name, a, b] : terms) {
    const at::Tensor diff = (d(a) - d(b)).abs().masked_select(both);
    EXPECT_LE(diff.max().item<double>(), tolerance) << name;
    EXPECT_EQ(d(a).masked_select(~fm).abs().max().item<double>(), 0.0) << name << " outside m";
  }
  const std::vector<std::tuple<std::string, at::Tensor, at::Tensor>> transfer = {
      {"pixels u", fused.pixels.select(-1, 0), reference.pixels.select(-1, 0)},
      {"pixels v", fused.pixels.select(-1, 1), reference.pixels.select(-1, 1)},
      {"transferred_depth", fused.transferred_depth, reference.transferred_depth},
      {"target_depth", fused.target_depth, reference.target_depth},
      {"cycle_error", fused.cycle_error, reference.cycle_error}};
  for (const auto& [name, a, b] : transfer) {
    const at::Tensor x = d(a).masked_select(both), y = d(b).masked_select(both);
    EXPECT_LE(((x - y).abs() / y.abs().clamp_min(1.0)).max().item<double>(), tolerance) << name;
  }
  EXPECT_TRUE(at::isinf(d(fused.cycle_error).masked_select(~fm)).all().item<bool>());
  const double moved = static_cast<double>(flips) / static_cast<double>(fused.height * fused.width);
  for (const auto& [name, a, b] :
       std::vector<std::tuple<std::string, at::Tensor, at::Tensor>>{
           {"coverage", fused.coverage, reference.coverage},
           {"rho_geo", fused.rho_geo, reference.rho_geo},
           {"w_pair", fused.w_pair, reference.w_pair}}) {
    EXPECT_LE((d(a) - d(b)).abs().max().item<double>(), tolerance + 4 * moved) << name;
  }
}

TEST(Reliability, FusedPixelTermsEqualTheOperatorPathInFloat64) {
  // Noisy depth, a NaN depth, confidences and a specular patch: every branch of the kernel.
  const MessyWindow m = Messy();
  WindowGeometry g = m.window.Geometry();
  g.depth_conf = m.conf;
  const TeacherReliability fused = TeacherOnPath(true, m.window.images, g);
  const TeacherReliability reference = TeacherOnPath(false, m.window.images, g);
  ExpectSamePairPixels(fused, reference, 1e-10, /*max_flips=*/3);
  // Without confidences (eta_conf = m) and on exact geometry.
  const Window w = TiltedPlane(4);
  ExpectSamePairPixels(TeacherOnPath(true, w.images, w.Geometry()),
                       TeacherOnPath(false, w.images, w.Geometry()), 1e-10, 3);
}

TEST(Reliability, FusedPixelTermsEqualTheOperatorPathInFloat32) {
  const MessyWindow m = Messy();
  WindowGeometry g = m.window.Geometry();
  g.depth = g.depth.to(at::kFloat);
  g.depth_conf = m.conf.to(at::kFloat);
  g.extrinsics = g.extrinsics.to(at::kFloat);
  g.intrinsics = g.intrinsics.to(at::kFloat);
  const at::Tensor images = m.window.images.to(at::kFloat);
  const TeacherReliability fused = TeacherOnPath(true, images, g);
  EXPECT_EQ(fused.w_pix.scalar_type(), at::kFloat);
  ExpectSamePairPixels(fused, TeacherOnPath(false, images, g), 1e-4,
                       /*max_flips=*/fused.mask.numel() / 1000);
}

TEST(Reliability, PinholeCameraOfAnotherFrameCountIsRefusedOnEitherPath) {
  const Window w = TiltedPlane(3);
  WindowGeometry g = w.Geometry();
  for (const int64_t frames : {1, 2}) {
    g.camera = std::make_shared<geometry::PinholeCameras>(
        geometry::PinholeCameras::Create(Intrinsics(frames), kWidth, kHeight).value());
    for (const bool fused : {true, false}) {
      const FusedPairPixelsScope scope(fused);
      EXPECT_THAT(ComputeTeacherReliability(w.images, g, {}).status(),
                  StatusIs(StatusCode::kInvalidArgument,
                           AllOf(HasSubstr("ComputeTeacherReliability"),
                                 HasSubstr("intrinsics of " + std::to_string(frames) + " frames"),
                                 HasSubstr("S=3"))))
          << (fused ? "fused" : "operators");
    }
  }
}

// The switch's start value comes from COLON3R_FUSED_RELIABILITY, read on first use: each case
// runs in a re-executed child, where nothing has read it yet.
TEST(FusedPairPixelsSwitchDeathTest, StartsAsTheEnvironmentSays) {
  GTEST_FLAG_SET(death_test_style, "threadsafe");
  auto starts = [](const char* value) {
    setenv("COLON3R_FUSED_RELIABILITY", value, 1);
    std::exit(FusedPairPixelsEnabled() ? 1 : 2);
  };
  EXPECT_EXIT(starts(""), ::testing::ExitedWithCode(1), "");  // on by default
  EXPECT_EXIT(starts("on"), ::testing::ExitedWithCode(1), "");
  EXPECT_EXIT(starts("off"), ::testing::ExitedWithCode(2), "");
  EXPECT_EXIT(starts("0"), ::testing::ExitedWithCode(2), "");
  EXPECT_DEATH(starts("yes"), "COLON3R_FUSED_RELIABILITY=\"yes\": expected on, off, 1 or 0");
}

// The kernel against the operator path on the same GPU (float64: to rounding) and against the
// CPU loop (float32: the kernel is built without fused multiply-add, so only exp / pow differ).
TEST(Reliability, CudaFusedPixelTermsEqualTheOperatorPathAndTheCpuLoop) {
  if (!CudaAvailable()) GTEST_SKIP() << "no CUDA device";
  const MessyWindow m = Messy();
  WindowGeometry g = m.window.Geometry();
  g.depth_conf = m.conf;
  WindowGeometry gc = g;
  gc.depth = g.depth.cuda();
  gc.depth_conf = g.depth_conf.cuda();
  gc.extrinsics = g.extrinsics.cuda();
  const at::Tensor images = m.window.images.cuda();
  const TeacherReliability fused = TeacherOnPath(true, images, gc);
  EXPECT_TRUE(fused.w_pix.is_cuda());
  ExpectSamePairPixels(fused, TeacherOnPath(false, images, gc), 1e-10, 3);
  WindowGeometry g32 = g;
  g32.depth = g.depth.to(at::kFloat);
  g32.depth_conf = g.depth_conf.to(at::kFloat);
  g32.extrinsics = g.extrinsics.to(at::kFloat);
  g32.intrinsics = g.intrinsics.to(at::kFloat);
  WindowGeometry gc32 = g32;
  gc32.depth = g32.depth.cuda();
  gc32.depth_conf = g32.depth_conf.cuda();
  gc32.extrinsics = g32.extrinsics.cuda();
  // Float32 on the GPU against float32 on the CPU: the float32 bound of the CPU comparison
  // (FusedPixelTermsEqualTheOperatorPathInFloat32). Measured on an H200 (2026-12-24): eta_dep
  // 1.0e-5, cycle_error 1.5e-5 relative (CUDA's expf and the CPU's libm differ by an ulp or two,
  // and the cycle error is a difference of nearly equal pixel positions), while float64 above
  // agrees to 1e-10.
  ExpectSamePairPixels(TeacherOnPath(true, images.to(at::kFloat), gc32),
                       TeacherOnPath(true, m.window.images.to(at::kFloat), g32), 1e-4, 3);
}

TEST(Reliability, BadShapesAreInvalidArgumentNamingTheTensor) {
  const Window w = TiltedPlane(3);
  const auto teacher_error = [&](const at::Tensor& images, const WindowGeometry& g) {
    return ComputeTeacherReliability(images, g, {}).status();
  };
  {
    WindowGeometry g = w.Geometry();
    g.depth = w.depth.select(0, 0);
    EXPECT_THAT(
        teacher_error(w.images, g),
        StatusIs(StatusCode::kInvalidArgument,
                 AllOf(HasSubstr("teacher depth has shape [40,48]"), HasSubstr("[S,H,W]"))));
    g.depth = w.depth.narrow(0, 0, 1);
    EXPECT_THAT(teacher_error(w.images, g),
                StatusIs(StatusCode::kInvalidArgument, HasSubstr("S >= 2")));
  }
  EXPECT_THAT(
      teacher_error(w.images.narrow(1, 0, 1), w.Geometry()),
      StatusIs(StatusCode::kInvalidArgument, AllOf(HasSubstr("images has shape [3,1,40,48]"),
                                                   HasSubstr("[S,3,H,W] = [3,3,40,48]"))));
  EXPECT_THAT(teacher_error(w.images.to(at::kLong), w.Geometry()),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("images has dtype Long")));
  {
    WindowGeometry g = w.Geometry();
    g.extrinsics = at::zeros({3, 4, 4}, at::kDouble);
    EXPECT_THAT(teacher_error(w.images, g),
                StatusIs(StatusCode::kInvalidArgument,
                         AllOf(HasSubstr("teacher extrinsics has shape [3,4,4]"),
                               HasSubstr("[S,3,4] = [3,3,4]"))));
  }
  {
    WindowGeometry g = w.Geometry();
    g.depth_conf = at::ones({3, 40, 47}, at::kDouble);
    EXPECT_THAT(teacher_error(w.images, g),
                StatusIs(StatusCode::kInvalidArgument,
                         HasSubstr("teacher depth_conf has shape [3,40,47]")));
  }
  {
    WindowGeometry g = w.Geometry();
    g.intrinsics = Intrinsics(2);
    EXPECT_THAT(
        teacher_error(w.images, g),
        StatusIs(StatusCode::kInvalidArgument, HasSubstr("teacher intrinsics has shape [2,3,3]")));
    g.intrinsics = at::Tensor();
    EXPECT_THAT(teacher_error(w.images, g),
                StatusIs(StatusCode::kInvalidArgument, HasSubstr("teacher camera is null")));
  }
  {
    WindowGeometry g = w.Geometry();
    g.camera = std::make_shared<geometry::PinholeCameras>(MakePinhole(3, kWidth + 2));
    EXPECT_THAT(
        teacher_error(w.images, g),
        StatusIs(StatusCode::kInvalidArgument, HasSubstr("teacher camera 'pinhole' is 50x40")));
  }
  {
    ReliabilityOptions o;
    o.rho_max = 0.1;
    EXPECT_THAT(ComputeTeacherReliability(w.images, w.Geometry(), o).status(),
                StatusIs(StatusCode::kInvalidArgument, HasSubstr("ReliabilityOptions.rho_max")));
  }
  auto teacher = ComputeTeacherReliability(w.images, w.Geometry(), {});
  ASSERT_OK(teacher);
  EXPECT_THAT(
      CombineWithStudent(*teacher, w.depth.narrow(2, 0, 10), {}).status(),
      StatusIs(StatusCode::kInvalidArgument, AllOf(HasSubstr("student_depth has shape [3,40,10]"),
                                                   HasSubstr("[S,H,W] = [3,40,48]"))));
  EXPECT_THAT(CombineWithStudent(TeacherReliability{}, w.depth, {}).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("teacher reliability is empty")));
}

// The on-device half plus FinishTeacherReliability is ComputeTeacherReliability: the same terms
// and window fields (a NaN depth and a non-positive confidence give the same reasons); bad focal
// lengths are counted, then refused by Finish; pairs of another form are refused by name.
TEST(Reliability, OnDeviceHalfAndFinishEqualTheWholeAndDeferTheFocalCheck) {
  MessyWindow m = Messy();
  WindowGeometry g = m.window.Geometry();
  g.depth_conf = m.conf;
  g.depth_conf[1][3][4] = -1.0;
  auto whole = ComputeTeacherReliability(m.window.images, g, {});
  ASSERT_OK(whole);
  const geometry::PairIndex pairs = geometry::AllDirectedPairs(5);
  auto on_device = ComputeTeacherReliabilityOnDevice(m.window.images, g, pairs, {});
  ASSERT_OK(on_device);
  ASSERT_EQ(on_device->checks.numel(), 5);
  ASSERT_EQ(on_device->checks.scalar_type(), at::kDouble);
  const at::Tensor c = on_device->checks;
  TeacherReliability t = on_device->teacher;
  ASSERT_OK(FinishTeacherReliability(
      std::vector<double>(c.data_ptr<double>(), c.data_ptr<double>() + 5), &t));
  EXPECT_EQ(t.teacher_valid, whole->teacher_valid);
  EXPECT_FALSE(t.teacher_valid);
  EXPECT_EQ(t.teacher_invalid_reason, whole->teacher_invalid_reason);
  EXPECT_NE(t.teacher_invalid_reason.find("depth_conf has 1 values"), std::string::npos);
  EXPECT_EQ(t.window_median_depth, whole->window_median_depth);
  for (const auto& [name, term] : whole->NamedTerms()) {
    bool found = false;
    for (const auto& [other, value] : t.NamedTerms()) {
      if (other != name) continue;
      found = true;
      EXPECT_TRUE(at::equal(value, term)) << name;
    }
    EXPECT_TRUE(found) << name;
  }
  EXPECT_TRUE(at::equal(t.w_pair, whole->w_pair));
  EXPECT_TRUE(at::equal(t.c_img, whole->c_img));

  g.intrinsics = g.intrinsics.clone();
  g.intrinsics[2][1][1] = 0.0;
  g.intrinsics[4][0][0] = kNaN;
  EXPECT_THAT(ComputeTeacherReliability(m.window.images, g, {}).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("fx of frame 4")));
  auto deferred = ComputeTeacherReliabilityOnDevice(m.window.images, g, pairs, {});
  ASSERT_OK(deferred);
  EXPECT_EQ(deferred->checks[0].item<double>(), 2.0);
  const at::Tensor d = deferred->checks;
  EXPECT_THAT(FinishTeacherReliability(
                  std::vector<double>(d.data_ptr<double>(), d.data_ptr<double>() + 5), &t),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("2 focal lengths non-finite")));
  EXPECT_THAT(FinishTeacherReliability({0, 1, 0}, &t),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("3 checks, expected 5")));
  EXPECT_THAT(ComputeTeacherReliabilityOnDevice(m.window.images, g, geometry::AllDirectedPairs(4),
                                                {})
                  .status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("pairs must be")));
}

}  // namespace
}  // namespace colon3r::reliability
