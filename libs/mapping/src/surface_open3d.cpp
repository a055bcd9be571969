// The only file that includes Open3D (its headers are heavy): everything else sees
// surface_volume.hpp.
#include "surface_volume.hpp"

#include <ATen/ATen.h>

#include <algorithm>
#include <cmath>
#include <cstring>

#if COLON3R_HAVE_OPEN3D
#include <open3d/camera/PinholeCameraIntrinsic.h>
#include <open3d/geometry/Image.h>
#include <open3d/geometry/RGBDImage.h>
#include <open3d/geometry/TriangleMesh.h>
#include <open3d/pipelines/integration/ScalableTSDFVolume.h>
#endif

#include "colon3r/core/check.hpp"

namespace colon3r::mapping {

#if COLON3R_HAVE_OPEN3D

namespace {

namespace o3d = open3d;

// depth [H,W] -> a float Open3D image, non-finite and negative depth set to 0 (no measurement).
o3d::geometry::Image DepthImage(const at::Tensor& depth, double scale) {
  const at::Tensor d = depth.detach().to(at::kCPU, at::kFloat).contiguous();
  const int h = static_cast<int>(d.size(0)), w = static_cast<int>(d.size(1));
  o3d::geometry::Image image;
  image.Prepare(w, h, 1, 4);
  const float* src = d.data_ptr<float>();
  float* dst = image.PointerAs<float>();
  for (int64_t i = 0; i < static_cast<int64_t>(w) * h; ++i) {
    dst[i] = std::isfinite(src[i]) && src[i] > 0 ? static_cast<float>(scale * src[i]) : 0.0f;
  }
  return image;
}

o3d::geometry::Image ColorImage(const at::Tensor& colors) {
  const at::Tensor c = colors.detach().to(at::kCPU, at::kByte).contiguous();
  o3d::geometry::Image image;
  image.Prepare(static_cast<int>(c.size(1)), static_cast<int>(c.size(0)), 3, 1);
  std::memcpy(image.data_.data(), c.data_ptr<uint8_t>(), image.data_.size());
  return image;
}

}  // namespace

struct SurfaceVolume::Impl {
  Impl(double voxel_cm, double truncation_cm)
      : volume(voxel_cm, truncation_cm, o3d::pipelines::integration::TSDFVolumeColorType::RGB8) {}
  o3d::pipelines::integration::ScalableTSDFVolume volume;
  int64_t frames = 0;
};

bool SurfaceVolume::Available() { return true; }

SurfaceVolume::SurfaceVolume(double voxel_cm, double truncation_cm)
    : impl_(std::make_unique<Impl>(voxel_cm, truncation_cm)) {}

void SurfaceVolume::Integrate(const at::Tensor& depth, const at::Tensor& colors,
                              const Eigen::Matrix3d& intrinsics,
                              const geometry::Sim3& map_from_camera) {
  COLON3R_CHECK(depth.dim() == 2 && colors.dim() == 3 && colors.size(0) == depth.size(0) &&
                colors.size(1) == depth.size(1) && colors.size(2) == 3)
      << "depth " << depth.sizes() << ", colours " << colors.sizes();
  // A similarity camera-to-map is the rigid [R|t] of a camera whose depth is scaled by s.
  const o3d::geometry::Image d = DepthImage(depth, map_from_camera.s);
  const o3d::geometry::Image c = ColorImage(colors);
  const auto rgbd = o3d::geometry::RGBDImage::CreateFromColorAndDepth(
      c, d, /*depth_scale=*/1.0, /*depth_trunc=*/1e30, /*convert_rgb_to_intensity=*/false);
  const o3d::camera::PinholeCameraIntrinsic camera(
      d.width_, d.height_, intrinsics(0, 0), intrinsics(1, 1), intrinsics(0, 2), intrinsics(1, 2));
  Eigen::Matrix4d camera_from_map = Eigen::Matrix4d::Identity();
  camera_from_map.topLeftCorner<3, 3>() = map_from_camera.R.transpose();
  camera_from_map.topRightCorner<3, 1>() = -map_from_camera.R.transpose() * map_from_camera.t;
  impl_->volume.Integrate(*rgbd, camera, camera_from_map);
  ++impl_->frames;
}

std::optional<GlobalMap::Mesh> SurfaceVolume::Extract() const {
  if (impl_->frames == 0) return std::nullopt;
  const auto mesh = impl_->volume.ExtractTriangleMesh();
  const int64_t v = static_cast<int64_t>(mesh->vertices_.size());
  const int64_t f = static_cast<int64_t>(mesh->triangles_.size());
  const bool colored = mesh->vertex_colors_.size() == mesh->vertices_.size();
  GlobalMap::Mesh out;
  out.vertices = at::empty({v, 3}, at::kFloat);
  out.colors = at::empty({v, 3}, at::kByte);
  out.faces = at::empty({f, 3}, at::kInt);
  float* vp = out.vertices.data_ptr<float>();
  uint8_t* cp = out.colors.data_ptr<uint8_t>();
  int32_t* fp = out.faces.data_ptr<int32_t>();
  for (int64_t i = 0; i < v; ++i) {
    for (int k = 0; k < 3; ++k) {
      vp[3 * i + k] = static_cast<float>(mesh->vertices_[static_cast<size_t>(i)][k]);
      const double c = colored ? mesh->vertex_colors_[static_cast<size_t>(i)][k] : 0.5;
      cp[3 * i + k] = static_cast<uint8_t>(std::lround(255.0 * std::clamp(c, 0.0, 1.0)));
    }
  }
  for (int64_t i = 0; i < f; ++i) {
    for (int k = 0; k < 3; ++k) fp[3 * i + k] = mesh->triangles_[static_cast<size_t>(i)][k];
  }
  return out;
}

#else  // no Open3D: no surface

struct SurfaceVolume::Impl {};

bool SurfaceVolume::Available() { return false; }

SurfaceVolume::SurfaceVolume(double /*voxel_cm*/, double /*truncation_cm*/)
    : impl_(std::make_unique<Impl>()) {}

void SurfaceVolume::Integrate(const at::Tensor& /*depth*/, const at::Tensor& /*colors*/,
                              const Eigen::Matrix3d& /*intrinsics*/,
                              const geometry::Sim3& /*map_from_camera*/) {}

std::optional<GlobalMap::Mesh> SurfaceVolume::Extract() const { return std::nullopt; }

#endif  // COLON3R_HAVE_OPEN3D

SurfaceVolume::~SurfaceVolume() = default;
SurfaceVolume::SurfaceVolume(SurfaceVolume&&) noexcept = default;
SurfaceVolume& SurfaceVolume::operator=(SurfaceVolume&&) noexcept = default;

}  // namespace colon3r::mapping
