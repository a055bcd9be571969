#include "colon3r/reliability/options.hpp"

#include <cmath>
#include <sstream>
#include <string>

#include "colon3r/idl/colon3r_config.pb.h"

namespace colon3r::reliability {
namespace {

std::string Num(double value) {
  std::ostringstream os;
  os.precision(12);
  os << value;
  return os.str();
}

Status Violation(const char* field, double value, const std::string& constraint) {
  return InvalidArgumentError(std::string("ReliabilityOptions.") + field + " = " + Num(value) +
                              ": " + constraint);
}

// Written as !(in range) so that NaN fails every check.
Status InUnitInterval(const char* field, double value) {
  if (!(value >= 0 && value <= 1)) return Violation(field, value, "must be in [0, 1]");
  return OkStatus();
}

Status Positive(const char* field, double value) {
  if (!(value > 0 && std::isfinite(value)))
    return Violation(field, value, "must be finite and > 0");
  return OkStatus();
}

}  // namespace

ReliabilityOptions ReliabilityOptions::FromConfig(const config::ReliabilityConfig& c) {
  ReliabilityOptions o;
  o.rho_min = c.rho_min();
  o.rho_max = c.rho_max();
  o.min_geo_pair_fraction = c.min_geo_pair_fraction();
  o.image_min_valid_fraction = c.image_min_valid_fraction();
  o.image_luminance_min = c.image_luminance_min();
  o.image_luminance_max = c.image_luminance_max();
  o.image_min_laplacian_var = c.image_min_laplacian_var();
  o.beta = c.beta();
  o.min_pair_coverage = c.min_pair_coverage();
  o.full_coverage = c.full_coverage();
  o.motion_translation_scale = c.motion_translation_scale();
  o.motion_rotation_deg = c.motion_rotation_deg();
  o.geo_depth_rel = c.geo_depth_rel();
  o.geo_fb_px = c.geo_fb_px();
  o.border_px = c.border_px();
  o.occlusion_ratio = c.occlusion_ratio();
  o.specular_luminance = c.specular_luminance();
  o.specular_saturation = c.specular_saturation();
  o.eta_dep_rel = c.eta_dep_rel();
  o.eta_cyc_sigma_px = c.eta_cyc_sigma_px();
  o.eta_app_scale = c.eta_app_scale();
  return o;
}

Status ReliabilityOptions::Validate() const {
  if (!(rho_min > 0 && std::isfinite(rho_min))) {
    return Violation("rho_min", rho_min, "must be finite and > 0");
  }
  if (!(rho_max >= rho_min && std::isfinite(rho_max))) {
    return Violation("rho_max", rho_max, "must be finite and >= rho_min (" + Num(rho_min) + ")");
  }
  RETURN_IF_ERROR(InUnitInterval("min_geo_pair_fraction", min_geo_pair_fraction));
  RETURN_IF_ERROR(InUnitInterval("image_min_valid_fraction", image_min_valid_fraction));
  RETURN_IF_ERROR(InUnitInterval("image_luminance_min", image_luminance_min));
  RETURN_IF_ERROR(InUnitInterval("image_luminance_max", image_luminance_max));
  if (!(image_luminance_max > image_luminance_min)) {
    return Violation("image_luminance_max", image_luminance_max,
                     "must be > image_luminance_min (" + Num(image_luminance_min) + ")");
  }
  if (!(image_min_laplacian_var >= 0 && std::isfinite(image_min_laplacian_var))) {
    return Violation("image_min_laplacian_var", image_min_laplacian_var, "must be finite and >= 0");
  }
  RETURN_IF_ERROR(InUnitInterval("beta", beta));
  RETURN_IF_ERROR(InUnitInterval("min_pair_coverage", min_pair_coverage));
  if (!(full_coverage > 0 && full_coverage <= 1)) {
    return Violation("full_coverage", full_coverage, "must be in (0, 1]");
  }
  RETURN_IF_ERROR(Positive("motion_translation_scale", motion_translation_scale));
  RETURN_IF_ERROR(Positive("motion_rotation_deg", motion_rotation_deg));
  RETURN_IF_ERROR(Positive("geo_depth_rel", geo_depth_rel));
  RETURN_IF_ERROR(Positive("geo_fb_px", geo_fb_px));
  if (border_px < 0) return Violation("border_px", border_px, "must be >= 0");
  if (!(occlusion_ratio >= 1 && std::isfinite(occlusion_ratio))) {
    return Violation("occlusion_ratio", occlusion_ratio, "must be finite and >= 1");
  }
  RETURN_IF_ERROR(InUnitInterval("specular_luminance", specular_luminance));
  RETURN_IF_ERROR(InUnitInterval("specular_saturation", specular_saturation));
  RETURN_IF_ERROR(Positive("eta_dep_rel", eta_dep_rel));
  RETURN_IF_ERROR(Positive("eta_cyc_sigma_px", eta_cyc_sigma_px));
  RETURN_IF_ERROR(Positive("eta_app_scale", eta_app_scale));
  return OkStatus();
}

}  // namespace colon3r::reliability
