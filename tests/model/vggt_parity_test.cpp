// Parity of the LibTorch port with the official VGGT code on the tiny fixture
// (tests/fixtures/vggt-tiny/README.md): both cases, float64 and float32, every output key.
#include <ATen/ATen.h>
#include <c10/core/GradMode.h>

#include <cstdio>
#include <map>
#include <ostream>
#include <set>
#include <string>

#include "colon3r/geometry/pose_encoding.hpp"
#include "colon3r/model/checkpoint.hpp"
#include "colon3r/model/vggt.hpp"
#include "colon3r/tensor/tensor_io.hpp"
#include "colon3r/testing/status_matchers.hpp"
#include "test_util.hpp"

namespace colon3r::model {
namespace {

using test_util::MaxRelativeError;
using test_util::TinyCasePath;
using test_util::TinyWeightsPath;

struct ParityCase {
  std::string name;      // "square" / "rect"
  at::ScalarType dtype;  // the whole model runs in it
  // Fixture README: f64 ~1e-12 (square) / ~1e-7 (rect), f32 ~1e-5, relative to each output's
  // largest magnitude; a factor of 2 of headroom. (With LibTorch 1.13 on CPU the port is
  // bit-identical in float64; in float32 the DPT convolutions round differently with fewer
  // than 4 threads, ~1e-6.)
  double tolerance;
};

void PrintTo(const ParityCase& c, std::ostream* os) {
  *os << c.name << "/" << c10::toString(c.dtype) << " tol " << c.tolerance;
}

std::string CaseName(const ::testing::TestParamInfo<ParityCase>& info) {
  std::string name = info.param.name;
  name[0] = static_cast<char>(std::toupper(name[0]));
  return name + (info.param.dtype == at::kDouble ? "Float64" : "Float32");
}

class VggtParity : public ::testing::TestWithParam<ParityCase> {};

TEST_P(VggtParity, EveryOutputMatchesTheOfficialImplementation) {
  const ParityCase& param = GetParam();
  ASSERT_OK_AND_ASSIGN(std::shared_ptr<Vggt> model, LoadVggt(TinyWeightsPath(), param.dtype));
  model->eval();
  ASSERT_OK_AND_ASSIGN(auto reference, ReadSafetensorsFile(TinyCasePath(param.name)));
  const at::Tensor images = reference.at("images").to(param.dtype);

  c10::NoGradGuard no_grad;
  ASSERT_OK_AND_ASSIGN(VggtOutput out, model->Forward(images));
  ASSERT_EQ(out.pose_enc_list.size(), 4u);

  std::map<std::string, at::Tensor> actual = {
      {"pose_enc", out.pose_enc},
      {"depth", out.depth},
      {"depth_conf", out.depth_conf},
      {"world_points", out.world_points},
      {"world_points_conf", out.world_points_conf},
      {"aggregated_tokens.last", out.aggregated_tokens_last},
  };
  for (size_t i = 0; i < out.pose_enc_list.size(); ++i) {
    actual["pose_enc_list." + std::to_string(i)] = out.pose_enc_list[i];
  }

  const std::string prefix = param.dtype == at::kDouble ? "f64." : "f32.";
  std::set<std::string> compared;
  for (const auto& [key, ref] : reference) {
    if (key.rfind(prefix, 0) != 0 || key.rfind(prefix + "loss.", 0) == 0) continue;
    const std::string name = key.substr(prefix.size());
    ASSERT_TRUE(actual.count(name)) << "the port has no output for fixture key " << key;
    const at::Tensor& a = actual.at(name);
    ASSERT_TRUE(a.defined()) << name;
    ASSERT_EQ(a.sizes(), ref.sizes()) << name;
    EXPECT_EQ(a.scalar_type(), param.dtype) << name;
    const double error = MaxRelativeError(a, ref);
    std::printf("[parity] %-6s %s %-24s max|a-b|/max|ref| = %.3e (tol %.0e)\n", param.name.c_str(),
                prefix.c_str(), name.c_str(), error, param.tolerance);
    EXPECT_LE(error, param.tolerance) << key;
    compared.insert(name);
  }
  EXPECT_EQ(compared.size(), actual.size()) << "every output key is in the fixture";

  // Decoded cameras: shapes and consistency with the pose encoding.
  const int64_t frames = images.size(1);
  EXPECT_EQ(out.extrinsics.sizes(), (at::IntArrayRef{1, frames, 3, 4}));
  EXPECT_EQ(out.intrinsics.sizes(), (at::IntArrayRef{1, frames, 3, 3}));
  auto [extrinsics, intrinsics] = geometry::PoseEncodingToExtriIntri(
      reference.at(prefix + "pose_enc"), images.size(3), images.size(4));
  EXPECT_LE(MaxRelativeError(out.extrinsics, extrinsics), param.tolerance * 10);
  EXPECT_LE(MaxRelativeError(out.intrinsics, intrinsics), param.tolerance * 10);
}

INSTANTIATE_TEST_SUITE_P(TinyFixture, VggtParity,
                         ::testing::Values(ParityCase{"square", at::kDouble, 2e-12},
                                           ParityCase{"rect", at::kDouble, 2e-7},
                                           ParityCase{"square", at::kFloat, 2e-5},
                                           ParityCase{"rect", at::kFloat, 2e-5}),
                         CaseName);

}  // namespace
}  // namespace colon3r::model
