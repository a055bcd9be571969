#include "colon3r/reliability/options.hpp"

#include <google/protobuf/descriptor.h>
#include <google/protobuf/message.h>

#include <string>
#include <utility>
#include <vector>

#include "colon3r/core/config.hpp"
#include "colon3r/idl/colon3r_config.pb.h"
#include "colon3r/testing/status_matchers.hpp"

namespace colon3r::reliability {
namespace {

using ::colon3r::testing::StatusIs;
using ::testing::HasSubstr;

// Every floating-point option and the ReliabilityConfig field of the same name.
const std::vector<std::pair<std::string, double ReliabilityOptions::*>>& DoubleFields() {
  static const std::vector<std::pair<std::string, double ReliabilityOptions::*>> fields = {
      {"beta", &ReliabilityOptions::beta},
      {"rho_min", &ReliabilityOptions::rho_min},
      {"rho_max", &ReliabilityOptions::rho_max},
      {"min_pair_coverage", &ReliabilityOptions::min_pair_coverage},
      {"occlusion_ratio", &ReliabilityOptions::occlusion_ratio},
      {"specular_luminance", &ReliabilityOptions::specular_luminance},
      {"specular_saturation", &ReliabilityOptions::specular_saturation},
      {"full_coverage", &ReliabilityOptions::full_coverage},
      {"motion_translation_scale", &ReliabilityOptions::motion_translation_scale},
      {"motion_rotation_deg", &ReliabilityOptions::motion_rotation_deg},
      {"geo_depth_rel", &ReliabilityOptions::geo_depth_rel},
      {"geo_fb_px", &ReliabilityOptions::geo_fb_px},
      {"min_geo_pair_fraction", &ReliabilityOptions::min_geo_pair_fraction},
      {"eta_dep_rel", &ReliabilityOptions::eta_dep_rel},
      {"eta_cyc_sigma_px", &ReliabilityOptions::eta_cyc_sigma_px},
      {"eta_app_scale", &ReliabilityOptions::eta_app_scale},
      {"image_min_valid_fraction", &ReliabilityOptions::image_min_valid_fraction},
      {"image_luminance_min", &ReliabilityOptions::image_luminance_min},
      {"image_luminance_max", &ReliabilityOptions::image_luminance_max},
      {"image_min_laplacian_var", &ReliabilityOptions::image_min_laplacian_var},
  };
  return fields;
}

TEST(ReliabilityOptions, DefaultsAreMethodValues) {
  const ReliabilityOptions o;
  EXPECT_DOUBLE_EQ(o.beta, 0.1);
  EXPECT_DOUBLE_EQ(o.rho_min, 0.5);
  EXPECT_DOUBLE_EQ(o.rho_max, 2.0);
  EXPECT_DOUBLE_EQ(o.min_pair_coverage, 0.05);
  EXPECT_DOUBLE_EQ(o.full_coverage, 0.5);
  EXPECT_DOUBLE_EQ(o.motion_translation_scale, 0.3);
  EXPECT_DOUBLE_EQ(o.motion_rotation_deg, 15.0);
  EXPECT_DOUBLE_EQ(o.geo_depth_rel, 0.1);
  EXPECT_DOUBLE_EQ(o.geo_fb_px, 2.0);
  EXPECT_DOUBLE_EQ(o.min_geo_pair_fraction, 0.5);
  EXPECT_EQ(o.border_px, 1);
  EXPECT_DOUBLE_EQ(o.occlusion_ratio, 1.1);
  EXPECT_DOUBLE_EQ(o.specular_luminance, 0.92);
  EXPECT_DOUBLE_EQ(o.specular_saturation, 0.15);
  EXPECT_DOUBLE_EQ(o.eta_dep_rel, 0.05);
  EXPECT_DOUBLE_EQ(o.eta_cyc_sigma_px, 1.0);
  EXPECT_DOUBLE_EQ(o.eta_app_scale, 0.1);
  EXPECT_DOUBLE_EQ(o.image_min_valid_fraction, 0.4);
  EXPECT_DOUBLE_EQ(o.image_luminance_min, 0.05);
  EXPECT_DOUBLE_EQ(o.image_luminance_max, 0.95);
  EXPECT_DOUBLE_EQ(o.image_min_laplacian_var, 1e-4);
  EXPECT_OK(o.Validate());
}

TEST(ReliabilityOptions, ProtoDefaultsEqualStructDefaults) {
  const config::ReliabilityConfig c;
  const ReliabilityOptions defaults;
  const auto* descriptor = c.GetDescriptor();
  const auto* reflection = c.GetReflection();
  for (const auto& [name, member] : DoubleFields()) {
    const auto* field = descriptor->FindFieldByName(name);
    ASSERT_NE(field, nullptr) << "ReliabilityConfig has no field " << name;
    EXPECT_DOUBLE_EQ(reflection->GetDouble(c, field), defaults.*member) << name;
  }
  EXPECT_EQ(c.border_px(), defaults.border_px);
  // Every proto field is an option (the doubles above plus border_px).
  EXPECT_EQ(static_cast<size_t>(descriptor->field_count()), DoubleFields().size() + 1);
}

TEST(ReliabilityOptions, FromConfigReadsEveryField) {
  config::ReliabilityConfig c;
  const auto* descriptor = c.GetDescriptor();
  const auto* reflection = c.GetReflection();
  double value = 0.0123;
  for (const auto& [name, member] : DoubleFields()) {
    reflection->SetDouble(&c, descriptor->FindFieldByName(name), value);
    value += 0.0101;
  }
  c.set_border_px(7);
  const ReliabilityOptions o = ReliabilityOptions::FromConfig(c);
  value = 0.0123;
  for (const auto& [name, member] : DoubleFields()) {
    EXPECT_DOUBLE_EQ(o.*member, value) << name;
    value += 0.0101;
  }
  EXPECT_EQ(o.border_px, 7);
}

TEST(ReliabilityOptions, ShippedDefaultsFileSpellsOutEveryFieldWithItsDefault) {
  config::Colon3rConfig c;
  ASSERT_OK(LoadConfig(std::string(COLON3R_SOURCE_DIR) + "/configs/defaults.pbtxt", &c));
  const config::ReliabilityConfig& r = c.reliability();
  const auto* descriptor = r.GetDescriptor();
  for (int i = 0; i < descriptor->field_count(); ++i) {
    EXPECT_TRUE(r.GetReflection()->HasField(r, descriptor->field(i)))
        << "configs/defaults.pbtxt does not set reliability." << descriptor->field(i)->name();
  }
  const ReliabilityOptions from_file = ReliabilityOptions::FromConfig(r);
  const ReliabilityOptions defaults;
  for (const auto& [name, member] : DoubleFields()) {
    EXPECT_DOUBLE_EQ(from_file.*member, defaults.*member) << name;
  }
  EXPECT_EQ(from_file.border_px, defaults.border_px);
}

TEST(ReliabilityOptions, ValidateNamesTheViolatedField) {
  struct Case {
    const char* field;
    void (*edit)(ReliabilityOptions*);
  };
  const Case cases[] = {
      {"rho_max", [](ReliabilityOptions* o) { o->rho_max = 0.4; }},
      {"rho_min", [](ReliabilityOptions* o) { o->rho_min = 0; }},
      {"beta", [](ReliabilityOptions* o) { o->beta = 1.5; }},
      {"min_pair_coverage", [](ReliabilityOptions* o) { o->min_pair_coverage = -0.1; }},
      {"full_coverage", [](ReliabilityOptions* o) { o->full_coverage = 0; }},
      {"motion_translation_scale", [](ReliabilityOptions* o) { o->motion_translation_scale = 0; }},
      {"motion_rotation_deg", [](ReliabilityOptions* o) { o->motion_rotation_deg = -1; }},
      {"geo_depth_rel", [](ReliabilityOptions* o) { o->geo_depth_rel = 0; }},
      {"geo_fb_px", [](ReliabilityOptions* o) { o->geo_fb_px = 0; }},
      {"min_geo_pair_fraction", [](ReliabilityOptions* o) { o->min_geo_pair_fraction = 2; }},
      {"border_px", [](ReliabilityOptions* o) { o->border_px = -1; }},
      {"occlusion_ratio", [](ReliabilityOptions* o) { o->occlusion_ratio = 0.9; }},
      {"specular_luminance", [](ReliabilityOptions* o) { o->specular_luminance = 1.2; }},
      {"specular_saturation", [](ReliabilityOptions* o) { o->specular_saturation = -0.2; }},
      {"eta_dep_rel", [](ReliabilityOptions* o) { o->eta_dep_rel = 0; }},
      {"eta_cyc_sigma_px", [](ReliabilityOptions* o) { o->eta_cyc_sigma_px = 0; }},
      {"eta_app_scale", [](ReliabilityOptions* o) { o->eta_app_scale = -1; }},
      {"image_min_valid_fraction",
       [](ReliabilityOptions* o) { o->image_min_valid_fraction = 1.1; }},
      {"image_luminance_max", [](ReliabilityOptions* o) { o->image_luminance_max = 0.01; }},
      {"image_min_laplacian_var", [](ReliabilityOptions* o) { o->image_min_laplacian_var = -1; }},
  };
  for (const Case& c : cases) {
    ReliabilityOptions o;
    c.edit(&o);
    EXPECT_THAT(o.Validate(),
                StatusIs(StatusCode::kInvalidArgument,
                         HasSubstr(std::string("ReliabilityOptions.") + c.field + " = ")))
        << c.field;
  }
}

}  // namespace
}  // namespace colon3r::reliability
