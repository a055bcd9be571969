// ColonSimulator: lumen geometry, camera path and the ray-casting renderer (see simulator.hpp).
#include "colon3r/data/simulator.hpp"

#include <Eigen/Geometry>

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <functional>
#include <sstream>
#include <thread>

#include "colon3r/core/check.hpp"
#include "colon3r/core/logging.hpp"
#include "colon3r/geometry/scaramuzza.hpp"
#include "simulator_noise.hpp"

namespace colon3r::data {

using sim::kPi;
using sim::SmoothSignal;

namespace {

constexpr double kKnotStep = 0.02;  // cm between centreline table knots
constexpr int kIrregularWaves = 4;
constexpr int kWallModes = 3;
constexpr double kMinStep = 0.002;  // cm: smallest march step (thinner slivers may be skipped)
constexpr double kOverRelaxation = 1.6;
// Smallest march step relative to the pixel footprint at that distance: wall slivers thinner than
// a quarter pixel may be stepped over (the depth stays exact to the surface that is reported).
constexpr double kMinStepPixels = 0.25;
constexpr double kRootTolerance = 1e-9;
constexpr double kMarchTolerance = 1e-6;  // cm in s while marching (f error ~1e-6 x |R_s|)

// Salts for the independent hashed streams of one scene.
enum Salt : uint64_t {
  kSaltScene = 1,
  kSaltColor,
  kSaltGrain,
  kSaltVesselWarp,
  kSaltVessel,
  kSaltVesselFine,
  kSaltWet,
  kSaltJitter,
  kSaltSensor,
};

std::string Num(double v) {
  std::ostringstream os;
  os << v;
  return os.str();
}

// Runs fn(row) for every row on `threads` workers pulling rows from a shared counter. Each row is
// written by exactly one worker, so the result does not depend on the schedule.
void ParallelRows(int rows, int threads, const std::function<void(int)>& fn) {
  threads = std::max(1, std::min(threads, rows));
  if (threads == 1) {
    for (int r = 0; r < rows; ++r) fn(r);
    return;
  }
  std::atomic<int> next{0};
  std::vector<std::thread> workers;
  workers.reserve(threads);
  for (int i = 0; i < threads; ++i) {
    workers.emplace_back([&] {
      for (int r = next.fetch_add(1); r < rows; r = next.fetch_add(1)) fn(r);
    });
  }
  for (std::thread& w : workers) w.join();
}

// One knot of the centreline table: the frame and every s-only quantity of the radius function.
struct Knot {
  Eigen::Vector3d c, t, dt, n;  // dt = (t[i+1] - t[i]) / step
  double r0 = 0, fold_phase = 0, fold_height = 0, taenia_c3 = 1, taenia_s3 = 0;
  std::array<double, kIrregularWaves> irr_s{}, irr_c{};
  std::array<double, kWallModes> wall_s{}, wall_c{};
  double peri_s = 0, peri_c = 0;
};

struct Frame {
  Eigen::Vector3d c, t, n, b;
};

// Time-dependent factors of the deformation, fixed per rendered time.
struct TimeFactors {
  bool deforming = false;
  double peri_cos = 1, peri_sin = 0;
  std::array<double, kWallModes> wall{};
};

struct RadiusEval {
  double radius = 0;
  double fold_profile = 0;  // [0, 1], 1 on a fold crest
};

double Lerp(double a, double b, double w) { return a + (b - a) * w; }

double PowInt(double x, int n) {
  double r = 1;
  for (; n > 0; n >>= 1, x *= x) {
    if (n & 1) r *= x;
  }
  return r;
}

}  // namespace

struct ColonSimulator::State {
  SimulatorOptions options;
  uint64_t seed = 0;
  double length = 0;  // usable arc length (cm) = last knot
  std::vector<Knot> knots;
  double max_curvature = 0;

  // Radius-function constants.
  std::array<double, kIrregularWaves> irr_amp{};
  std::array<int, kIrregularWaves> irr_m{};
  std::array<double, kWallModes> wall_amp{}, wall_omega{}, wall_phase{};
  std::array<int, kWallModes> wall_m{};
  double peri_k = 0;
  double fold_oblique_c = 0, fold_oblique_s = 0;
  int taenia_exponent = 1;  // band = ((1 + cos 3 dtheta) / 2)^q
  int fold_power = 0;        // fold_sharpness when integral, else 0 (std::pow)
  double lipschitz = 2;

  // Camera path.
  double path_start = 0, path_sign = 1;
  SmoothSignal speed_signal, lateral_a, lateral_b, yaw, pitch, roll;
  double roll0 = 0;
  double safe_radius = 1;

  // ---- geometry ----
  void Locate(double s, int* i, double* w) const {
    const double x = std::clamp(s, 0.0, length) * (1 / kKnotStep);
    int k = static_cast<int>(x);
    k = std::min(k, static_cast<int>(knots.size()) - 2);
    *i = k;
    *w = x - k;
  }

  Frame FrameAt(int i, double w) const {
    const Knot& a = knots[i];
    const Knot& b = knots[i + 1];
    // Cubic Hermite position (tangents scaled by the knot step), normalised-lerp frame made
    // orthogonal to the tangent so that each cross-section lies in the normal plane at s.
    const double w2 = w * w, w3 = w2 * w;
    const double h00 = 2 * w3 - 3 * w2 + 1, h10 = w3 - 2 * w2 + w, h01 = -2 * w3 + 3 * w2,
                 h11 = w3 - w2;
    Frame f;
    f.c = h00 * a.c + h10 * kKnotStep * a.t + h01 * b.c + h11 * kKnotStep * b.t;
    f.t = (a.t + (b.t - a.t) * w).normalized();
    Eigen::Vector3d n = a.n + (b.n - a.n) * w;
    n -= n.dot(f.t) * f.t;
    f.n = n.normalized();
    f.b = f.t.cross(f.n);
    return f;
  }

  Frame FrameAtS(double s) const {
    int i;
    double w;
    Locate(s, &i, &w);
    return FrameAt(i, w);
  }

