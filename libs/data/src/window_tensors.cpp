#include "colon3r/data/window_tensors.hpp"

#include <c10/core/GradMode.h>

#include <cstring>
#include <string>
#include <vector>

#include "colon3r/geometry/camera_models.hpp"
#include "colon3r/geometry/depth.hpp"
#include "colon3r/geometry/se3.hpp"

namespace colon3r::data {
namespace {

std::string FrameName(const Sequence& seq, size_t k) {
  return "sequence '" + seq.name + "' frame " + std::to_string(k);
}

// cv::Mat (continuous copy) -> tensor of `shape` in float32.
at::Tensor MatToTensor(const cv::Mat& mat, int cv_type_float, std::vector<int64_t> shape) {
  cv::Mat f;
  mat.convertTo(f, cv_type_float);
  if (!f.isContinuous()) f = f.clone();
  return at::from_blob(f.data, shape, at::kFloat).clone();
}

}  // namespace

Result<WindowTensors> ToWindowTensors(const Sequence& seq, int64_t start) {
  c10::NoGradGuard no_grad;
  if (seq.size() == 0) return InvalidArgumentError("sequence '" + seq.name + "' has no frames");
  const int h = seq.rgb[0].rows, w = seq.rgb[0].cols;
  const int64_t s = static_cast<int64_t>(seq.size());
  WindowTensors out;
  out.sequence = seq.name;
  out.start = start;
  std::vector<at::Tensor> images;
  for (size_t k = 0; k < seq.size(); ++k) {
    const cv::Mat& rgb = seq.rgb[k];
    if (rgb.type() != CV_8UC3 || rgb.rows != h || rgb.cols != w) {
      return InvalidArgumentError(FrameName(seq, k) + ": RGB must be CV_8UC3 of " +
                                  std::to_string(w) + "x" + std::to_string(h) + " like frame 0");
    }
    images.push_back(MatToTensor(rgb, CV_32FC3, {h, w, 3}).permute({2, 0, 1}) / 255.0);
  }
  out.images = at::stack(images).contiguous();

  const bool pinhole = seq.camera.model == CameraSpec::Model::kPinhole && seq.camera.fx > 0 &&
                       seq.camera.fy > 0;
  if (pinhole) {
    const at::Tensor k = at::tensor({seq.camera.fx, 0.0, seq.camera.cx, 0.0, seq.camera.fy,
                                     seq.camera.cy, 0.0, 0.0, 1.0},
                                    at::kDouble)
                             .view({1, 3, 3});
    out.intrinsics = k.expand({s, 3, 3}).to(at::kFloat).contiguous();
  }
  if (seq.has_depth()) {
    if (seq.depth_cm.size() != seq.size()) {
      return InvalidArgumentError("sequence '" + seq.name + "': " +
                                  std::to_string(seq.depth_cm.size()) + " depth maps for " +
                                  std::to_string(s) + " frames");
    }
    std::vector<at::Tensor> depths;
    for (size_t k = 0; k < seq.size(); ++k) {
      const cv::Mat& d = seq.depth_cm[k];
      if (d.rows != h || d.cols != w || d.channels() != 1) {
        return InvalidArgumentError(FrameName(seq, k) + ": depth must be one channel of " +
                                    std::to_string(w) + "x" + std::to_string(h));
      }
      depths.push_back(MatToTensor(d, CV_32FC1, {h, w}));
    }
    at::Tensor depth = at::stack(depths);
    at::Tensor valid = at::isfinite(depth) & (depth > 0);
    if (seq.valid.size() == seq.size()) {
      std::vector<at::Tensor> masks;
      for (const cv::Mat& m : seq.valid) masks.push_back(MatToTensor(m, CV_32FC1, {h, w}) > 0);
      valid = valid & at::stack(masks);
    }
    out.depth = at::where(valid, depth, at::zeros_like(depth));
    out.valid = valid;
  }
  if (seq.has_poses()) {
    if (seq.world_to_camera.size() != seq.size()) {
      return InvalidArgumentError("sequence '" + seq.name + "': " +
                                  std::to_string(seq.world_to_camera.size()) + " poses for " +
                                  std::to_string(s) + " frames");
    }
    at::Tensor poses = at::empty({s, 3, 4}, at::kDouble);
    for (int64_t k = 0; k < s; ++k) {
      const Pose& p = seq.world_to_camera[static_cast<size_t>(k)];
      for (int r = 0; r < 3; ++r) {
        for (int c = 0; c < 4; ++c) poses[k][r][c] = p(r, c);
      }
    }
    // Relative to frame 0: T_k T_0^-1 (world = first camera).
    const at::Tensor first_inv = geometry::InvertExtrinsics(poses[0]).unsqueeze(0).expand({s, 3, 4});
    const at::Tensor relative = geometry::ComposeExtrinsics(poses, first_inv);
    out.extrinsics = relative.to(at::kFloat).contiguous();
    if (out.has_depth()) {
      std::unique_ptr<geometry::CameraModel> camera;
      if (pinhole) {
        ASSIGN_OR_RETURN(geometry::PinholeCameras p,
                         geometry::PinholeCameras::Create(out.intrinsics.to(at::kDouble), w, h));
        camera = std::make_unique<geometry::PinholeCameras>(std::move(p));
      } else if (seq.camera.model == CameraSpec::Model::kScaramuzza) {
        geometry::ScaramuzzaParams params = seq.camera.scaramuzza;
        params.width = w;
        params.height = h;
        ASSIGN_OR_RETURN(geometry::ScaramuzzaCamera sc, geometry::ScaramuzzaCamera::Create(params));
        camera = std::make_unique<geometry::ScaramuzzaCamera>(std::move(sc));
      }
      if (camera != nullptr) {
        const at::Tensor points = geometry::DepthToWorldPoints(out.depth.to(at::kDouble), relative,
                                                               *camera);
        out.world_points =
            at::where(out.valid.unsqueeze(-1), points, at::zeros_like(points)).to(at::kFloat);
      }
    }
  }
  return out;
}

Result<WindowTensors> PrepareWindow(const Sequence& seq, const PrepareOptions& options,
                                    int64_t start) {
  const Sequence* current = &seq;
  Sequence resampled;
  if (options.resample_scaramuzza && seq.camera.model == CameraSpec::Model::kScaramuzza) {
    ASSIGN_OR_RETURN(const CameraSpec pinhole, MakeVirtualPinhole(seq.camera));
    ASSIGN_OR_RETURN(resampled, ResampleToPinhole(seq, pinhole));
    current = &resampled;
  }
  PreprocessOptions pre;
  pre.mode = options.mode;
  pre.target_size = options.image_size;
  pre.patch_size = options.patch_size;
  ASSIGN_OR_RETURN(const Sequence prepared, PreprocessSequence(*current, pre));
  return ToWindowTensors(prepared, start);
}

}  // namespace colon3r::data
