// `colon3r predict --weights W --images IN --out OUT [--dtype f64|f32] [--device cpu|cuda]`:
// runs VGGT (official checkpoint or ours) on one window of images and writes every output under
// its official name (pose_enc, pose_enc_list.{k}, depth, depth_conf, world_points,
// world_points_conf) plus the decoded extrinsics and intrinsics.
#include <ATen/ATen.h>
#include <c10/core/GradMode.h>

#include <string>

#include "colon3r/core/logging.hpp"
#include "colon3r/model/checkpoint.hpp"
#include "colon3r/tensor/tensor_io.hpp"
#include "colon3r/tensor/torch_compat.hpp"
#include "commands.hpp"

namespace colon3r::cli {
namespace {

Result<at::ScalarType> ParseModelDtype(const std::string& name) {
  if (name == "f64") return at::kDouble;
  if (name == "f32") return at::kFloat;
  return InvalidArgumentError("--dtype '" + name + "': expected f64 or f32");
}

Status RunPredict(const Flags& flags) {
  auto log = GetLogger("predict");
  ASSIGN_OR_RETURN(const at::ScalarType dtype, ParseModelDtype(flags.Get("dtype")));
  const std::string device_name = flags.Get("device");
  if (device_name != "cpu" && device_name != "cuda") {
    return InvalidArgumentError("--device '" + device_name + "': expected cpu or cuda");
  }
  if (device_name == "cuda" && !CudaAvailable()) {
    return UnavailableError("--device cuda: this build or machine has no CUDA device");
  }
  const std::string images_path = flags.Get("images");
  ASSIGN_OR_RETURN(SafetensorsFile images_file, SafetensorsFile::Open(images_path));
  ASSIGN_OR_RETURN(at::Tensor images, ReadTensor(images_file, "images", DType::kF32));
  if (images.dim() != 4 && images.dim() != 5) {
    return InvalidArgumentError(images_path + ": tensor 'images' has " +
                                std::to_string(images.dim()) +
                                " dims, expected [S,3,H,W] or [1,S,3,H,W] in [0,1]");
  }
  ASSIGN_OR_RETURN(std::shared_ptr<model::Vggt> vggt, model::LoadVggt(flags.Get("weights"), dtype));
  vggt->eval();
  if (device_name == "cuda") vggt->to(at::Device(at::kCUDA));
  const at::Device device = device_name == "cuda" ? at::Device(at::kCUDA) : at::Device(at::kCPU);
  c10::NoGradGuard no_grad;
  ASSIGN_OR_RETURN(model::VggtOutput out, vggt->Forward(images.to(device)));
  std::vector<std::pair<std::string, at::Tensor>> tensors = {
      {"pose_enc", out.pose_enc},          {"depth", out.depth},
      {"depth_conf", out.depth_conf},      {"world_points", out.world_points},
      {"world_points_conf", out.world_points_conf}, {"extrinsics", out.extrinsics},
      {"intrinsics", out.intrinsics}};
  for (size_t k = 0; k < out.pose_enc_list.size(); ++k) {
    tensors.emplace_back("pose_enc_list." + std::to_string(k), out.pose_enc_list[k]);
  }
  RETURN_IF_ERROR(WriteSafetensorsFile(flags.Get("out"), tensors,
                                       {{"weights", flags.Get("weights")},
                                        {"images", images_path},
                                        {"dtype", flags.Get("dtype")}}));
  log->info("predict frames={} size={}x{} dtype={} device={} out={}", out.depth.size(1),
            out.depth.size(3), out.depth.size(2), flags.Get("dtype"), device_name, flags.Get("out"));
  return OkStatus();
}

}  // namespace

Command PredictCommand() {
  return {"predict",
          "run VGGT on a window of images (safetensors `images` [S,3,H,W] in [0,1]) and write "
          "its outputs under the official names",
          "colon3r predict --weights W.safetensors --images IN.safetensors --out OUT.safetensors "
          "[--dtype f64|f32] [--device cpu|cuda]",
          {{"weights", "VGGT weights (official model.safetensors or a Colon3R checkpoint)", false,
            true, ""},
           {"images", "safetensors file with `images` [S,3,H,W] or [1,S,3,H,W]", false, true, ""},
           {"out", "output safetensors file", false, true, ""},
           {"dtype", "model precision: f64 or f32", false, false, "f32"},
           {"device", "cpu or cuda", false, false, "cpu"}},
          &RunPredict};
}

}  // namespace colon3r::cli