  RadiusEval RadiusAt(int i, double w, double c1, double s1, const TimeFactors& tf) const {
    const Knot& a = knots[i];
    const Knot& b = knots[i + 1];
    const auto& g = options.geometry;
    // cos / sin of m * theta for m = 1..3 by the angle-addition recurrence.
    const double c2 = c1 * c1 - s1 * s1, s2 = 2 * s1 * c1;
    const double c3 = c2 * c1 - s2 * s1, s3 = s2 * c1 + c2 * s1;
    const double cm[4] = {1, c1, c2, c3}, sm[4] = {0, s1, s2, s3};

    double r = Lerp(a.r0, b.r0, w);
    for (int j = 0; j < kIrregularWaves; ++j) {
      const int m = irr_m[j];
      r += irr_amp[j] * (Lerp(a.irr_s[j], b.irr_s[j], w) * cm[m] +
                         Lerp(a.irr_c[j], b.irr_c[j], w) * sm[m]);
    }
    double band = 0;
    if (g.taeniae) {
      const double cos3 = c3 * Lerp(a.taenia_c3, b.taenia_c3, w) +
                          s3 * Lerp(a.taenia_s3, b.taenia_s3, w);
      band = PowInt(std::max(0.0, 0.5 * (1 + cos3)), taenia_exponent);
      r -= g.taenia_depth_cm * band;
    }
    RadiusEval out;
    if (g.fold_amplitude_cm > 0) {
      const double phase = Lerp(a.fold_phase, b.fold_phase, w) + s1 * fold_oblique_c -
                           c1 * fold_oblique_s;
      const double base = 0.5 * (1 + std::cos(phase));
      out.fold_profile = (fold_power > 0 ? PowInt(base, fold_power) : std::pow(base, g.fold_sharpness)) *
                         (1 - 0.85 * band);
      r -= Lerp(a.fold_height, b.fold_height, w) * out.fold_profile;
    }
    if (tf.deforming) {
      const auto& d = options.deformation;
      r += d.peristalsis_amplitude_cm * (Lerp(a.peri_s, b.peri_s, w) * tf.peri_cos -
                                         Lerp(a.peri_c, b.peri_c, w) * tf.peri_sin);
      for (int j = 0; j < kWallModes; ++j) {
        const int m = wall_m[j];
        r += wall_amp[j] * tf.wall[j] *
             (Lerp(a.wall_s[j], b.wall_s[j], w) * cm[m] + Lerp(a.wall_c[j], b.wall_c[j], w) * sm[m]);
      }
    }
    out.radius = r;
    return out;
  }

  TimeFactors Factors(double time_s) const {
    TimeFactors tf;
    const auto& d = options.deformation;
    if (!d.enabled) return tf;
    tf.deforming = true;
    const double phase = peri_k * d.peristalsis_speed_cm_s * time_s;
    tf.peri_cos = std::cos(phase);
    tf.peri_sin = std::sin(phase);
    for (int j = 0; j < kWallModes; ++j) tf.wall[j] = std::sin(wall_omega[j] * time_s + wall_phase[j]);
    return tf;
  }

  Eigen::Vector3d Surface(double s, double theta, const TimeFactors& tf) const {
    int i;
    double w;
    Locate(s, &i, &w);
    const Frame f = FrameAt(i, w);
    const double c1 = std::cos(theta), s1 = std::sin(theta);
    const double r = RadiusAt(i, w, c1, s1, tf).radius;
    return f.c + r * (c1 * f.n + s1 * f.b);
  }

  // Tube coordinates of x: s (Newton on (x - c(s)) . T(s) = 0 from the warm start *s), then rho
  // and (cos, sin) of theta in that normal plane. False when s leaves [0, length].
  struct TubePoint {
    int i;
    double w, rho, c1, s1;
    Eigen::Vector3d tangent;
  };
  // Centreline point and (unnormalised) interpolated tangent, the part of FrameAt Newton needs.
  void CentreTangent(int i, double w, Eigen::Vector3d* c, Eigen::Vector3d* t) const {
    const Knot& a = knots[i];
    const Knot& b = knots[i + 1];
    const double w2 = w * w, w3 = w2 * w;
    const double h00 = 2 * w3 - 3 * w2 + 1, h10 = w3 - 2 * w2 + w, h01 = -2 * w3 + 3 * w2,
                 h11 = w3 - w2;
    *c = h00 * a.c + h10 * kKnotStep * a.t + h01 * b.c + h11 * kKnotStep * b.t;
    *t = a.t + (b.t - a.t) * w;
  }

  // `tolerance` bounds the error of s (cm): loose while marching far from the wall, tight for
  // the root refinement. Newton on g(s) = (x - c(s)) . t~(s) with t~ the unnormalised lerped
  // tangent (same root as the unit tangent; |t~| = 1 - O(kappa^2 h^2)) and the approximate
  // derivative -1 + (x - c) . t~'; its contraction factor is far below 1e-2, so a step below
  // 100 x tolerance leaves an error below tolerance.
  bool Invert(const Eigen::Vector3d& x, double* s, TubePoint* p, double tolerance) const {
    double sv = *s;
    int i = 0;
    double w = 0;
    Eigen::Vector3d c, t;
    for (int it = 0; it < 30; ++it) {
      Locate(sv, &i, &w);
      CentreTangent(i, w, &c, &t);
      const Eigen::Vector3d d = x - c;
      const double dg = -1 + d.dot(knots[i].dt);
      const double step = -d.dot(t) / std::min(dg, -0.05);
      sv += step;
      if (sv < 0 || sv > length) return false;
      if (std::abs(step) < 100 * tolerance) break;
    }
    Locate(sv, &i, &w);
    const Frame f = FrameAt(i, w);
    const Eigen::Vector3d d = x - f.c;
    const double dn = d.dot(f.n), db = d.dot(f.b);
    const double rho = std::sqrt(dn * dn + db * db);
    *s = sv;
    p->i = i;
    p->w = w;
    p->rho = rho;
    p->c1 = rho > 1e-12 ? dn / rho : 1.0;
    p->s1 = rho > 1e-12 ? db / rho : 0.0;
    p->tangent = f.t;
    return true;
  }

  // ---- camera path ----
  double ArcLength(double time_s) const {
    const auto& t = options.trajectory;
    return path_start + path_sign * std::abs(t.speed_cm_s) *
                            (time_s + t.speed_variation * speed_signal.Integral(time_s));
  }

