// Shared helpers of the model tests: fixture paths and relative errors.
#pragma once

#include <ATen/ATen.h>

#include <string>

#include "colon3r/testing/paths.hpp"

namespace colon3r::model::test_util {

inline std::string FixtureDir() { return colon3r::testing::FixturesDir() + "/vggt-tiny"; }
inline std::string TinyWeightsPath() { return FixtureDir() + "/tiny_weights.safetensors"; }
inline std::string TinyCasePath(const std::string& name) {
  return FixtureDir() + "/tiny_case_" + name + ".safetensors";
}

// max |a - b| / max |reference|, computed in float64.
inline double MaxRelativeError(const at::Tensor& actual, const at::Tensor& reference) {
  const at::Tensor a = actual.detach().to(at::kDouble);
  const at::Tensor r = reference.detach().to(at::kDouble);
  const double scale = r.abs().max().item<double>();
  const double diff = (a - r).abs().max().item<double>();
  return scale > 0 ? diff / scale : diff;
}

// Mean over entries of |actual - reference| / |reference| (on the CPU, float64).
inline double MeanRelativeError(const at::Tensor& actual, const at::Tensor& reference) {
  const at::Tensor a = actual.detach().to(at::kCPU, at::kDouble);
  const at::Tensor r = reference.detach().to(at::kCPU, at::kDouble);
  return ((a - r).abs() / r.abs().clamp_min(1e-12)).mean().item<double>();
}

}  // namespace colon3r::model::test_util
