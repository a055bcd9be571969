// Specifications of the colon simulator: determinism, exact geometry of the ground truth,
// deformation per domain, plausible images and masks, preset loading and config errors.
#include "colon3r/data/simulator.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <Eigen/Dense>
#include <opencv2/imgproc.hpp>

#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>

#include "colon3r/data/image_io.hpp"
#include "colon3r/data/simulator_preview.hpp"
#include "colon3r/geometry/scaramuzza.hpp"
#include "colon3r/testing/paths.hpp"
#include "colon3r/testing/status_matchers.hpp"

namespace colon3r::data {
namespace {

// The decoded image, or an empty one when it cannot be read (the test then fails on it).
cv::Mat ReadOrEmpty(const std::string& path) {
  auto image = ReadImage(path);
  return image.ok() ? *image : cv::Mat();
}


using ::colon3r::testing::StatusIs;
using ::colon3r::testing::TempDir;
using ::testing::AllOf;
using ::testing::HasSubstr;

constexpr double kPi = 3.14159265358979323846;
constexpr int kW = 64, kH = 48;

SimulatorOptions Preset(const std::string& domain) {
  auto options = LoadSimulatorPreset(domain);
  EXPECT_OK(options);
  return options.ok() ? *options : SimulatorOptions();
}

Sequence RenderOrDie(const SimulatorOptions& options, uint64_t seed, int frames, int w = kW,
                     int h = kH, int first_frame = 0) {
  auto sim = ColonSimulator::Create(options, seed);
  EXPECT_OK(sim);
  auto seq = sim->Render(frames, w, h, first_frame);
  EXPECT_OK(seq);
  return seq.ok() ? *std::move(seq) : Sequence();
}

bool SameBytes(const cv::Mat& a, const cv::Mat& b) {
  if (a.size() != b.size() || a.type() != b.type()) return false;
  for (int r = 0; r < a.rows; ++r) {
    if (std::memcmp(a.ptr(r), b.ptr(r), a.cols * a.elemSize()) != 0) return false;
  }
  return true;
}

bool SameSequence(const Sequence& a, const Sequence& b) {
  if (a.size() != b.size()) return false;
  for (size_t i = 0; i < a.size(); ++i) {
    if (!SameBytes(a.rgb[i], b.rgb[i]) || !SameBytes(a.depth_cm[i], b.depth_cm[i]) ||
        !SameBytes(a.normals[i], b.normals[i]) || !SameBytes(a.valid[i], b.valid[i]) ||
        !SameBytes(a.specular[i], b.specular[i]) || a.world_to_camera[i] != b.world_to_camera[i]) {
      return false;
    }
  }
  return true;
}

double Fraction(const cv::Mat& mask) {
  return static_cast<double>(cv::countNonZero(mask)) / static_cast<double>(mask.total());
}

// Camera-frame point of pixel (u, v) at camera-axis depth d, through the sequence's camera.
Eigen::Vector3d Unproject(const CameraSpec& cam, int u, int v, double d) {
  if (cam.model == CameraSpec::Model::kPinhole) {
    return {(u - cam.cx) / cam.fx * d, (v - cam.cy) / cam.fy * d, d};
  }
  return geometry::ScaramuzzaUnprojectScalar(cam.scaramuzza, Eigen::Vector2d(u, v), d);
}

// Distance from x to the simulated wall at time t, by direct minimisation of
// |x - S(s, theta, t)| over the surface parameters (grid search, then Gauss-Newton): independent
// of the renderer's ray marching and tube-coordinate inversion.
double DistanceToSurface(const ColonSimulator& sim, const Eigen::Vector3d& x, double t,
                         double s_near) {
  double best_s = s_near, best = std::numeric_limits<double>::infinity();
  for (double s = std::max(0.0, s_near - 6); s <= std::min(sim.length_cm(), s_near + 24);
       s += 0.05) {
    const double d = (sim.CentrelinePoint(s) - x).norm();
    if (d < best) best = d, best_s = s;
  }
  double s0 = best_s, th0 = 0;
  best = std::numeric_limits<double>::infinity();
  for (double s = best_s - 1; s <= best_s + 1; s += 0.05) {
    for (int k = 0; k < 90; ++k) {
      const double th = 2 * kPi * k / 90;
      const double d = (sim.SurfacePoint(s, th, t) - x).norm();
      if (d < best) best = d, s0 = s, th0 = th;
    }
  }
  Eigen::Vector2d p(s0, th0);
  for (int it = 0; it < 30; ++it) {
    const Eigen::Vector3d r = sim.SurfacePoint(p[0], p[1], t) - x;
    const double h = 1e-6;
    Eigen::Matrix<double, 3, 2> j;
    j.col(0) = (sim.SurfacePoint(p[0] + h, p[1], t) - sim.SurfacePoint(p[0] - h, p[1], t)) / (2 * h);
    j.col(1) = (sim.SurfacePoint(p[0], p[1] + h, t) - sim.SurfacePoint(p[0], p[1] - h, t)) / (2 * h);
    const Eigen::Vector2d step = (j.transpose() * j).ldlt().solve(-j.transpose() * r);
    p += step;
    if (step.norm() < 1e-12) break;
  }
  return std::min(best, (sim.SurfacePoint(p[0], p[1], t) - x).norm());
}

TEST(SimulatorPreset, EveryShippedDomainLoadsAndValidates) {
  for (const std::string& domain : SimulatorDomains()) {
    auto options = LoadSimulatorPreset(domain);
    ASSERT_OK(options) << domain;
    EXPECT_EQ(options->domain, domain);
    EXPECT_OK(options->Validate());
  }
  EXPECT_EQ(Preset("phantom").camera.model, SimulatorOptions::Camera::Model::kScaramuzzaC3vdV1);
  EXPECT_EQ(Preset("synthetic").camera.model, SimulatorOptions::Camera::Model::kPinhole);
  EXPECT_FALSE(Preset("phantom").deformation.enabled);
  EXPECT_FALSE(Preset("synthetic").deformation.enabled);
  EXPECT_TRUE(Preset("invivo").deformation.enabled);
  EXPECT_GT(Preset("invivo").sensor.exposure_s, 0);
}

TEST(SimulatorPreset, UnknownDomainIsNotFoundAndListsTheKnownOnes) {
  EXPECT_THAT(LoadSimulatorPreset("mars").status(),
              StatusIs(StatusCode::kNotFound, AllOf(HasSubstr("mars"), HasSubstr("phantom"),
                                                    HasSubstr("synthetic"), HasSubstr("invivo"))));
  EXPECT_THAT(LoadSimulatorPreset("/nonexistent/sim.pbtxt").status(),
              StatusIs(StatusCode::kNotFound, HasSubstr("/nonexistent/sim.pbtxt")));
}

TEST(SimulatorPreset, ViolatedConstraintNamesFileLineAndField) {
  TempDir dir;
  const std::string path = dir.File("bad.pbtxt");
  std::ofstream(path) << "domain: \"x\"\ngeometry {\n  radius_mean_cm: 2\n"
                         "  fold_sharpness: 0.5\n}\n";
  EXPECT_THAT(LoadSimulatorPreset(path).status(),
              StatusIs(StatusCode::kInvalidArgument,
                       AllOf(HasSubstr(path + ":4:"), HasSubstr("geometry.fold_sharpness = 0.5"),
                             HasSubstr("[1, 32]"))));
}

TEST(SimulatorPreset, UnknownFieldNamesFileLineAndField) {
  TempDir dir;
  const std::string path = dir.File("typo.pbtxt");
  std::ofstream(path) << "geometry {\n  radius_mean_cm: 2\n}\nlighting {\n  intensity: 3\n}\n";
  EXPECT_THAT(LoadSimulatorPreset(path).status(),
              StatusIs(StatusCode::kInvalidArgument,
                       AllOf(HasSubstr(path + ":5:"), HasSubstr("intensity"))));
}

TEST(SimulatorPreset, ConfigDirEnvironmentVariableIsHonoured) {
  TempDir dir;
  std::filesystem::create_directories(dir.File("simulator"));
  std::ofstream(dir.File("simulator/synthetic.pbtxt")) << "domain: \"from-env\"\n";
  ASSERT_EQ(setenv("COLON3R_CONFIG_DIR", dir.path().c_str(), 1), 0);
  auto options = LoadSimulatorPreset("synthetic");
  unsetenv("COLON3R_CONFIG_DIR");
  ASSERT_OK(options);
  EXPECT_EQ(options->domain, "from-env");
}

TEST(SimulatorOptions, ValidateNamesTheFieldAndTheConstraint) {
  SimulatorOptions o;
  EXPECT_OK(o.Validate());
  o.camera.hfov_deg = 200;
  EXPECT_THAT(o.Validate(), StatusIs(StatusCode::kInvalidArgument,
                                     AllOf(HasSubstr("camera.hfov_deg = 200"), HasSubstr("170"))));
  o = SimulatorOptions();
  o.geometry.fold_amplitude_cm = 2.5;  // folds would close the lumen
  EXPECT_THAT(o.Validate(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("geometry.radius_mean_cm")));
  EXPECT_THAT(ColonSimulator::Create(o, 1).status(), StatusIs(StatusCode::kInvalidArgument, ::testing::_));
}

TEST(ColonSimulator, SameSeedGivesIdenticalBytesAndAnotherSeedDiffers) {
  for (const std::string& domain : SimulatorDomains()) {
    const SimulatorOptions o = Preset(domain);
    const Sequence a = RenderOrDie(o, 11, 2);
    const Sequence b = RenderOrDie(o, 11, 2);
    const Sequence c = RenderOrDie(o, 12, 2);
    ASSERT_EQ(a.size(), 2u);
    EXPECT_TRUE(SameSequence(a, b)) << domain;
    EXPECT_FALSE(SameBytes(a.rgb[0], c.rgb[0])) << domain;
    EXPECT_FALSE(SameBytes(a.depth_cm[0], c.depth_cm[0])) << domain;
  }
}

TEST(ColonSimulator, OutputDoesNotDependOnThreadCount) {
  for (const std::string domain : {"phantom", "invivo"}) {
    SimulatorOptions o = Preset(domain);
    o.threads = 1;
    const Sequence one = RenderOrDie(o, 5, 2, 80, 60);
    o.threads = 3;
    const Sequence three = RenderOrDie(o, 5, 2, 80, 60);
    EXPECT_TRUE(SameSequence(one, three)) << domain;
  }
}

TEST(ColonSimulator, RenderingAFrameRangeMatchesTheFullSequence) {
  const SimulatorOptions o = Preset("invivo");
  const Sequence all = RenderOrDie(o, 3, 3);
  const Sequence last = RenderOrDie(o, 3, 1, kW, kH, 2);
  ASSERT_EQ(last.size(), 1u);
  EXPECT_TRUE(SameBytes(all.rgb[2], last.rgb[0]));
  EXPECT_TRUE(SameBytes(all.depth_cm[2], last.depth_cm[0]));
  EXPECT_DOUBLE_EQ(all.timestamps_s[2], last.timestamps_s[0]);
}

// Every domain: unprojecting GT depth through the camera model and the inverse pose lands on the
// simulated wall at the frame's time (to < 1e-3 cm; float depth limits it to ~1e-5).
TEST(ColonSimulator, DepthUnprojectsOntoTheSurfaceAtTheFrameTime) {
  for (const std::string& domain : SimulatorDomains()) {
    const SimulatorOptions o = Preset(domain);
    auto sim = ColonSimulator::Create(o, 3);
    ASSERT_OK(sim);
    auto seq = sim->Render(2, kW, kH, 10);
    ASSERT_OK(seq);
    double worst = 0;
    int checked = 0;
    for (size_t i = 0; i < seq->size(); ++i) {
      const double t = seq->timestamps_s[i];
      const Pose& pose = seq->world_to_camera[i];
      const Eigen::Matrix3d r = pose.leftCols<3>();
      const double s_cam = sim->CameraArcLength(t);
      for (int v = 1; v < kH; v += 6) {
        for (int u = 2; u < kW; u += 7) {
          const float d = seq->depth_cm[i].at<float>(v, u);
          if (d <= 0) continue;
          const Eigen::Vector3d xc = Unproject(seq->camera, u, v, d);
          const Eigen::Vector3d xw = r.transpose() * (xc - pose.col(3));
          worst = std::max(worst, DistanceToSurface(*sim, xw, t, s_cam));
          ++checked;
        }
      }
    }
    EXPECT_GT(checked, 50) << domain;
    EXPECT_LT(worst, 1e-3) << domain;
  }
}

TEST(ColonSimulator, MeshVerticesLieOnTheRestSurface) {
  auto sim = ColonSimulator::Create(Preset("synthetic"), 4);
  ASSERT_OK(sim);
  auto seq = sim->Render(1, 16, 12);
  ASSERT_OK(seq);
  ASSERT_TRUE(seq->mesh.has_value());
  const Mesh& mesh = *seq->mesh;
  const int m = sim->options().mesh_ring_vertices;
  ASSERT_GT(mesh.vertices.size(), static_cast<size_t>(10 * m));
  EXPECT_EQ(mesh.faces.size(), (mesh.vertices.size() / m - 1) * m * 2);
  for (const auto& f : mesh.faces) {
    ASSERT_GE(f.minCoeff(), 0);
    ASSERT_LT(f.maxCoeff(), static_cast<int>(mesh.vertices.size()));
  }
  const Mesh direct = sim->SurfaceMesh(0, 10, 12);
  const double spacing = sim->options().mesh_spacing_cm;
  for (int j = 0; j < m; j += 7) {
    const Eigen::Vector3d expected = sim->SurfacePoint(10 + 3 * spacing, 2 * kPi * j / m, 0);
    EXPECT_LT((direct.vertices[3 * m + j].cast<double>() - expected).norm(), 1e-5);
  }
  // Faces wind so that their normals point into the lumen (towards the centreline).
  const auto& f = direct.faces[2 * m * 5];
  const Eigen::Vector3d a = direct.vertices[f[0]].cast<double>();
  const Eigen::Vector3d n = (direct.vertices[f[1]].cast<double>() - a)
                                .cross(direct.vertices[f[2]].cast<double>() - a);
  EXPECT_GT(n.dot(sim->CentrelinePoint(10 + 5 * spacing) - a), 0);
}

TEST(ColonSimulator, RigidDomainsHaveNoDeformation) {
  for (const std::string domain : {"phantom", "synthetic"}) {
    auto sim = ColonSimulator::Create(Preset(domain), 9);
    ASSERT_OK(sim);
    for (double s = 5; s < 30; s += 1.3) {
      for (double th = 0; th < 2 * kPi; th += 0.7) {
        EXPECT_EQ(sim->SurfacePoint(s, th, 0.0), sim->SurfacePoint(s, th, 3.7)) << domain;
      }
    }
  }
}

TEST(ColonSimulator, InvivoDeformationIsNonZeroAndBounded) {
  const SimulatorOptions o = Preset("invivo");
  auto sim = ColonSimulator::Create(o, 9);
  ASSERT_OK(sim);
  const auto& d = o.deformation;
  const double dt = 1 / o.trajectory.fps;
  // |dR/dt| <= A_p k_p v_p + A_w * max wall angular frequency (periods within +-30%).
  const double max_rate = d.peristalsis_amplitude_cm * 2 * kPi / d.peristalsis_wavelength_cm *
                              std::abs(d.peristalsis_speed_cm_s) +
                          d.wall_amplitude_cm * 2 * kPi / (0.7 * d.wall_period_s);
  double max_frame = 0, max_second = 0;
  for (double s = 5; s < 50; s += 0.9) {
    for (double th = 0; th < 2 * kPi; th += 0.4) {
      const Eigen::Vector3d p0 = sim->SurfacePoint(s, th, 2.0);
      max_frame = std::max(max_frame, (sim->SurfacePoint(s, th, 2.0 + dt) - p0).norm());
      max_second = std::max(max_second, (sim->SurfacePoint(s, th, 3.0) - p0).norm());
    }
  }
  EXPECT_GT(max_frame, 1e-4);
  EXPECT_LE(max_frame, max_rate * dt * 1.01);
  EXPECT_GT(max_second, 0.02);
  EXPECT_LE(max_second, 2 * (d.peristalsis_amplitude_cm + d.wall_amplitude_cm) + 1e-9);
}

TEST(ColonSimulator, MasksArePlausible) {
  for (const std::string& domain : SimulatorDomains()) {
    const Sequence seq = RenderOrDie(Preset(domain), 21, 3, 96, 72);
    double valid = 0, spec = 0;
    for (size_t i = 0; i < seq.size(); ++i) {
      valid += Fraction(seq.valid[i]) / seq.size();
      spec += Fraction(seq.specular[i]) / seq.size();
      // Depth is positive exactly where valid, and specular pixels have valid depth.
      EXPECT_EQ(cv::countNonZero(seq.depth_cm[i] > 0), cv::countNonZero(seq.valid[i]));
      EXPECT_EQ(cv::countNonZero(seq.specular[i] & ~seq.valid[i]), 0);
    }
    EXPECT_GT(valid, 0.5) << domain;
    EXPECT_LT(spec, 0.1) << domain;
    if (domain == "invivo") {
      EXPECT_GT(spec, 0) << domain;
    }
  }
}

TEST(ColonSimulator, ImagesAreNotBlankAndTextured) {
  for (const std::string& domain : SimulatorDomains()) {
    const Sequence seq = RenderOrDie(Preset(domain), 2, 2, 96, 72);
    for (size_t i = 0; i < seq.size(); ++i) {
      cv::Mat gray;
      cv::cvtColor(seq.rgb[i], gray, cv::COLOR_RGB2GRAY);
      cv::Scalar mean, stddev;
      cv::meanStdDev(gray, mean, stddev, seq.valid[i]);
      EXPECT_GT(mean[0], 25) << domain;
      EXPECT_LT(mean[0], 220) << domain;
      EXPECT_GT(stddev[0], 3) << domain;
      // Mucosa is red-dominant.
      const cv::Scalar rgb_mean = cv::mean(seq.rgb[i], seq.valid[i]);
      EXPECT_GT(rgb_mean[0], rgb_mean[2]) << domain;
    }
  }
}

TEST(ColonSimulator, NormalsAreUnitAndFaceTheCamera) {
  const Sequence seq = RenderOrDie(Preset("phantom"), 8, 1);
  int facing = 0, total = 0;
  for (int v = 0; v < kH; ++v) {
    for (int u = 0; u < kW; ++u) {
      if (!seq.valid[0].at<uint8_t>(v, u)) continue;
      const cv::Vec3f n = seq.normals[0].at<cv::Vec3f>(v, u);
      EXPECT_NEAR(cv::norm(n), 1.0, 1e-5);
      const Eigen::Vector3d x = Unproject(seq.camera, u, v, seq.depth_cm[0].at<float>(v, u));
      facing += Eigen::Vector3d(n[0], n[1], n[2]).dot(-x) > 0;
      ++total;
    }
  }
  ASSERT_GT(total, 0);
  EXPECT_GT(static_cast<double>(facing) / total, 0.99);
}

TEST(ColonSimulator, CameraAdvancesAlongTheLumenLookingDownIt) {
  for (const std::string& domain : SimulatorDomains()) {
    const SimulatorOptions o = Preset(domain);
    auto sim = ColonSimulator::Create(o, 13);
    ASSERT_OK(sim);
    for (int f = 0; f < 60; f += 6) {
      const double t = f / o.trajectory.fps;
      const Pose p = sim->CameraPose(t);
      const Eigen::Matrix3d r = p.leftCols<3>();
      EXPECT_LT((r * r.transpose() - Eigen::Matrix3d::Identity()).norm(), 1e-9);
      EXPECT_NEAR(r.determinant(), 1.0, 1e-9);
      const Eigen::Vector3d centre = -r.transpose() * p.col(3);
      const double s = sim->CameraArcLength(t);
      const Eigen::Vector3d down =
          (sim->CentrelinePoint(s + 3) - sim->CentrelinePoint(s)).normalized();
      const Eigen::Vector3d axis = r.row(2).transpose();
      EXPECT_GT(axis.dot(down), std::cos(50 * kPi / 180)) << domain << " frame " << f;
      EXPECT_LT((centre - sim->CentrelinePoint(s)).norm(), 0.7 * o.MinRadiusBound() + 0.1);
    }
    const double ds = sim->CameraArcLength(1.0) - sim->CameraArcLength(0.0);
    EXPECT_NEAR(ds, o.trajectory.speed_cm_s, std::abs(o.trajectory.speed_cm_s) * 0.8) << domain;
  }
}

TEST(ColonSimulator, ScaramuzzaCameraIsTheC3vdCalibrationFittedToTheSize) {
  auto sim = ColonSimulator::Create(Preset("phantom"), 1);
  ASSERT_OK(sim);
  const geometry::ScaramuzzaParams ref = geometry::ScaramuzzaParams::C3vdV1();
  auto full = sim->Camera(1350, 1080);
  ASSERT_OK(full);
  EXPECT_NEAR(full->scaramuzza.cx, ref.cx, 1e-9);
  EXPECT_NEAR(full->scaramuzza.a0, ref.a0, 1e-9);
  EXPECT_NEAR(full->scaramuzza.c, ref.c, 1e-12);
  // A square output crops 135 px off each side, then scales by 64 / 1080: a pixel's ray equals
  // the ray of the matching pixel of the full-size calibration.
  auto small = sim->Camera(64, 64);
  ASSERT_OK(small);
  EXPECT_OK(small->scaramuzza.Validate());
  const double k = 64.0 / 1080;
  for (const Eigen::Vector2d& uv : {Eigen::Vector2d(3, 5), Eigen::Vector2d(40, 22),
                                   Eigen::Vector2d(60, 61)}) {
    const Eigen::Vector2d full_uv((uv.x() + 0.5) / k - 0.5 + 135, (uv.y() + 0.5) / k - 0.5);
    const Eigen::Vector3d a = geometry::ScaramuzzaUnprojectScalar(small->scaramuzza, uv, 1);
    const Eigen::Vector3d b = geometry::ScaramuzzaUnprojectScalar(ref, full_uv, 1);
    EXPECT_LT((a.normalized() - b.normalized()).norm(), 1e-9);
  }
}

TEST(ColonSimulator, RejectsBadArgumentsAndPathsBeyondTheLumen) {
  auto sim = ColonSimulator::Create(Preset("synthetic"), 1);
  ASSERT_OK(sim);
  EXPECT_THAT(sim->Render(0, kW, kH).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("frames")));
  EXPECT_THAT(sim->Render(1, 4, kH).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("image size")));
  EXPECT_THAT(sim->Render(1, kW, kH, 100000).status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("geometry.length_cm")));
}

TEST(ContactSheet, WritesALabelledPngWithRgbAndDepthRows) {
  TempDir dir;
  const Sequence seq = RenderOrDie(Preset("phantom"), 1, 3);
  const std::string path = dir.File("sheet.png");
  ASSERT_OK(WriteContactSheet(seq, path));
  const cv::Mat png = ReadOrEmpty(path);
  ASSERT_FALSE(png.empty());
  EXPECT_EQ(png.cols, 3 * kW);
  EXPECT_EQ(png.rows, 2 * kH);
  EXPECT_GT(cv::mean(png)[0] + cv::mean(png)[1] + cv::mean(png)[2], 10);
  EXPECT_THAT(WriteContactSheet(Sequence(), path), StatusIs(StatusCode::kInvalidArgument, ::testing::_));
}

}  // namespace
}  // namespace colon3r::data
