// `colon3r example-window --out DIR`: an analytic window to try the metrics on before the colon
// simulator exists: a pinhole camera advancing and turning inside a straight tube of radius 2 cm
// (ray-cylinder intersection gives exact depth), written as gt.safetensors, and a prediction with
// a known scale error, depth noise and pose drift written as pred.safetensors.
#include <ATen/ATen.h>
#include "colon3r/tensor/torch_compat.hpp"

#include <cmath>
#include <cstdio>
#include <filesystem>

#include "colon3r/core/logging.hpp"
#include "colon3r/tensor/tensor_io.hpp"
#include "commands.hpp"

namespace colon3r::cli {
namespace {

// Rotation about the camera's y axis by `yaw` then x by `pitch` (radians), as a [3,3] tensor.
at::Tensor Rotation(double yaw, double pitch) {
  const double cy = std::cos(yaw), sy = std::sin(yaw), cp = std::cos(pitch), sp = std::sin(pitch);
  const at::Tensor ry = at::tensor({cy, 0.0, sy, 0.0, 1.0, 0.0, -sy, 0.0, cy}, at::kDouble).view({3, 3});
  const at::Tensor rx = at::tensor({1.0, 0.0, 0.0, 0.0, cp, -sp, 0.0, sp, cp}, at::kDouble).view({3, 3});
  return at::matmul(rx, ry);
}

struct Window {
  at::Tensor depth, world_points, extrinsics, valid;
};

// Renders S frames of H x W; camera-to-world rotations R_c2w and centres C per frame.
Window RenderTube(int64_t frames, int64_t height, int64_t width, double radius,
                  const std::vector<at::Tensor>& c2w_rotations, const std::vector<at::Tensor>& centres) {
  const double f = 0.8 * width, cx = (width - 1) / 2.0, cy = (height - 1) / 2.0;
  const at::Tensor v = at::arange(height, at::kDouble).view({height, 1}).expand({height, width});
  const at::Tensor u = at::arange(width, at::kDouble).view({1, width}).expand({height, width});
  const at::Tensor rays = at::stack({(u - cx) / f, (v - cy) / f, at::ones_like(u)}, -1);  // z = 1
  std::vector<at::Tensor> depths, points, extrinsics;
  for (int64_t s = 0; s < frames; ++s) {
    const at::Tensor& r = c2w_rotations[s];
    const at::Tensor& c = centres[s];
    const at::Tensor d = at::matmul(rays, r.t());  // world directions [H,W,3]
    const at::Tensor dx = d.select(-1, 0), dy = d.select(-1, 1);
    const double ox = c[0].item<double>(), oy = c[1].item<double>();
    // |o + t d|_xy = radius: a t^2 + b t + c0 = 0, far root (camera inside the tube).
    const at::Tensor a = dx * dx + dy * dy;
    const at::Tensor b = 2 * (ox * dx + oy * dy);
    const double c0 = ox * ox + oy * oy - radius * radius;
    const at::Tensor t = (-b + at::sqrt(b * b - 4 * a * c0)) / (2 * a);
    depths.push_back(t);  // the ray has camera z = 1, so t is camera-axis depth
    points.push_back(c + d * t.unsqueeze(-1));
    extrinsics.push_back(at::cat({r.t(), -at::matmul(r.t(), c).view({3, 1})}, 1));
  }
  Window w;
  w.depth = at::stack(depths);
  w.extrinsics = at::stack(extrinsics);
  // Express everything in the first camera's frame (first extrinsic = identity).
  const at::Tensor r0 = w.extrinsics[0].narrow(1, 0, 3), t0 = w.extrinsics[0].select(1, 3);
  w.world_points = at::matmul(at::stack(points), r0.t()) + t0;
  const at::Tensor r0_inv = r0.t(), c0 = -at::matmul(r0.t(), t0);
  std::vector<at::Tensor> relative;
  for (int64_t s = 0; s < frames; ++s) {
    const at::Tensor rs = w.extrinsics[s].narrow(1, 0, 3), ts = w.extrinsics[s].select(1, 3);
    relative.push_back(at::cat({at::matmul(rs, r0_inv),
                                (at::matmul(rs, c0) + ts).view({3, 1})}, 1));
  }
  w.extrinsics = at::stack(relative);
  w.valid = at::isfinite(w.depth).logical_and(w.depth.gt(0)).logical_and(w.depth.lt(20));
  w.depth = at::where(w.valid, w.depth, at::zeros_like(w.depth));
  w.world_points = at::where(w.valid.unsqueeze(-1), w.world_points, at::zeros_like(w.world_points));
  return w;
}

Status RunExampleWindow(const Flags& flags) {
  auto log = GetLogger("cli");
  const std::string out = flags.Get("out");
  ASSIGN_OR_RETURN(long long frames, flags.GetInt("frames"));
  ASSIGN_OR_RETURN(long long seed, flags.GetInt("seed"));
  if (frames < 2) return InvalidArgumentError("--frames must be >= 2, got " + std::to_string(frames));
  std::error_code ec;
  std::filesystem::create_directories(out, ec);
  if (ec) return IoError(out + ": cannot create directory: " + ec.message());
  colon3r::ManualSeedCpu(static_cast<uint64_t>(seed));
  const int64_t height = 48, width = 64;
  std::vector<at::Tensor> rotations, centres, drifted_rotations, drifted_centres;
  for (int64_t s = 0; s < frames; ++s) {
    const double k = static_cast<double>(s);
    rotations.push_back(Rotation(0.05 * std::sin(0.7 * k), 0.03 * k));
    centres.push_back(at::tensor({0.3 * std::sin(0.5 * k), -0.2, 0.5 * k}, at::kDouble));
    // The "prediction" drifts: 0.4 degrees of yaw and 0.05 cm per frame.
    drifted_rotations.push_back(Rotation(0.05 * std::sin(0.7 * k) + 0.007 * k, 0.03 * k));
    drifted_centres.push_back(centres.back() + at::tensor({0.05 * k, 0.0, 0.0}, at::kDouble));
  }
  const Window gt = RenderTube(frames, height, width, 2.0, rotations, centres);
  const Window drifted = RenderTube(frames, height, width, 2.0, drifted_rotations, drifted_centres);
  // Prediction: 6% too deep, 2% multiplicative noise, drifted poses.
  const at::Tensor noise = 1 + 0.02 * at::randn(gt.depth.sizes(), at::kDouble);
  const at::Tensor pred_depth = drifted.depth * 1.06 * noise;
  const at::Tensor pred_points = drifted.world_points * 1.06 * noise.unsqueeze(-1);
  RETURN_IF_ERROR(WriteSafetensorsFile(out + "/gt.safetensors",
                                       {{"depth", gt.depth.to(at::kFloat)},
                                        {"world_points", gt.world_points.to(at::kFloat)},
                                        {"extrinsics", gt.extrinsics.to(at::kFloat)},
                                        {"valid", gt.valid.logical_and(drifted.valid).to(at::kByte)}},
                                       {{"source", "colon3r example-window (analytic tube)"}}));
  RETURN_IF_ERROR(WriteSafetensorsFile(out + "/pred.safetensors",
                                       {{"depth", pred_depth.to(at::kFloat)},
                                        {"world_points", pred_points.to(at::kFloat)},
                                        {"extrinsics", drifted.extrinsics.to(at::kFloat)}},
                                       {{"source", "colon3r example-window (perturbed)"}}));
  log->info("example-window out={} frames={} size={}x{} (gt.safetensors, pred.safetensors)", out,
            frames, width, height);
  return OkStatus();
}

}  // namespace

Command ExampleWindowCommand() {
  return {"example-window",
          "write an analytic tube window (gt.safetensors) and a perturbed prediction "
          "(pred.safetensors) to try `colon3r metrics`",
          "colon3r example-window --out DIR [--frames 8] [--seed 0]",
          {{"out", "output directory", false, true, ""},
           {"frames", "frames of the window", false, false, "8"},
           {"seed", "noise seed", false, false, "0"}},
          &RunExampleWindow};
}

}  // namespace colon3r::cli
