// A profile of VGGT forwards: LibTorch's Kineto profiler around `--repeat` eager forwards of a
// random-weight preset after `--warmup` untimed ones, written as a Chrome trace (chrome://tracing,
// Perfetto) that tools/gpu/trace_summary.py turns into a table of GPU kernel time per kernel
// family. Eager, not graph replay: the kernels are the same, and every one shows in the trace.
// `--workload reliability` traces METHOD.md §5 instead: ComputeTeacherReliability +
// CombineWithStudent of one window of `--frames` frames (all directed pairs) on a synthetic teacher
// (depth 2-2.5, the camera moving 1 % of the depth per frame, a pinhole of 0.8 W focal length).
//
//   vggt_profile --config vggt_1b --frames 8 --size 518 --precision bf16-heads [--fused on|off]
//                [--parts all|aggregator] [--workload forward|reliability] --out trace.json
#include <ATen/ATen.h>
#include <ATen/CPUGeneratorImpl.h>
#include <c10/core/GradMode.h>

#include <cstdio>
#include <functional>
#include <string>

#include "colon3r/core/flags.hpp"
#include "colon3r/core/status.hpp"
#include "colon3r/model/layers.hpp"
#include "colon3r/model/vggt.hpp"
#include "colon3r/model/vggt_config.hpp"
#include "colon3r/reliability/options.hpp"
#include "colon3r/reliability/reliability.hpp"
#include "colon3r/tensor/kineto_trace.hpp"
#include "colon3r/tensor/torch_compat.hpp"
#include "tool_main.hpp"

