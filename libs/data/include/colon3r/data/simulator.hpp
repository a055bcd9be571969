// The procedural colon simulator: the project's embedded data (no dataset download needed).
//
// Scene. A tubular lumen around a smooth random centreline c(s) (s = arc length, cm) with a
// rotation-minimising frame (T, N, B). The wall is the generalised cylinder
//   S(s, theta, t) = c(s) + R(s, theta, t) (cos(theta) N(s) + sin(theta) B(s)),
// whose radius R is a slow random variation around radius_mean_cm, minus haustral folds
// (periodic, slightly oblique ridges), minus three taeniae (longitudinal bands 120 degrees apart),
// plus a low-frequency irregularity and, when deformation is enabled, a peristaltic travelling
// wave and slow standing wall modes (time t in seconds). Albedo is procedural noise in (s, theta)
// (mucosa colour, grain, vessels, wet patches); lighting is a point light at the camera centre with
// inverse-square fall-off, Lambert + Blinn-Phong (+ sharp glints), vignetting, gamma and sensor
// noise (read + shot), and for exposure_s > 0 a motion blur along each pixel's image motion.
//
// Rendering casts one ray per pixel centre through the camera model (pinhole or Scaramuzza) and
// finds the first root of R(s, theta, t) - rho along it in the tube's (s, theta, rho) frame
// (Lipschitz-bounded marching, then bracketed refinement to |R - rho| < 1e-8 cm), so depth is
// exact to S at the frame's time. Rows are spread over std::thread workers; every pixel (noise
// included) is a pure function of (seed, frame, pixel), so the output is byte-identical for any
// thread count.
//
// Conventions as everywhere in Colon3R (see sequence.hpp): world units cm, poses world-to-camera
// with OpenCV camera axes, depth = camera-axis z, pixel (u, v) = (column, row) with the centre of
// pixel (0, 0) at (0, 0).
#pragma once

#include <Eigen/Core>

#include <cstdint>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "colon3r/core/config.hpp"
#include "colon3r/core/status.hpp"
#include "colon3r/data/sequence.hpp"

namespace colon3r::config {
class SimulatorConfig;
}  // namespace colon3r::config

namespace colon3r::data {

// Every parameter of the simulator; field names and meanings are those of
// colon3r.config.SimulatorConfig (idl/simulator_config.proto), where each is documented with its
// default. Colours are linear RGB in [0, 1].
struct SimulatorOptions {
  std::string domain = "custom";

  struct Geometry {
    double length_cm = 40;
    double radius_mean_cm = 2.2;
    double radius_variation_cm = 0.5;
    double radius_wavelength_cm = 12;
    double max_curvature_per_cm = 0.12;
    double bend_wavelength_cm = 14;
    double fold_amplitude_cm = 0.35;
    double fold_spacing_cm = 2.6;
    double fold_sharpness = 4;
    double fold_irregularity = 0.3;
    bool taeniae = true;
    double taenia_depth_cm = 0.2;
    double taenia_width_deg = 18;
    double wall_irregularity_cm = 0.08;
  } geometry;

  struct Appearance {
    Eigen::Vector3d base_color{0.8, 0.4, 0.35};
    Eigen::Vector3d alternate_color{0.8, 0.4, 0.35};
    double color_noise_scale_cm = 0.8;
    double color_noise_strength = 0.5;
    double grain_strength = 0.05;
    Eigen::Vector3d vessel_color{0.8, 0.4, 0.35};
    double vessel_strength = 0;
    double vessel_scale_cm = 1.2;
    double vessel_width = 0.05;
    double specular_strength = 0.15;
    double shininess = 30;
    double glint_strength = 0;
    double glint_coverage = 0;
    double glint_shininess = 400;
    double fold_pallor = 0.1;
  } appearance;

  struct Lighting {
    double light_intensity = 5;
    double ambient = 0.01;
    double vignetting = 0.3;
    double gamma = 2.2;
    double specular_mask_fraction = 0.5;
  } lighting;

  struct Sensor {
    double read_noise = 0.004;
    double shot_noise = 0.0005;
    double exposure_s = 0;
    int blur_samples = 5;
  } sensor;

  struct Trajectory {
    double fps = 30;
    double speed_cm_s = 1.5;
    double speed_variation = 0.3;
    double lateral_offset = 0.3;
    double look_ahead_cm = 4;
    double view_deviation_deg = 12;
    double roll_deg = 30;
    double wobble_period_s = 3;
    double jitter_cm = 0.01;
    double jitter_deg = 0.2;
  } trajectory;

  struct Deformation {
    bool enabled = false;
    double peristalsis_amplitude_cm = 0.15;
    double peristalsis_wavelength_cm = 9;
    double peristalsis_speed_cm_s = 1.5;
    double wall_amplitude_cm = 0.1;
    double wall_period_s = 4;
  } deformation;