  Eigen::Matrix<double, 6, 1> Jitter(double time_s) const {
    const auto& tr = options.trajectory;
    const double x = time_s * tr.fps;
    const double f0 = std::floor(x);
    const double w = x - f0;
    Eigen::Matrix<double, 6, 1> out;
    for (int k = 0; k < 6; ++k) {
      const double scale = k < 3 ? tr.jitter_cm : tr.jitter_deg * kPi / 180;
      const auto frame = static_cast<uint64_t>(static_cast<int64_t>(f0));
      const double a = sim::HashNormal(seed, kSaltJitter, frame, static_cast<uint64_t>(k));
      const double b = sim::HashNormal(seed, kSaltJitter, frame + 1, static_cast<uint64_t>(k));
      out[k] = scale * Lerp(a, b, w);
    }
    return out;
  }

  Pose CameraPose(double time_s) const {
    const auto& tr = options.trajectory;
    const double s = ArcLength(time_s);
    const Frame f = FrameAtS(s);
    const double wt = time_s / tr.wobble_period_s;
    Eigen::Vector2d lateral(lateral_a(wt), lateral_b(wt));
    lateral *= tr.lateral_offset * safe_radius / std::sqrt(2.0);
    const Eigen::Matrix<double, 6, 1> jitter = Jitter(time_s);
    const Eigen::Vector3d position = f.c + lateral.x() * f.n + lateral.y() * f.b + jitter.head<3>();
    const Eigen::Vector3d target = FrameAtS(s + tr.look_ahead_cm).c;
    Eigen::Vector3d z = target - position;
    z = z.norm() > 1e-9 ? z.normalized() : f.t;
    Eigen::Vector3d y = f.n - f.n.dot(z) * z;
    y.normalize();
    const Eigen::Vector3d x = y.cross(z);
    Eigen::Matrix3d camera_to_world;
    camera_to_world.col(0) = x;
    camera_to_world.col(1) = y;
    camera_to_world.col(2) = z;
    const double deg = kPi / 180;
    const Eigen::Matrix3d local =
        (Eigen::AngleAxisd(tr.view_deviation_deg * deg * yaw(wt), Eigen::Vector3d::UnitY()) *
         Eigen::AngleAxisd(tr.view_deviation_deg * deg * pitch(wt), Eigen::Vector3d::UnitX()) *
         Eigen::AngleAxisd(roll0 + tr.roll_deg * deg * roll(wt), Eigen::Vector3d::UnitZ()))
            .toRotationMatrix();
    const Eigen::Vector3d jr = jitter.tail<3>();
    const Eigen::Matrix3d jitter_rotation =
        jr.norm() > 0 ? Eigen::AngleAxisd(jr.norm(), jr.normalized()).toRotationMatrix()
                      : Eigen::Matrix3d::Identity();
    const Eigen::Matrix3d r_cw = camera_to_world * local * jitter_rotation;
    Pose pose;
    pose.leftCols<3>() = r_cw.transpose();
    pose.col(3) = -r_cw.transpose() * position;
    return pose;
  }

  // ---- appearance ----
  Eigen::Vector3d Albedo(double s, double theta, double fold_profile, double* wet) const {
    const auto& a = options.appearance;
    const double rm = options.geometry.radius_mean_cm;
    const double v_cm = (theta < 0 ? theta + 2 * kPi : theta) * rm;  // around the lumen, cm
    const double circumference = 2 * kPi * rm;
    auto cells = [circumference](double scale) {
      return std::max<int64_t>(1, static_cast<int64_t>(std::lround(circumference / scale)));
    };
    // Texture coordinates in cells of each feature size; the y period wraps exactly.
    auto coords = [&](double scale, double* x, double* y, int64_t* period) {
      *period = cells(scale);
      *x = s / scale;
      *y = v_cm / circumference * static_cast<double>(*period);
    };
    double x, y;
    int64_t p;
    coords(a.color_noise_scale_cm, &x, &y, &p);
    const double n_color = sim::Fbm(Hash(kSaltColor), x, y, p, 4);
    Eigen::Vector3d albedo =
        a.base_color + (a.alternate_color - a.base_color) *
                           (a.color_noise_strength * sim::SmoothStep(0.3, 0.7, n_color));
    if (a.grain_strength > 0) {
      coords(0.08, &x, &y, &p);
      const double n_grain = sim::Fbm(Hash(kSaltGrain), x, y, p, 2);
      albedo *= 1 + a.grain_strength * (2 * n_grain - 1);
    }
    if (a.vessel_strength > 0) {
      coords(a.vessel_scale_cm, &x, &y, &p);
      const double warp = sim::Fbm(Hash(kSaltVesselWarp), x, y, p, 2);
      const double n1 = sim::Fbm(Hash(kSaltVessel), x + 0.8 * warp, y + 0.8 * warp, p, 3);
      const double ridge1 = 1 - std::abs(2 * n1 - 1);
      double line = sim::SmoothStep(1 - a.vessel_width, 1 - 0.25 * a.vessel_width, ridge1);
      coords(a.vessel_scale_cm / 2.7, &x, &y, &p);
      const double n2 = sim::Fbm(Hash(kSaltVesselFine), x + warp, y, p, 3);
      const double ridge2 = 1 - std::abs(2 * n2 - 1);
      line = std::max(line, 0.55 * sim::SmoothStep(1 - 0.7 * a.vessel_width, 1, ridge2));
      albedo += (a.vessel_color - albedo) * (a.vessel_strength * line);
    }
    if (a.fold_pallor > 0) {
      albedo += (Eigen::Vector3d(0.95, 0.85, 0.8) - albedo) * (a.fold_pallor * fold_profile);
    }
    *wet = 0;
    if (a.glint_strength > 0 && a.glint_coverage > 0) {
      coords(0.35, &x, &y, &p);
      const double n_wet = sim::Fbm(Hash(kSaltWet), x, y, p, 3);
      // Fbm is roughly bell-shaped around 0.5; this threshold covers about glint_coverage.
      const double threshold = 0.5 + 0.28 * (1 - 2 * a.glint_coverage);
      *wet = sim::SmoothStep(threshold - 0.03, threshold + 0.03, n_wet);
    }
    return albedo.cwiseMax(0.0).cwiseMin(1.0);
  }

