// `colon3r predict --weights W --images IN --out OUT [--dtype f64|f32] [--device cpu|cuda]`:
// runs VGGT (official checkpoint or ours) on one window of images and writes every output under
// its official name (pose_enc, pose_enc_list.{k}, depth, depth_conf, world_points,
// world_points_conf) plus the decoded extrinsics and intrinsics.
#include <ATen/ATen.h>
#include <c10/core/GradMode.h>

#include <filesystem>
#include <optional>
#include <string>
#include <utility>

#ifdef COLON3R_HAVE_DATA
#include "colon3r/data/video.hpp"
#include "colon3r/data/window_tensors.hpp"
#endif

#include "colon3r/core/logging.hpp"
#include "colon3r/model/checkpoint.hpp"
#include "colon3r/tensor/tensor_io.hpp"
#include "colon3r/tensor/torch_compat.hpp"
#include "commands.hpp"

namespace colon3r::cli {
namespace {

// Parameters' dtype and the optional autocast dtype of the aggregator.
Result<std::pair<at::ScalarType, std::optional<at::ScalarType>>> ParseModelDtype(
    const std::string& name) {
  if (name == "f64") return std::make_pair(at::kDouble, std::optional<at::ScalarType>());
  if (name == "f32") return std::make_pair(at::kFloat, std::optional<at::ScalarType>());
  if (name == "bf16") return std::make_pair(at::kFloat, std::optional<at::ScalarType>(at::kBFloat16));
  return InvalidArgumentError("--dtype '" + name + "': expected f64, f32 or bf16");
}

// `images` [S,3,H,W] from a safetensors file, or from a folder of images preprocessed like the
// official loader (crop / pad to --image-size).
Result<at::Tensor> ReadImages(const Flags& flags) {
  const std::string path = flags.Get("images");
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) {
#ifdef COLON3R_HAVE_DATA
    ASSIGN_OR_RETURN(const data::Sequence seq, data::ReadVideo(path));
    data::PrepareOptions prepare;
    ASSIGN_OR_RETURN(const long long size, flags.GetInt("image-size"));
    prepare.image_size = static_cast<int>(size);
    const std::string mode = flags.Get("mode");
    if (mode == "pad") {
      prepare.mode = data::ResizeMode::kPad;
    } else if (mode != "crop") {
      return InvalidArgumentError("--mode '" + mode + "': expected crop or pad");
    }
    prepare.resample_scaramuzza = false;
    ASSIGN_OR_RETURN(const data::WindowTensors w, data::PrepareWindow(seq, prepare));
    return w.images;
#else
    return UnimplementedError("--images " + path + ": reading image folders needs colon3r::data");
#endif
  }
  ASSIGN_OR_RETURN(SafetensorsFile images_file, SafetensorsFile::Open(path));
  ASSIGN_OR_RETURN(at::Tensor images, ReadTensor(images_file, "images", DType::kF32));
  if (images.dim() != 4 && images.dim() != 5) {
    return InvalidArgumentError(path + ": tensor 'images' has " + std::to_string(images.dim()) +
                                " dims, expected [S,3,H,W] or [1,S,3,H,W] in [0,1]");
  }
  return images;
}

Status RunPredict(const Flags& flags) {
  auto log = GetLogger("predict");
  ASSIGN_OR_RETURN(const auto dtypes, ParseModelDtype(flags.Get("dtype")));
  const at::ScalarType dtype = dtypes.first;
  const std::string device_name = flags.Get("device");
  if (device_name != "cpu" && device_name != "cuda") {
    return InvalidArgumentError("--device '" + device_name + "': expected cpu or cuda");
  }
  if (device_name == "cuda" && !CudaAvailable()) {
    return UnavailableError("--device cuda: this build or machine has no CUDA device");
  }
  if (dtypes.second && device_name != "cuda") {
    return InvalidArgumentError("--dtype bf16 (aggregator under autocast) needs --device cuda");
  }
  const std::string images_path = flags.Get("images");
  ASSIGN_OR_RETURN(const at::Tensor images, ReadImages(flags));
  // The attention kernel is chosen explicitly: per call the fastest fused one for bf16 (kAuto),
  // the exact math kernel otherwise (parity with the official float32 / float64 numbers).
  RETURN_IF_ERROR(
      SetAttentionBackend(dtypes.second ? AttentionBackend::kAuto : AttentionBackend::kMath));
  ASSIGN_OR_RETURN(std::shared_ptr<model::Vggt> vggt, model::LoadVggt(flags.Get("weights"), dtype));
  vggt->eval();
  if (device_name == "cuda") vggt->to(at::Device(at::kCUDA));
  const at::Device device = device_name == "cuda" ? at::Device(at::kCUDA) : at::Device(at::kCPU);
  c10::NoGradGuard no_grad;
  model::VggtForwardOptions forward;
  forward.autocast_dtype = dtypes.second;
  ASSIGN_OR_RETURN(model::VggtOutput out, vggt->Forward(images.to(device), forward));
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
          "[--dtype f64|f32|bf16] [--device cpu|cuda] [--image-size N] [--mode crop|pad]",
          {{"weights", "VGGT weights (official model.safetensors or a Colon3R checkpoint)", false,
            true, ""},
           {"images",
            "safetensors file with `images` [S,3,H,W] or [1,S,3,H,W], or a folder of images",
            false, true, ""},
           {"image-size", "image folders: model input width (VGGT's loader)", false, false, "518"},
           {"mode", "image folders: crop or pad (VGGT's loader modes)", false, false, "crop"},
           {"out", "output safetensors file", false, true, ""},
           {"dtype", "f64, f32, or bf16 (CUDA: aggregator under bf16 autocast, heads f32)", false,
            false, "f32"},
           {"device", "cpu or cuda", false, false, "cpu"}},
          &RunPredict};
}

}  // namespace colon3r::cli