namespace colon3r {
namespace {

const std::vector<FlagSpec> kFlags = {
    {"config", "model preset: vggt_1b, small or tiny", false, false, "vggt_1b"},
    {"frames", "frames per forward", false, false, "8"},
    {"size", "square frame size in pixels (multiple of 14)", false, false, "518"},
    {"precision", "f32, autocast, bf16 or bf16-heads", false, false, "bf16-heads"},
    {"fused", "the fused q/k norm + RoPE kernel: on or off (default: COLON3R_FUSED_QK_NORM_ROPE)",
     false, false, ""},
    {"parts", "all (every head but track) or aggregator", false, false, "all"},
    {"workload", "forward (VGGT) or reliability (METHOD.md section 5 of one window)", false, false,
     "forward"},
    {"warmup", "untraced forwards first", false, false, "3"},
    {"repeat", "traced forwards", false, false, "2"},
    {"out", "the Chrome trace (JSON) to write", false, true, ""},
};

// The reliability of one synthetic window, traced.
Status RunReliability(long long frames, long long size, long long warmup, long long repeat,
                      const std::string& out) {
  if (frames < 2) return InvalidArgumentError("--frames: the reliability needs at least 2");
  const at::TensorOptions opts = at::TensorOptions(at::kFloat).device(at::kCUDA);
  at::Generator generator = at::detail::createCPUGenerator(5);
  const at::Tensor images = at::rand({frames, 3, size, size}, generator).to(opts);
  reliability::WindowGeometry teacher;
  teacher.depth = (2.0 + 0.5 * at::rand({frames, size, size}, generator)).to(opts);
  teacher.depth_conf = (1.0 + at::rand({frames, size, size}, generator)).to(opts);
  at::Tensor extrinsics = at::zeros({frames, 3, 4});
  extrinsics.narrow(2, 0, 3).copy_(at::eye(3).expand({frames, 3, 3}));
  const int64_t s = frames;
  extrinsics.select(2, 3).select(1, 2).copy_(at::arange(s, at::kFloat) * 0.02);
  teacher.extrinsics = extrinsics.to(opts);
  at::Tensor k = at::zeros({frames, 3, 3});
  k.select(1, 0).select(1, 0).fill_(0.8 * size);
  k.select(1, 1).select(1, 1).fill_(0.8 * size);
  k.select(1, 0).select(1, 2).fill_(size / 2.0);
  k.select(1, 1).select(1, 2).fill_(size / 2.0);
  k.select(1, 2).select(1, 2).fill_(1.0);
  teacher.intrinsics = k.to(opts);
  const at::Tensor student = teacher.depth * 1.05;
  const reliability::ReliabilityOptions options;
  auto work = [&]() -> Status {
    ASSIGN_OR_RETURN(const reliability::TeacherReliability t,
                     reliability::ComputeTeacherReliability(images, teacher, options));
    return reliability::CombineWithStudent(t, student, options).status();
  };
  for (long long i = 0; i < warmup; ++i) RETURN_IF_ERROR(work());
  CudaSynchronize();
  RETURN_IF_ERROR(KinetoTrace(work, repeat, out));
  std::printf("vggt_profile: reliability, %lld frames of %lld px (%lld pairs): %lld runs -> %s\n",
              frames, size, frames * (frames - 1), repeat, out.c_str());
  return OkStatus();
}

Status Run(const Flags& flags) {
  if (!CudaAvailable()) return UnavailableError("vggt_profile: needs a CUDA device");
  ASSIGN_OR_RETURN(const model::VggtConfig config,
                   model::VggtConfig::FromPreset(flags.Get("config")));
  ASSIGN_OR_RETURN(const long long frames, flags.GetIntAtLeast("frames", 1));
  ASSIGN_OR_RETURN(const long long size, flags.GetIntAtLeast("size", config.patch_size));
  ASSIGN_OR_RETURN(const long long warmup, flags.GetIntAtLeast("warmup", 0));
  ASSIGN_OR_RETURN(const long long repeat, flags.GetIntAtLeast("repeat", 1));
  ASSIGN_OR_RETURN(const model::InferencePrecision precision,
                   model::ParseInferencePrecision(flags.Get("precision")));
  std::string fused = flags.Get("fused");
  if (fused.empty()) fused = model::FusedQkNormRopeEnabled() ? "on" : "off";
  const std::string parts = flags.Get("parts");
  if (fused != "on" && fused != "off") return InvalidArgumentError("--fused: expected on or off");
  if (parts != "all" && parts != "aggregator") {
    return InvalidArgumentError("--parts: expected all or aggregator");
  }
  if (flags.Get("workload") == "reliability") {
    return RunReliability(frames, size, warmup, repeat, flags.Get("out"));
  }
  if (flags.Get("workload") != "forward") {
    return InvalidArgumentError("--workload: expected forward or reliability");
  }
  if (size % config.patch_size != 0) {
    return InvalidArgumentError("--size: must be a multiple of " +
                                std::to_string(config.patch_size));
  }
  model::SetFusedQkNormRope(fused == "on");
  RETURN_IF_ERROR(SetAttentionBackend(AttentionBackend::kAuto));
  ASSIGN_OR_RETURN(std::shared_ptr<model::Vggt> vggt, model::CreateVggt(config, 0));
  vggt->eval();
  vggt->to(at::Device(at::kCUDA));
  c10::NoGradGuard no_grad;
  model::VggtForwardOptions options;
  RETURN_IF_ERROR(vggt->SetInferencePrecision(precision, &options));
  if (parts == "aggregator") options.camera = options.depth = options.points = false;
  const at::Tensor images =
      at::rand({1, frames, 3, size, size}, at::TensorOptions(at::kFloat).device(at::kCUDA));
  for (long long i = 0; i < warmup; ++i) RETURN_IF_ERROR(vggt->Forward(images, options).status());
  CudaSynchronize();

  RETURN_IF_ERROR(KinetoTrace([&] { return vggt->Forward(images, options).status(); }, repeat,
                        flags.Get("out")));
  std::printf("vggt_profile: %s, %lld frames of %lld px, %s, fused %s, %s: %lld forwards -> %s\n",
              flags.Get("config").c_str(), frames, size, flags.Get("precision").c_str(),
              fused.c_str(), parts.c_str(), repeat, flags.Get("out").c_str());
  return OkStatus();
}

}  // namespace
}  // namespace colon3r

int main(int argc, char** argv) {
  return colon3r::ToolMain(argc, argv, "vggt_profile", colon3r::kFlags, colon3r::Run);
}
