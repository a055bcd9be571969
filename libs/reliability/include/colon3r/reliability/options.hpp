// Parameters of the hierarchical quasi-rigid reliability of METHOD.md §5 (Eqs. 8-11). Every
// default is METHOD.md's value and the default of config::ReliabilityConfig (idl/); change values
// in configs/, never in code. No LibTorch here.
#pragma once

#include "colon3r/core/status.hpp"

namespace colon3r::config {
class ReliabilityConfig;
}  // namespace colon3r::config

namespace colon3r::reliability {

struct ReliabilityOptions {
  // ---- Sequence w_seq (Eq. 9) ----
  double rho_min = 0.5;  // accepted range of rho_n = med(D^stu) / med(D^tea)
  double rho_max = 2.0;
  double min_geo_pair_fraction = 0.5;  // C_geo: fraction of pairs that must pass h_pair
  // C_img, per frame: >= image_min_valid_fraction of the pixels have luminance in
  // [image_luminance_min, image_luminance_max] (not blank) and the variance of the 3x3 Laplacian
  // of the grey image is > image_min_laplacian_var (not fully blurred).
  double image_min_valid_fraction = 0.4;
  double image_luminance_min = 0.05;
  double image_luminance_max = 0.95;
  double image_min_laplacian_var = 1e-4;

  // ---- Pair w_pair (Eq. 10) ----
  double beta = 0.1;                // floor of w_pair for pairs with h_pair = 1
  double min_pair_coverage = 0.05;  // h_pair = 0 below this coverage
  double full_coverage = 0.5;       // rho_sup = min(1, coverage / full_coverage)
  // rho_mot = exp(-(t / med depth) / motion_translation_scale) * exp(-theta_deg /
  // motion_rotation_deg)
  double motion_translation_scale = 0.3;
  double motion_rotation_deg = 15.0;
  // rho_geo counts transfers with |d~ - D^tea_j(u')| / d~ < geo_depth_rel and a forward-backward
  // error < geo_fb_px pixels.
  double geo_depth_rel = 0.1;
  double geo_fb_px = 2.0;

  // ---- Pixel w_pix (Eq. 11) ----
  int border_px = 1;             // m: u' must lie in [border, W-1-border] x [border, H-1-border]
  double occlusion_ratio = 1.1;  // m: occluded when d~ > occlusion_ratio * D^tea_j(u')
  double specular_luminance = 0.92;   // m: specular when luminance > this ...
  double specular_saturation = 0.15;  // ... and HSV saturation < this (in i or in j)
  double eta_dep_rel = 0.05;          // eta_dep = exp(-|d~ - D^tea_j(u')| / (eta_dep_rel d~))
  double eta_cyc_sigma_px = 1.0;      // eta_cyc = exp(-e^2 / (2 sigma^2)), pixels
  double eta_app_scale = 0.1;         // eta_app = exp(-|g_i(u) - g_j(u')| / eta_app_scale)

  // The options of a configuration message (each field of config::ReliabilityConfig).
  static ReliabilityOptions FromConfig(const config::ReliabilityConfig& config);

  // InvalidArgument "ReliabilityOptions.<field> = <value>: <constraint>" for the first violated
  // constraint (ranges in [0,1] for fractions, > 0 for scales, rho_max >= rho_min > 0,
  // occlusion_ratio >= 1, border_px >= 0, image_luminance_min < image_luminance_max).
  Status Validate() const;
};

}  // namespace colon3r::reliability
