// SimulatorOptions: conversion from colon3r.config.SimulatorConfig, validation, preset lookup.
#include <cmath>
#include <cstdlib>
#include <sstream>

#include "colon3r/data/simulator.hpp"
#include "colon3r/idl/simulator_config.pb.h"

namespace colon3r::data {
namespace {

Eigen::Vector3d ToColor(const config::SimColor& c) { return {c.r(), c.g(), c.b()}; }

std::string Num(double v) {
  std::ostringstream os;
  os << v;
  return os.str();
}

bool InUnit(const Eigen::Vector3d& c) {
  return c.allFinite() && c.minCoeff() >= 0 && c.maxCoeff() <= 1;
}

// The value of a violated field, for Validate()'s message (configuration paths as in the proto).
std::string FieldValue(const SimulatorOptions& o, const std::string& field) {
  const auto& g = o.geometry;
  const auto& a = o.appearance;
  const auto& l = o.lighting;
  const auto& s = o.sensor;
  const auto& t = o.trajectory;
  const auto& d = o.deformation;
  const auto& c = o.camera;
  const std::pair<const char*, double> values[] = {
      {"geometry.length_cm", g.length_cm},
      {"geometry.radius_mean_cm", g.radius_mean_cm},
      {"geometry.radius_variation_cm", g.radius_variation_cm},
      {"geometry.radius_wavelength_cm", g.radius_wavelength_cm},
      {"geometry.max_curvature_per_cm", g.max_curvature_per_cm},
      {"geometry.bend_wavelength_cm", g.bend_wavelength_cm},
      {"geometry.fold_amplitude_cm", g.fold_amplitude_cm},
      {"geometry.fold_spacing_cm", g.fold_spacing_cm},
      {"geometry.fold_sharpness", g.fold_sharpness},
      {"geometry.fold_irregularity", g.fold_irregularity},
      {"geometry.taenia_depth_cm", g.taenia_depth_cm},
      {"geometry.taenia_width_deg", g.taenia_width_deg},
      {"geometry.wall_irregularity_cm", g.wall_irregularity_cm},
      {"appearance.color_noise_scale_cm", a.color_noise_scale_cm},
      {"appearance.color_noise_strength", a.color_noise_strength},
      {"appearance.grain_strength", a.grain_strength},
      {"appearance.vessel_strength", a.vessel_strength},
      {"appearance.vessel_scale_cm", a.vessel_scale_cm},
      {"appearance.vessel_width", a.vessel_width},
      {"appearance.specular_strength", a.specular_strength},
      {"appearance.shininess", a.shininess},
      {"appearance.glint_strength", a.glint_strength},
      {"appearance.glint_coverage", a.glint_coverage},
      {"appearance.glint_shininess", a.glint_shininess},
      {"appearance.fold_pallor", a.fold_pallor},
      {"lighting.light_intensity", l.light_intensity},
      {"lighting.ambient", l.ambient},
      {"lighting.vignetting", l.vignetting},
      {"lighting.gamma", l.gamma},
      {"lighting.specular_mask_fraction", l.specular_mask_fraction},
      {"sensor.read_noise", s.read_noise},
      {"sensor.shot_noise", s.shot_noise},
      {"sensor.exposure_s", s.exposure_s},
      {"sensor.blur_samples", s.blur_samples},
      {"trajectory.fps", t.fps},
      {"trajectory.speed_cm_s", t.speed_cm_s},
      {"trajectory.speed_variation", t.speed_variation},
      {"trajectory.lateral_offset", t.lateral_offset},
      {"trajectory.look_ahead_cm", t.look_ahead_cm},
      {"trajectory.view_deviation_deg", t.view_deviation_deg},
      {"trajectory.roll_deg", t.roll_deg},
      {"trajectory.wobble_period_s", t.wobble_period_s},
      {"trajectory.jitter_cm", t.jitter_cm},
      {"trajectory.jitter_deg", t.jitter_deg},
      {"deformation.peristalsis_amplitude_cm", d.peristalsis_amplitude_cm},
      {"deformation.peristalsis_wavelength_cm", d.peristalsis_wavelength_cm},
      {"deformation.peristalsis_speed_cm_s", d.peristalsis_speed_cm_s},
      {"deformation.wall_amplitude_cm", d.wall_amplitude_cm},
      {"deformation.wall_period_s", d.wall_period_s},
      {"camera.hfov_deg", c.hfov_deg},
      {"camera.near_cm", c.near_cm},
      {"camera.max_depth_cm", c.max_depth_cm},
      {"mesh_spacing_cm", o.mesh_spacing_cm},
      {"mesh_ring_vertices", o.mesh_ring_vertices},
      {"threads", o.threads},
  };
  for (const auto& [name, value] : values) {
    if (field == name) return Num(value);
  }
  return "";
}

}  // namespace

SimulatorOptions SimulatorOptions::FromConfig(const config::SimulatorConfig& c) {
  SimulatorOptions o;
  o.domain = c.domain();
  const auto& g = c.geometry();
  o.geometry = {g.length_cm(),          g.radius_mean_cm(),       g.radius_variation_cm(),
                g.radius_wavelength_cm(), g.max_curvature_per_cm(), g.bend_wavelength_cm(),
                g.fold_amplitude_cm(),  g.fold_spacing_cm(),      g.fold_sharpness(),
                g.fold_irregularity(),  g.taeniae(),              g.taenia_depth_cm(),
                g.taenia_width_deg(),   g.wall_irregularity_cm()};
  const auto& a = c.appearance();
  o.appearance.base_color = ToColor(a.base_color());
  o.appearance.alternate_color = ToColor(a.alternate_color());
  o.appearance.color_noise_scale_cm = a.color_noise_scale_cm();
  o.appearance.color_noise_strength = a.color_noise_strength();
  o.appearance.grain_strength = a.grain_strength();
  o.appearance.vessel_color = ToColor(a.vessel_color());
  o.appearance.vessel_strength = a.vessel_strength();
  o.appearance.vessel_scale_cm = a.vessel_scale_cm();
  o.appearance.vessel_width = a.vessel_width();
  o.appearance.specular_strength = a.specular_strength();
  o.appearance.shininess = a.shininess();
  o.appearance.glint_strength = a.glint_strength();
  o.appearance.glint_coverage = a.glint_coverage();
  o.appearance.glint_shininess = a.glint_shininess();
  o.appearance.fold_pallor = a.fold_pallor();
  const auto& l = c.lighting();
  o.lighting = {l.light_intensity(), l.ambient(), l.vignetting(), l.gamma(),
                l.specular_mask_fraction()};
  const auto& s = c.sensor();
  o.sensor = {s.read_noise(), s.shot_noise(), s.exposure_s(), s.blur_samples()};
  const auto& t = c.trajectory();
  o.trajectory = {t.fps(),          t.speed_cm_s(),         t.speed_variation(),
                  t.lateral_offset(), t.look_ahead_cm(),    t.view_deviation_deg(),
                  t.roll_deg(),     t.wobble_period_s(),    t.jitter_cm(),
                  t.jitter_deg()};
  const auto& d = c.deformation();
  o.deformation = {d.enabled(),
                   d.peristalsis_amplitude_cm(),
                   d.peristalsis_wavelength_cm(),
                   d.peristalsis_speed_cm_s(),
                   d.wall_amplitude_cm(),
                   d.wall_period_s()};
  const auto& cam = c.camera();
  o.camera.model = cam.model() == config::SimCameraConfig::SCARAMUZZA_C3VD_V1
                       ? Camera::Model::kScaramuzzaC3vdV1
                       : Camera::Model::kPinhole;
  o.camera.hfov_deg = cam.hfov_deg();
  o.camera.scaramuzza_fit =
      cam.scaramuzza_fit() == config::SimCameraConfig::STRETCH ? Camera::Fit::kStretch
                                                               : Camera::Fit::kCrop;
  o.camera.near_cm = cam.near_cm();
  o.camera.max_depth_cm = cam.max_depth_cm();
  o.mesh_spacing_cm = c.mesh_spacing_cm();
  o.mesh_ring_vertices = c.mesh_ring_vertices();
  o.threads = c.threads();
  return o;
}

double SimulatorOptions::MinRadiusBound() const {
  const auto& g = geometry;
  double r = g.radius_mean_cm - g.radius_variation_cm -
             g.fold_amplitude_cm * (1 + g.fold_irregularity) - g.wall_irregularity_cm;
  if (g.taeniae) r -= g.taenia_depth_cm;
  if (deformation.enabled) {
    r -= deformation.peristalsis_amplitude_cm + deformation.wall_amplitude_cm;
  }
  return r;
}

double SimulatorOptions::MaxRadiusBound() const {
  double r = geometry.radius_mean_cm + geometry.radius_variation_cm +
             geometry.wall_irregularity_cm;
  if (deformation.enabled) {
    r += deformation.peristalsis_amplitude_cm + deformation.wall_amplitude_cm;
  }
  return r;
}

std::vector<FieldViolation> SimulatorOptions::Violations() const {
  std::vector<FieldViolation> v;
  auto require = [&v](bool ok, const char* field, const std::string& problem) {
    if (!ok) v.push_back({field, problem});
  };
  const auto& g = geometry;
  require(g.length_cm >= 10 && g.length_cm <= 1000, "geometry.length_cm", "must be in [10, 1000]");
  require(g.radius_mean_cm > 0, "geometry.radius_mean_cm", "must be > 0");
  require(g.radius_variation_cm >= 0, "geometry.radius_variation_cm", "must be >= 0");
  require(g.radius_wavelength_cm > 0, "geometry.radius_wavelength_cm", "must be > 0");
  require(g.max_curvature_per_cm >= 0 && g.max_curvature_per_cm * MaxRadiusBound() < 0.8,
          "geometry.max_curvature_per_cm",
          "must be >= 0 and < 0.8 / (largest radius " + Num(MaxRadiusBound()) +
              " cm) so that the tube does not fold onto itself");
  require(g.bend_wavelength_cm > 0, "geometry.bend_wavelength_cm", "must be > 0");
  require(g.fold_amplitude_cm >= 0, "geometry.fold_amplitude_cm", "must be >= 0");
  require(g.fold_spacing_cm >= 0.5, "geometry.fold_spacing_cm", "must be >= 0.5");
  require(g.fold_sharpness >= 1 && g.fold_sharpness <= 32, "geometry.fold_sharpness",
          "must be in [1, 32]");
  require(g.fold_irregularity >= 0 && g.fold_irregularity < 1, "geometry.fold_irregularity",
          "must be in [0, 1)");
  require(g.taenia_depth_cm >= 0, "geometry.taenia_depth_cm", "must be >= 0");
  require(g.taenia_width_deg > 0 && g.taenia_width_deg <= 50, "geometry.taenia_width_deg",
          "must be in (0, 50]");
  require(g.wall_irregularity_cm >= 0, "geometry.wall_irregularity_cm", "must be >= 0");
  require(MinRadiusBound() >= 0.5, "geometry.radius_mean_cm",
          "leaves a smallest possible radius of " + Num(MinRadiusBound()) +
              " cm after variation, folds, taeniae, irregularity and deformation; must be >= 0.5");

  const auto& a = appearance;
  require(InUnit(a.base_color), "appearance.base_color", "channels must be in [0, 1]");
  require(InUnit(a.alternate_color), "appearance.alternate_color", "channels must be in [0, 1]");
  require(InUnit(a.vessel_color), "appearance.vessel_color", "channels must be in [0, 1]");
  require(a.color_noise_scale_cm > 0, "appearance.color_noise_scale_cm", "must be > 0");
  require(a.color_noise_strength >= 0 && a.color_noise_strength <= 1,
          "appearance.color_noise_strength", "must be in [0, 1]");
  require(a.grain_strength >= 0 && a.grain_strength <= 1, "appearance.grain_strength",
          "must be in [0, 1]");
  require(a.vessel_strength >= 0 && a.vessel_strength <= 1, "appearance.vessel_strength",
          "must be in [0, 1]");
  require(a.vessel_scale_cm > 0, "appearance.vessel_scale_cm", "must be > 0");
  require(a.vessel_width > 0 && a.vessel_width < 1, "appearance.vessel_width", "must be in (0, 1)");
  require(a.specular_strength >= 0, "appearance.specular_strength", "must be >= 0");
  require(a.shininess >= 1, "appearance.shininess", "must be >= 1");
  require(a.glint_strength >= 0, "appearance.glint_strength", "must be >= 0");
  require(a.glint_coverage >= 0 && a.glint_coverage <= 1, "appearance.glint_coverage",
          "must be in [0, 1]");
  require(a.glint_shininess >= 1, "appearance.glint_shininess", "must be >= 1");
  require(a.fold_pallor >= 0 && a.fold_pallor <= 1, "appearance.fold_pallor", "must be in [0, 1]");

  const auto& l = lighting;
  require(l.light_intensity > 0, "lighting.light_intensity", "must be > 0");
  require(l.ambient >= 0, "lighting.ambient", "must be >= 0");
  require(l.vignetting >= 0 && l.vignetting < 1, "lighting.vignetting", "must be in [0, 1)");
  require(l.gamma >= 1 && l.gamma <= 3, "lighting.gamma", "must be in [1, 3]");
  require(l.specular_mask_fraction > 0 && l.specular_mask_fraction <= 1,
          "lighting.specular_mask_fraction", "must be in (0, 1]");

  const auto& s = sensor;
  require(s.read_noise >= 0 && s.read_noise < 0.5, "sensor.read_noise", "must be in [0, 0.5)");
  require(s.shot_noise >= 0 && s.shot_noise < 0.5, "sensor.shot_noise", "must be in [0, 0.5)");
  require(s.exposure_s >= 0 && s.exposure_s * trajectory.fps <= 1, "sensor.exposure_s",
          "must be in [0, 1 / trajectory.fps]");
  require(s.blur_samples >= 1 && s.blur_samples <= 64, "sensor.blur_samples", "must be in [1, 64]");

  const auto& t = trajectory;
  require(t.fps > 0, "trajectory.fps", "must be > 0");
  require(std::isfinite(t.speed_cm_s) && std::abs(t.speed_cm_s) <= 50, "trajectory.speed_cm_s",
          "must be in [-50, 50]");
  require(t.speed_variation >= 0 && t.speed_variation < 1, "trajectory.speed_variation",
          "must be in [0, 1)");
  require(t.lateral_offset >= 0 && t.lateral_offset <= 0.6, "trajectory.lateral_offset",
          "must be in [0, 0.6] (fraction of the smallest radius)");
  require(t.look_ahead_cm >= 0.5, "trajectory.look_ahead_cm", "must be >= 0.5");
  require(t.view_deviation_deg >= 0 && t.view_deviation_deg <= 60,
          "trajectory.view_deviation_deg", "must be in [0, 60]");
  require(t.roll_deg >= 0 && t.roll_deg <= 180, "trajectory.roll_deg", "must be in [0, 180]");
  require(t.wobble_period_s > 0, "trajectory.wobble_period_s", "must be > 0");
  require(t.jitter_cm >= 0 && t.jitter_cm <= 0.1, "trajectory.jitter_cm", "must be in [0, 0.1]");
  require(t.jitter_deg >= 0 && t.jitter_deg <= 5, "trajectory.jitter_deg", "must be in [0, 5]");

  const auto& d = deformation;
  require(d.peristalsis_amplitude_cm >= 0, "deformation.peristalsis_amplitude_cm", "must be >= 0");
  require(d.peristalsis_wavelength_cm > 0, "deformation.peristalsis_wavelength_cm", "must be > 0");
  require(std::isfinite(d.peristalsis_speed_cm_s), "deformation.peristalsis_speed_cm_s",
          "must be finite");
  require(d.wall_amplitude_cm >= 0, "deformation.wall_amplitude_cm", "must be >= 0");
  require(d.wall_period_s > 0, "deformation.wall_period_s", "must be > 0");

  const auto& c = camera;
  require(c.hfov_deg > 10 && c.hfov_deg < 170, "camera.hfov_deg", "must be in (10, 170)");
  require(c.near_cm > 0, "camera.near_cm", "must be > 0");
  require(c.max_depth_cm > c.near_cm, "camera.max_depth_cm", "must be > camera.near_cm");

  require(mesh_spacing_cm >= 0.01, "mesh_spacing_cm", "must be >= 0.01");
  require(mesh_ring_vertices >= 8 && mesh_ring_vertices <= 4096, "mesh_ring_vertices",
          "must be in [8, 4096]");
  require(threads >= 0 && threads <= 256, "threads", "must be in [0, 256]");
  return v;
}

Status SimulatorOptions::Validate() const {
  const std::vector<FieldViolation> v = Violations();
  if (v.empty()) return OkStatus();
  std::string message = v.front().field;
  if (const std::string value = FieldValue(*this, v.front().field); !value.empty()) {
    message += " = " + value;
  }
  return InvalidArgumentError(message + ": " + v.front().problem);
}

std::vector<std::string> SimulatorDomains() { return {"phantom", "synthetic", "invivo"}; }

std::string SimulatorPresetDir() {
  if (const char* env = std::getenv("COLON3R_CONFIG_DIR"); env != nullptr && *env != '\0') {
    return std::string(env) + "/simulator";
  }
  return std::string(COLON3R_DEFAULT_CONFIG_DIR) + "/simulator";
}

Result<SimulatorOptions> ParseSimulatorOptions(std::string_view text, const std::string& file) {
  config::SimulatorConfig config;
  ASSIGN_OR_RETURN(TextProtoLocations locations, ParseTextProto(text, file, &config));
  SimulatorOptions options = SimulatorOptions::FromConfig(config);
  const std::vector<FieldViolation> violations = options.Violations();
  if (!violations.empty()) {
    const FieldViolation& first = violations.front();
    // Colour fields are messages; FieldValueText cannot print them, so name the field only.
    const bool printable = !FieldValue(options, first.field).empty();
    return locations.ViolationError(first, printable ? &config : nullptr);
  }
  return options;
}

Result<SimulatorOptions> LoadSimulatorPreset(const std::string& domain_or_path) {
  std::string path = domain_or_path;
  const bool is_path = domain_or_path.find('/') != std::string::npos ||
                       (domain_or_path.size() > 6 &&
                        domain_or_path.compare(domain_or_path.size() - 6, 6, ".pbtxt") == 0);
  if (!is_path) {
    const std::vector<std::string> domains = SimulatorDomains();
    bool known = false;
    std::string list;
    for (const std::string& d : domains) {
      known = known || d == domain_or_path;
      list += (list.empty() ? "" : ", ") + d;
    }
    if (!known) {
      return NotFoundError("simulator domain \"" + domain_or_path + "\": expected one of " + list +
                           " or a path to a .pbtxt file");
    }
    path = SimulatorPresetDir() + "/" + domain_or_path + ".pbtxt";
  }
  config::SimulatorConfig config;
  ASSIGN_OR_RETURN(TextProtoLocations locations, ReadTextProtoFile(path, &config));
  SimulatorOptions options = SimulatorOptions::FromConfig(config);
  const std::vector<FieldViolation> violations = options.Violations();
  if (!violations.empty()) {
    const bool printable = !FieldValue(options, violations.front().field).empty();
    return locations.ViolationError(violations.front(), printable ? &config : nullptr);
  }
  return options;
}

}  // namespace colon3r::data