  uint64_t Hash(uint64_t salt) const { return sim::Hash(seed, salt); }

  Mesh BuildMesh(const TimeFactors& tf, double s_begin, double s_end) const {
    const State& st = *this;
    Mesh mesh;
    s_begin = std::clamp(s_begin, 0.0, st.length);
    s_end = std::clamp(s_end, s_begin, st.length);
    const int rings = std::max(2, static_cast<int>(std::ceil((s_end - s_begin) /
                                                             st.options.mesh_spacing_cm)) + 1);
    const int m = st.options.mesh_ring_vertices;
    mesh.vertices.reserve(static_cast<size_t>(rings) * m);
    for (int k = 0; k < rings; ++k) {
      const double s = std::min(s_end, s_begin + k * st.options.mesh_spacing_cm);
      for (int j = 0; j < m; ++j) {
        mesh.vertices.push_back(st.Surface(s, 2 * kPi * j / m, tf).cast<float>());
      }
    }
    mesh.faces.reserve(static_cast<size_t>(rings - 1) * m * 2);
    for (int k = 0; k + 1 < rings; ++k) {
      for (int j = 0; j < m; ++j) {
        const int a = k * m + j, b = (k + 1) * m + j, c = k * m + (j + 1) % m,
                  e = (k + 1) * m + (j + 1) % m;
        mesh.faces.emplace_back(a, b, c);
        mesh.faces.emplace_back(c, b, e);
      }
    }
    return mesh;
  }
};

namespace {

// Per-pixel camera-frame unit ray directions (OpenCV axes) of a camera; zero where the model
// has no forward ray.
std::vector<Eigen::Vector3d> RayTable(const CameraSpec& cam) {
  std::vector<Eigen::Vector3d> rays(static_cast<size_t>(cam.width) * cam.height,
                                    Eigen::Vector3d::Zero());
  if (cam.model == CameraSpec::Model::kPinhole) {
    for (int v = 0; v < cam.height; ++v) {
      for (int u = 0; u < cam.width; ++u) {
        rays[static_cast<size_t>(v) * cam.width + u] =
            Eigen::Vector3d((u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, 1).normalized();
      }
    }
    return rays;
  }
  const geometry::ScaramuzzaParams& p = cam.scaramuzza;
  const Eigen::Matrix2d a_inv = geometry::StretchMatrix(p).inverse();
  const double rho_max = geometry::ScaramuzzaMaxRadius(p);
  for (int v = 0; v < cam.height; ++v) {
    for (int u = 0; u < cam.width; ++u) {
      const Eigen::Vector2d xy = a_inv * Eigen::Vector2d(u - p.cx, v - p.cy);
      const double rho = xy.norm();
      if (rho > rho_max) continue;
      const Eigen::Vector3d d = Eigen::Vector3d(xy.x(), xy.y(), geometry::ScaramuzzaZ(p, rho));
      const Eigen::Vector3d dir = d.normalized();
      // Rays at or beyond ~89 degrees have no meaningful camera-axis depth.
      if (dir.z() > 0.02) rays[static_cast<size_t>(v) * cam.width + u] = dir;
    }
  }
  return rays;
}

// Projects a camera-frame point; false when it has no image position.
bool ProjectPoint(const CameraSpec& cam, const Eigen::Vector3d& x, Eigen::Vector2d* uv) {
  if (cam.model == CameraSpec::Model::kPinhole) {
    if (x.z() <= 1e-9) return false;
    *uv = Eigen::Vector2d(cam.fx * x.x() / x.z() + cam.cx, cam.fy * x.y() / x.z() + cam.cy);
    return true;
  }
  const auto p = geometry::ScaramuzzaProjectScalar(cam.scaramuzza, x);
  if (!p) return false;
  *uv = *p;
  return true;
}

struct PixelSample {
  Eigen::Vector3f linear{0, 0, 0};
  Eigen::Vector3f world{0, 0, 0};
  bool hit = false;
};

Eigen::Vector3f Bilinear(const std::vector<PixelSample>& img, int w, int h, double u, double v) {
  u = std::clamp(u, 0.0, w - 1.0);
  v = std::clamp(v, 0.0, h - 1.0);
  const int u0 = std::min(static_cast<int>(u), w - 2);
  const int v0 = std::min(static_cast<int>(v), h - 2);
  const int u1 = std::min(u0 + 1, w - 1), v1 = std::min(v0 + 1, h - 1);
  const float a = static_cast<float>(u - u0), b = static_cast<float>(v - v0);
  const auto& p00 = img[static_cast<size_t>(v0) * w + u0].linear;
  const auto& p10 = img[static_cast<size_t>(v0) * w + u1].linear;
  const auto& p01 = img[static_cast<size_t>(v1) * w + u0].linear;
  const auto& p11 = img[static_cast<size_t>(v1) * w + u1].linear;
  return (p00 * (1 - a) + p10 * a) * (1 - b) + (p01 * (1 - a) + p11 * a) * b;
}

}  // namespace

Result<ColonSimulator> ColonSimulator::Create(const SimulatorOptions& options, uint64_t seed) {
  RETURN_IF_ERROR(options.Validate());
  auto state = std::make_shared<State>();
  State& st = *state;
  st.options = options;
  st.seed = seed;
  const auto& g = options.geometry;
  sim::Rng rng(sim::Hash(seed, kSaltScene));

  // Centreline: integrate a smooth random curvature vector (|kappa| <= max) in a
  // rotation-minimising frame; the tube starts at the origin heading +z.
  const SmoothSignal k1(rng, 3, g.bend_wavelength_cm), k2(rng, 3, g.bend_wavelength_cm);
  const SmoothSignal radius_signal(rng, 2, g.radius_wavelength_cm);
  const SmoothSignal fold_warp(rng, 2, 3 * g.fold_spacing_cm);
  const SmoothSignal fold_height(rng, 2, 2 * g.fold_spacing_cm);
  const SmoothSignal taenia_twist(rng, 2, 20);
  const double taenia0 = rng.Uniform(0, 2 * kPi);
  std::array<double, kIrregularWaves> irr_k{}, irr_phase{};
  double irr_total = 0;
  for (int j = 0; j < kIrregularWaves; ++j) {
    st.irr_amp[j] = rng.Uniform(0.5, 1.0);
    irr_total += st.irr_amp[j];
    st.irr_m[j] = 1 + j % 3;
    irr_k[j] = 2 * kPi / rng.Uniform(4, 16);
    irr_phase[j] = rng.Uniform(0, 2 * kPi);
  }
  for (double& a : st.irr_amp) a *= g.wall_irregularity_cm / irr_total;
  const auto& d = options.deformation;
  std::array<double, kWallModes> wall_k{}, wall_sphase{};
  double wall_total = 0;
  for (int j = 0; j < kWallModes; ++j) {
    st.wall_amp[j] = rng.Uniform(0.5, 1.0);
    wall_total += st.wall_amp[j];
    st.wall_m[j] = 1 + j;
    wall_k[j] = 2 * kPi / rng.Uniform(5, 15);
    wall_sphase[j] = rng.Uniform(0, 2 * kPi);
    st.wall_omega[j] = 2 * kPi / (d.wall_period_s * rng.Uniform(0.7, 1.3));
    st.wall_phase[j] = rng.Uniform(0, 2 * kPi);
  }
  for (double& a : st.wall_amp) a *= d.wall_amplitude_cm / wall_total;
  st.peri_k = 2 * kPi / d.peristalsis_wavelength_cm;
  const double peri_phase = rng.Uniform(0, 2 * kPi);
  const double oblique = rng.Uniform(0.3, 0.8), oblique_angle = rng.Uniform(0, 2 * kPi);
  st.fold_oblique_c = oblique * std::cos(oblique_angle);
  st.fold_oblique_s = oblique * std::sin(oblique_angle);
  // band = ((1 + cos(3 dtheta)) / 2)^q is 1/2 at dtheta = taenia_width_deg for the real q; the
  // nearest integer keeps the evaluation to multiplications.
  const double half_width = g.taenia_width_deg * kPi / 180;
  st.taenia_exponent = std::max(
      1, static_cast<int>(std::lround(std::log(0.5) / (2 * std::log(std::cos(1.5 * half_width))))));
  if (std::abs(g.fold_sharpness - std::round(g.fold_sharpness)) < 1e-12) {
    st.fold_power = static_cast<int>(std::lround(g.fold_sharpness));
  }

  const int n = static_cast<int>(std::ceil(g.length_cm / kKnotStep)) + 1;
  st.knots.resize(n);
  st.length = (n - 1) * kKnotStep;
  Eigen::Vector3d c(0, 0, 0), t(0, 0, 1), nn(1, 0, 0);
  for (int i = 0; i < n; ++i) {
    const double s = i * kKnotStep;
    Knot& k = st.knots[i];
    k.c = c;
    k.t = t;
    k.n = nn;
    k.r0 = g.radius_mean_cm + g.radius_variation_cm * radius_signal(s);
    k.fold_phase = 2 * kPi * s / g.fold_spacing_cm + 1.2 * g.fold_irregularity * fold_warp(s);
    k.fold_height = g.fold_amplitude_cm * (1 + g.fold_irregularity * fold_height(s));
    const double ta = taenia0 + 0.4 * taenia_twist(s);
    k.taenia_c3 = std::cos(3 * ta);
    k.taenia_s3 = std::sin(3 * ta);
    for (int j = 0; j < kIrregularWaves; ++j) {
      k.irr_s[j] = std::sin(irr_k[j] * s + irr_phase[j]);
      k.irr_c[j] = std::cos(irr_k[j] * s + irr_phase[j]);
    }
    for (int j = 0; j < kWallModes; ++j) {
      k.wall_s[j] = std::sin(wall_k[j] * s + wall_sphase[j]);
      k.wall_c[j] = std::cos(wall_k[j] * s + wall_sphase[j]);
    }
    k.peri_s = std::sin(st.peri_k * s + peri_phase);
    k.peri_c = std::cos(st.peri_k * s + peri_phase);
    // Advance the frame by rotating it about T x kappa (exact for constant curvature).
    const Eigen::Vector3d b = t.cross(nn);
    const Eigen::Vector3d kappa =
        g.max_curvature_per_cm / std::sqrt(2.0) * (k1(s) * nn + k2(s) * b);
    const double angle = kappa.norm() * kKnotStep;
    const Eigen::Vector3d t_old = t;
    if (angle > 0) {
      const Eigen::Matrix3d rot =
          Eigen::AngleAxisd(angle, t.cross(kappa).normalized()).toRotationMatrix();
      t = (rot * t).normalized();
      nn = rot * nn;
      nn = (nn - nn.dot(t) * t).normalized();
    }
    c += 0.5 * kKnotStep * (t_old + t);
  }
  st.knots[n - 1].dt = Eigen::Vector3d::Zero();
  for (int i = 0; i + 1 < n; ++i) {
    st.knots[i].dt = (st.knots[i + 1].t - st.knots[i].t) / kKnotStep;
    st.max_curvature =
        std::max(st.max_curvature, (st.knots[i + 1].t - st.knots[i].t).norm() / kKnotStep);
  }

  // Lipschitz bound of f = R(s, theta, t) - rho in space: |grad f|^2 = 1 + (R_s / (1 - kappa rho
  // cos))^2 + (R_theta / rho)^2, sampled on a 0.05 cm x 4 degree grid with the local curvature,
  // evaluated at rho = 0.7 R (closer to the axis f is large and steps stay far from the wall),
  // plus the deformation's analytic slopes, with a 10 % margin.
  {
    const TimeFactors rest;
    double rs_def = 0, rt_def = 0;
    if (d.enabled) {
      rs_def += d.peristalsis_amplitude_cm * st.peri_k;
      for (int j = 0; j < kWallModes; ++j) {
        rs_def += st.wall_amp[j] * wall_k[j];
        rt_def += st.wall_amp[j] * st.wall_m[j];
      }
    }
    const double deform = d.enabled ? d.peristalsis_amplitude_cm + d.wall_amplitude_cm : 0.0;
    const double hs = 0.01, ht = 1e-3;
    double grad2_max = 1;
    auto radius = [&](double ss, double tt) {
      int i;
      double w;
      st.Locate(ss, &i, &w);
      return st.RadiusAt(i, w, std::cos(tt), std::sin(tt), rest).radius;
    };
    for (double s = hs; s < st.length - hs; s += 0.05) {
      int i;
      double w;
      st.Locate(s, &i, &w);
      const double kappa = st.knots[i].dt.norm();
      for (int a = 0; a < 90; ++a) {
        const double th = a * 2 * kPi / 90;
        const double r = radius(s, th);
        const double rs = std::abs(radius(s + hs, th) - radius(s - hs, th)) / (2 * hs) + rs_def;
        const double rt = std::abs(radius(s, th + ht) - radius(s, th - ht)) / (2 * ht) + rt_def;
        const double bend = std::max(0.2, 1 - kappa * (r + deform));
        const double rho = 0.7 * std::max(0.1, r - deform);
        grad2_max = std::max(grad2_max, 1 + std::pow(rs / bend, 2) + std::pow(rt / rho, 2));
      }
    }
    st.lipschitz = 1.1 * std::sqrt(grad2_max);
    GetLogger("simulator")->debug("lipschitz={:.3f} kappa_max={:.4f}", st.lipschitz,
                                  st.max_curvature);
  }

  // Camera path.
  const auto& tr = options.trajectory;
  st.speed_signal = SmoothSignal(rng, 3, 2 * tr.wobble_period_s);
  st.lateral_a = SmoothSignal(rng, 3, 1);
  st.lateral_b = SmoothSignal(rng, 3, 1);
  st.yaw = SmoothSignal(rng, 3, 1);
  st.pitch = SmoothSignal(rng, 3, 1);
  st.roll = SmoothSignal(rng, 3, 1.7);
  st.roll0 = rng.Uniform(0, 2 * kPi);
  st.safe_radius = options.MinRadiusBound();
  const double margin = 2 + options.MaxRadiusBound();
  st.path_sign = tr.speed_cm_s < 0 ? -1 : 1;
  // Withdrawal starts deep enough that the lumen ahead stays visible for a while.
  st.path_start = tr.speed_cm_s < 0
                      ? st.length - margin -
                            std::max(tr.look_ahead_cm, 0.5 * options.camera.max_depth_cm)
                      : margin;
  return ColonSimulator(std::move(state));
}

Result<CameraSpec> ColonSimulator::Camera(int width, int height) const {
  if (width < 8 || height < 8 || width > 4096 || height > 4096) {
    return InvalidArgumentError("image size " + std::to_string(width) + "x" +
                                std::to_string(height) + ": expected each side in [8, 4096]");
  }
  const auto& o = state_->options.camera;
  CameraSpec cam;
  cam.width = width;
  cam.height = height;
  if (o.model == SimulatorOptions::Camera::Model::kPinhole) {
    cam.model = CameraSpec::Model::kPinhole;
    cam.fx = cam.fy = 0.5 * width / std::tan(0.5 * o.hfov_deg * kPi / 180);
    cam.cx = 0.5 * (width - 1);
    cam.cy = 0.5 * (height - 1);
    return cam;
  }
  cam.model = CameraSpec::Model::kScaramuzza;
  geometry::ScaramuzzaParams p = geometry::ScaramuzzaParams::C3vdV1();
  const double src_w = static_cast<double>(p.width), src_h = static_cast<double>(p.height);
  // Pixel centres at integer coordinates: continuous position u + 0.5 scales by k.
  double kx = width / src_w, ky = height / src_h;
  double x0 = 0, y0 = 0;
  if (o.scaramuzza_fit == SimulatorOptions::Camera::Fit::kCrop) {
    const double aspect = static_cast<double>(width) / height;
    double crop_w = src_w, crop_h = src_h;
    if (aspect < src_w / src_h) {
      crop_w = src_h * aspect;
    } else {
      crop_h = src_w / aspect;
    }
    x0 = 0.5 * (src_w - crop_w);
    y0 = 0.5 * (src_h - crop_h);
    kx = ky = width / crop_w;
  }
  p.cx = kx * (p.cx - x0 + 0.5) - 0.5;
  p.cy = ky * (p.cy - y0 + 0.5) - 0.5;
  // (u - cx, v - cy) = diag(kx, ky) A (x'', y''); with x''' = ky x'' the stretch matrix is
  // diag(kx / ky, 1) A and z scales by ky: a0 ky, a2 / ky, a3 / ky^2, a4 / ky^3.
  const double r = kx / ky;
  if (p.stretch == geometry::ScaramuzzaParams::Stretch::kRenderer) {  // A = [[c, e], [d, 1]]
    p.c *= r;
    p.e *= r;
  } else {  // A = [[c, d], [e, 1]]
    p.c *= r;
    p.d *= r;
  }
  p.a0 *= ky;
  p.a1 = 0;
  p.a2 /= ky;
  p.a3 /= ky * ky;
  p.a4 /= ky * ky * ky;
  p.width = width;
  p.height = height;
  cam.scaramuzza = p;
  return cam;
}

Eigen::Vector3d ColonSimulator::SurfacePoint(double s_cm, double theta, double time_s) const {
  return state_->Surface(s_cm, theta, state_->Factors(time_s));
}

double ColonSimulator::Radius(double s_cm, double theta, double time_s) const {
  int i;
  double w;
  state_->Locate(s_cm, &i, &w);
  return state_->RadiusAt(i, w, std::cos(theta), std::sin(theta), state_->Factors(time_s)).radius;
}

Eigen::Vector3d ColonSimulator::CentrelinePoint(double s_cm) const {
  return state_->FrameAtS(s_cm).c;
}

double ColonSimulator::length_cm() const { return state_->length; }

Pose ColonSimulator::CameraPose(double time_s) const { return state_->CameraPose(time_s); }

double ColonSimulator::CameraArcLength(double time_s) const { return state_->ArcLength(time_s); }

const SimulatorOptions& ColonSimulator::options() const { return state_->options; }

uint64_t ColonSimulator::seed() const { return state_->seed; }

Mesh ColonSimulator::SurfaceMesh(double time_s, double s_begin, double s_end) const {
  return state_->BuildMesh(state_->Factors(time_s), s_begin, s_end);
}

Result<Sequence> ColonSimulator::Render(int frames, int width, int height, int first_frame) const {
  const State& st = *state_;
  const SimulatorOptions& o = st.options;
  if (frames < 1) return InvalidArgumentError("frames: expected >= 1, got " + std::to_string(frames));
  if (first_frame < 0) {
    return InvalidArgumentError("first_frame: expected >= 0, got " + std::to_string(first_frame));
  }
  ASSIGN_OR_RETURN(CameraSpec cam, Camera(width, height));
  const double fps = o.trajectory.fps;
  const double exposure = o.sensor.exposure_s;
  const double t_first = first_frame / fps - exposure;
  const double t_last = (first_frame + frames - 1) / fps + exposure;
  const double margin = 2 + o.MaxRadiusBound();
  const double s_a = st.ArcLength(t_first), s_b = st.ArcLength(t_last);
  const double s_lo = std::min(s_a, s_b), s_hi = std::max(s_a, s_b);
  if (s_lo < margin || s_hi + o.trajectory.look_ahead_cm > st.length - margin) {
    return InvalidArgumentError(
        "frames " + std::to_string(first_frame) + ".." + std::to_string(first_frame + frames - 1) +
        ": the camera path spans s = [" + Num(s_lo) + ", " + Num(s_hi) +
        "] cm but must stay within [" + Num(margin) + ", " +
        Num(st.length - margin - o.trajectory.look_ahead_cm) +
        "] cm of the lumen (raise geometry.length_cm or lower trajectory.speed_cm_s)");
  }

  const std::vector<Eigen::Vector3d> rays = RayTable(cam);
  const int threads = o.threads > 0 ? o.threads
                                    : std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
  const auto& ap = o.appearance;
  const auto& li = o.lighting;
  const double cx = 0.5 * (width - 1), cy = 0.5 * (height - 1);
  const double corner2 = cx * cx + cy * cy;
  const double max_t = o.camera.max_depth_cm;
  const double inv_gamma = 1 / li.gamma;
  // Angular size of a pixel at the image centre (radians) for the smallest march step.
  const double focal_px = cam.model == CameraSpec::Model::kPinhole ? std::max(cam.fx, cam.fy)
                                                                  : cam.scaramuzza.a0;
  const double min_step_per_cm = kMinStepPixels / focal_px;

  Sequence seq;
  seq.name = "sim-" + o.domain + "-seed" + std::to_string(st.seed) + "-f" +
             std::to_string(first_frame);
  seq.camera = cam;
  std::vector<PixelSample> samples(static_cast<size_t>(width) * height);

  for (int fi = 0; fi < frames; ++fi) {
    const int frame = first_frame + fi;
    const double time = frame / fps;
    const TimeFactors tf = st.Factors(time);
    const Pose pose = st.CameraPose(time);
    const Eigen::Matrix3d r_wc = pose.leftCols<3>();
    const Eigen::Matrix3d r_cw = r_wc.transpose();
    const Eigen::Vector3d origin = -r_cw * pose.col(3);
    double s_cam = st.ArcLength(time);
    {
      State::TubePoint tp;
      const bool inside = st.Invert(origin, &s_cam, &tp, 1e-12);
      COLON3R_CHECK(inside && tp.rho < st.RadiusAt(tp.i, tp.w, tp.c1, tp.s1, tf).radius)
          << "camera left the lumen at t=" << time;
    }

    cv::Mat depth(height, width, CV_32FC1, cv::Scalar(0));
    cv::Mat normals(height, width, CV_32FC3, cv::Scalar(0, 0, 0));
    cv::Mat valid(height, width, CV_8UC1, cv::Scalar(0));
    cv::Mat specular(height, width, CV_8UC1, cv::Scalar(0));

    std::vector<int64_t> row_evals(height, 0);
    ParallelRows(height, threads, [&](int v) {
      int64_t& evals = row_evals[v];
      float* depth_row = depth.ptr<float>(v);
      cv::Vec3f* normal_row = normals.ptr<cv::Vec3f>(v);
      uint8_t* valid_row = valid.ptr<uint8_t>(v);
      uint8_t* spec_row = specular.ptr<uint8_t>(v);
      for (int u = 0; u < width; ++u) {
        PixelSample& px = samples[static_cast<size_t>(v) * width + u];
        px = PixelSample();
        const Eigen::Vector3d& dc = rays[static_cast<size_t>(v) * width + u];
        if (dc.z() <= 0) continue;
        const Eigen::Vector3d dir = r_cw * dc;
        // March f(t) = R - rho from the near plane; f > 0 inside the lumen.
        auto eval = [&](double t, double* s, State::TubePoint* tp, RadiusEval* re,
                        double tolerance) {
          ++evals;
          if (!st.Invert(origin + t * dir, s, tp, tolerance)) return false;
          *re = st.RadiusAt(tp->i, tp->w, tp->c1, tp->s1, tf);
          return true;
        };
        double s = s_cam;
        State::TubePoint tp;
        RadiusEval re;
        double t = o.camera.near_cm;
        if (!eval(t, &s, &tp, &re, kMarchTolerance)) continue;
        double f = re.radius - tp.rho;
        if (f <= 0) continue;
        bool hit = false;
        // Over-relaxed sphere tracing (Keinert et al. 2014): steps of omega f / L are accepted
        // only when the spheres of radius f / L at both ends overlap, so nothing between them
        // is skipped; after the first failure the plain (safe) step is used.
        double omega = kOverRelaxation;
        for (int it = 0; it < 1000 && !hit; ++it) {
          const double safe = f / st.lipschitz;
          const double step = std::max(omega * safe, std::max(kMinStep, min_step_per_cm * t));
          const double tn = t + step;
          if (tn > max_t) break;
          // Warm start: the ray's advance projected on the local tangent.
          double sn = s + (tn - t) * dir.dot(tp.tangent);
          State::TubePoint tpn;
          RadiusEval ren;
          if (!eval(tn, &sn, &tpn, &ren, kMarchTolerance)) break;
          const double fn = ren.radius - tpn.rho;
          if (omega > 1 && step > safe && (fn <= 0 || fn / st.lipschitz + safe < step)) {
            omega = 1;
            continue;
          }
          if (fn > 0) {
            t = tn;
            f = fn;
            s = sn;
            tp = tpn;
            continue;
          }
          // Bracketed root in [t, tn] (Illinois regula falsi, bisection fallback).
          double a = t, fa = f, b = tn, fb = fn, sa = s;
          int side = 0;
          for (int k = 0; k < 100; ++k) {
            double m = (a * fb - b * fa) / (fb - fa);
            if (!(m > a && m < b)) m = 0.5 * (a + b);
            double sm = sa;
            State::TubePoint tpm;
            RadiusEval rem;
            if (!eval(m, &sm, &tpm, &rem, 1e-13)) break;
            const double fm = rem.radius - tpm.rho;
            t = m;
            s = sm;
            tp = tpm;
            re = rem;
            if (std::abs(fm) < kRootTolerance || b - a < 1e-12) break;
            if (fm > 0) {
              a = m;
              fa = fm;
              sa = sm;
              if (side == 1) fb *= 0.5;
              side = 1;
            } else {
              b = m;
              fb = fm;
              if (side == -1) fa *= 0.5;
              side = -1;
            }
          }
          hit = true;
        }
        if (!hit) continue;
        const Eigen::Vector3d x = origin + t * dir;
        const double theta = std::atan2(tp.s1, tp.c1);
        // Geometric normal from the surface's parametric partials; it points into the lumen.
        const double hs = 2e-3, ht = 2e-3;
        const Eigen::Vector3d ds_vec =
            st.Surface(s + hs, theta, tf) - st.Surface(s - hs, theta, tf);
        const Eigen::Vector3d dt_vec =
            st.Surface(s, theta + ht, tf) - st.Surface(s, theta - ht, tf);
        Eigen::Vector3d nw = ds_vec.cross(dt_vec).normalized();
        const Frame fr = st.FrameAt(tp.i, tp.w);
        if (nw.dot(fr.c - x) < 0) nw = -nw;
        const Eigen::Vector3d nc = r_wc * nw;

        double wet = 0;
        const Eigen::Vector3d albedo = st.Albedo(s, theta, re.fold_profile, &wet);
        const double cosi = std::max(0.0, -nw.dot(dir));
        const double irradiance = li.light_intensity / (t * t);
        const double spec = irradiance * (ap.specular_strength * std::pow(cosi, ap.shininess) +
                                          ap.glint_strength * wet * std::pow(cosi, ap.glint_shininess));
        const double du = u - cx, dv = v - cy;
        const double vignette = 1 - li.vignetting * (du * du + dv * dv) / corner2;
        const Eigen::Vector3d lin =
            vignette * (albedo * (irradiance * cosi + li.ambient) + Eigen::Vector3d::Constant(spec));
        px.linear = lin.cast<float>();
        px.world = x.cast<float>();
        px.hit = true;
        depth_row[u] = static_cast<float>(t * dc.z());
        normal_row[u] = cv::Vec3f(static_cast<float>(nc.x()), static_cast<float>(nc.y()),
                                  static_cast<float>(nc.z()));
        valid_row[u] = 255;
        const double value = std::min(1.0, lin.maxCoeff());
        if (vignette * spec >= li.specular_mask_fraction * value && value > 0.5) spec_row[u] = 255;
      }
    });

    if (auto log = GetLogger("simulator"); log->should_log(spdlog::level::debug)) {
      int64_t total = 0;
      for (int64_t e : row_evals) total += e;
      log->debug("frame={} evaluations/pixel={:.1f}", frame,
                 static_cast<double>(total) / (static_cast<double>(width) * height));
    }
    // Motion blur: average the sharp image along each pixel's image motion during the exposure.
    std::vector<Pose> blur_poses;
    const int n_blur = exposure > 0 ? o.sensor.blur_samples : 1;
    if (n_blur > 1) {
      for (int j = 0; j < n_blur; ++j) {
        blur_poses.push_back(st.CameraPose(time + exposure * (j / (n_blur - 1.0) - 0.5)));
      }
    }
    cv::Mat rgb(height, width, CV_8UC3);
    ParallelRows(height, threads, [&](int v) {
      cv::Vec3b* out = rgb.ptr<cv::Vec3b>(v);
      for (int u = 0; u < width; ++u) {
        const PixelSample& px = samples[static_cast<size_t>(v) * width + u];
        Eigen::Vector3f lin = px.linear;
        if (n_blur > 1 && px.hit) {
          Eigen::Vector3f acc(0, 0, 0);
          const Eigen::Vector3d xw = px.world.cast<double>();
          for (const Pose& p : blur_poses) {
            Eigen::Vector2d uv;
            if (ProjectPoint(cam, p.leftCols<3>() * xw + p.col(3), &uv)) {
              acc += Bilinear(samples, width, height, 2.0 * u - uv.x(), 2.0 * v - uv.y());
            } else {
              acc += px.linear;
            }
          }
          lin = acc / static_cast<float>(n_blur);
        }
        const uint64_t pixel = static_cast<uint64_t>(v) * width + u;
        for (int ch = 0; ch < 3; ++ch) {
          double value = std::max(0.0, static_cast<double>(lin[ch]));
          const double sigma =
              std::sqrt(o.sensor.read_noise * o.sensor.read_noise + o.sensor.shot_noise * value);
          value += sigma * sim::HashNormal(sim::Hash(st.seed, kSaltSensor),
                                           static_cast<uint64_t>(frame), pixel,
                                           static_cast<uint64_t>(ch));
          value = std::clamp(value, 0.0, 1.0);
          out[u][ch] = static_cast<uint8_t>(std::lround(255 * std::pow(value, inv_gamma)));
        }
      }
    });

    seq.rgb.push_back(rgb);
    seq.timestamps_s.push_back(time);
    seq.depth_cm.push_back(depth);
    seq.world_to_camera.push_back(pose);
    seq.normals.push_back(normals);
    seq.valid.push_back(valid);
    seq.specular.push_back(specular);
  }
  seq.mesh = st.BuildMesh(TimeFactors(), s_lo - margin, s_hi + max_t + margin);
  return seq;
}

}  // namespace colon3r::data