  struct Camera {
    enum class Model { kPinhole, kScaramuzzaC3vdV1 };
    Model model = Model::kPinhole;
    double hfov_deg = 92.4;
    enum class Fit { kCrop, kStretch };
    Fit scaramuzza_fit = Fit::kCrop;
    double near_cm = 0.05;
    double max_depth_cm = 20;
  } camera;

  double mesh_spacing_cm = 0.1;
  int mesh_ring_vertices = 96;
  int threads = 0;  // 0 = std::thread::hardware_concurrency(); the output does not depend on it

  // The options a parsed configuration describes (proto defaults for unset fields).
  static SimulatorOptions FromConfig(const config::SimulatorConfig& config);

  // Every violated constraint, each naming the field by its configuration path
  // ("geometry.fold_amplitude_cm") and the constraint; empty when valid.
  std::vector<FieldViolation> Violations() const;
  // InvalidArgument "<field> = <value>: <constraint>" for the first violation, else OK.
  Status Validate() const;

  // Smallest wall radius the parameters allow anywhere (cm); the camera stays well inside it.
  double MinRadiusBound() const;
  // Largest wall radius the parameters allow anywhere (cm).
  double MaxRadiusBound() const;
};

// The domains shipped as presets in configs/simulator/: "phantom", "synthetic", "invivo".
std::vector<std::string> SimulatorDomains();

// Directory holding the presets: $COLON3R_CONFIG_DIR/simulator when that variable is set, else
// <source tree>/configs/simulator.
std::string SimulatorPresetDir();

// Options from a domain name (-> SimulatorPresetDir()/<domain>.pbtxt) or a path to a text-format
// colon3r.config.SimulatorConfig (anything containing '/' or ending in ".pbtxt"). Errors:
// NotFound for an unknown domain (listing the known ones) or a missing file; InvalidArgument
// "<file>:<line>:<col>: ..." for a syntax error or unknown field and "<file>:<line>: <field> =
// <value>: <constraint>" for a violated constraint.
Result<SimulatorOptions> LoadSimulatorPreset(const std::string& domain_or_path);

// Parses and validates configuration text (named `file` in messages).
Result<SimulatorOptions> ParseSimulatorOptions(std::string_view text, const std::string& file);

// A simulated colon (lumen + camera path) fixed by (options, seed). Cheap to copy (shared,
// immutable state); every const method is thread-safe.
class ColonSimulator {
 public:
  // InvalidArgument when the options are invalid (naming the field).
  static Result<ColonSimulator> Create(const SimulatorOptions& options, uint64_t seed);

  // Renders frames first_frame .. first_frame + frames - 1 of the camera path (frame i at time
  // i / fps) at width x height pixels. The sequence holds rgb (CV_8UC3, RGB), timestamps_s,
  // depth_cm (CV_32FC1, 0 = invalid), world_to_camera, normals (CV_32FC3, camera frame, unit,
  // facing the camera; 0 where invalid), valid and specular (CV_8UC1, 255 = set) per frame, the
  // camera and the rest-state surface mesh (the surface itself for rigid domains). All ground
  // truth is of the surface at the frame's time; motion blur only affects rgb. InvalidArgument
  // for frames < 1, first_frame < 0, a size outside [8, 4096] or a camera path leaving the
  // lumen's usable length.
  Result<Sequence> Render(int frames, int width, int height, int first_frame = 0) const;

  // The camera model used at width x height (pinhole from hfov_deg, or C3VD v1 Scaramuzza fitted
  // to the size).
  Result<CameraSpec> Camera(int width, int height) const;

  // Wall point S(s, theta, t) in world coordinates (cm); s in [0, length_cm()], theta radians.
  Eigen::Vector3d SurfacePoint(double s_cm, double theta, double time_s) const;
  // Wall radius R(s, theta, t) (cm).
  double Radius(double s_cm, double theta, double time_s) const;
  // Centreline point c(s) (cm).
  Eigen::Vector3d CentrelinePoint(double s_cm) const;
  double length_cm() const;

  // World-to-camera pose at time t (continuous; frame i is at t = i / fps) and the camera's
  // arc-length position along the centreline.
  Pose CameraPose(double time_s) const;
  double CameraArcLength(double time_s) const;

  // The wall at time t as a triangle mesh: rings every mesh_spacing_cm over [s_begin, s_end]
  // (clamped to the lumen) of mesh_ring_vertices vertices each; faces wind so that their normals
  // point into the lumen.
  Mesh SurfaceMesh(double time_s, double s_begin, double s_end) const;

  const SimulatorOptions& options() const;
  uint64_t seed() const;

 private:
  struct State;
  explicit ColonSimulator(std::shared_ptr<const State> state) : state_(std::move(state)) {}
  std::shared_ptr<const State> state_;
};

}  // namespace colon3r::data
