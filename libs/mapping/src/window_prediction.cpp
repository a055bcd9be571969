#include "colon3r/mapping/window_prediction.hpp"

#include <ATen/ATen.h>

#include "colon3r/geometry/camera_models.hpp"
#include "colon3r/geometry/depth.hpp"

namespace colon3r::mapping {
namespace {

Status CheckBatchOne(const at::Tensor& t, const std::string& name, int64_t dims, int64_t frames) {
  if (!t.defined() || t.dim() != dims || t.size(0) != 1 || t.size(1) != frames) {
    return InvalidArgumentError("prediction tensor '" + name + "': expected [1," +
                                std::to_string(frames) + ",...] with " + std::to_string(dims) +
                                " dimensions" +
                                (t.defined() ? ", got " + std::to_string(t.dim()) + " dimensions"
                                             : ", got none"));
  }
  return OkStatus();
}

}  // namespace

Result<WindowPrediction> ToWindowPrediction(const model::VggtOutput& out, const at::Tensor& images,
                                            std::vector<int64_t> frame_ids,
                                            std::vector<double> timestamps, std::string sequence,
                                            int64_t teacher_version) {
  if (!images.defined() || images.dim() != 4 || images.size(1) != 3) {
    return InvalidArgumentError("window images: expected [S,3,H,W]");
  }
  const int64_t s = images.size(0), h = images.size(2), w = images.size(3);
  if (static_cast<int64_t>(frame_ids.size()) != s || static_cast<int64_t>(timestamps.size()) != s) {
    return InvalidArgumentError("window of " + std::to_string(s) + " frames has " +
                                std::to_string(frame_ids.size()) + " frame ids and " +
                                std::to_string(timestamps.size()) + " timestamps");
  }
  RETURN_IF_ERROR(CheckBatchOne(out.depth, "depth", 5, s));
  RETURN_IF_ERROR(CheckBatchOne(out.depth_conf, "depth_conf", 4, s));
  RETURN_IF_ERROR(CheckBatchOne(out.extrinsics, "extrinsics", 4, s));
  RETURN_IF_ERROR(CheckBatchOne(out.intrinsics, "intrinsics", 4, s));
  if (out.depth.size(2) != h || out.depth.size(3) != w) {
    return InvalidArgumentError("prediction tensor 'depth': " + std::to_string(out.depth.size(2)) +
                                "x" + std::to_string(out.depth.size(3)) +
                                " pixels, the images have " + std::to_string(h) + "x" +
                                std::to_string(w));
  }
  WindowPrediction p;
  p.sequence = std::move(sequence);
  p.frame_ids = std::move(frame_ids);
  p.timestamps = std::move(timestamps);
  p.teacher_version = teacher_version;
  p.depth = out.depth[0].squeeze(-1).to(at::kCPU, at::kFloat).contiguous();
  p.confidence = out.depth_conf[0].to(at::kCPU, at::kFloat).contiguous();
  p.extrinsics = out.extrinsics[0].to(at::kCPU, at::kFloat).contiguous();
  p.intrinsics = out.intrinsics[0].to(at::kCPU, at::kFloat).contiguous();
  ASSIGN_OR_RETURN(const geometry::PinholeCameras cameras,
                   geometry::PinholeCameras::Create(p.intrinsics, w, h));
  p.points = geometry::DepthToWorldPoints(p.depth, p.extrinsics, cameras).contiguous();
  p.colors = (images.to(at::kCPU, at::kFloat).clamp(0, 1) * 255.0)
                 .round()
                 .to(at::kByte)
                 .permute({0, 2, 3, 1})
                 .contiguous();
  return p;
}

}  // namespace colon3r::mapping
