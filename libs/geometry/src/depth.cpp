#include "colon3r/geometry/depth.hpp"

#include "colon3r/core/check.hpp"
#include "colon3r/geometry/se3.hpp"
#include "tensor_util.hpp"

namespace colon3r::geometry {

using internal::ShapeString;

at::Tensor DepthToCameraPoints(const at::Tensor& depth, const CameraModel& camera) {
  COLON3R_CHECK(depth.defined() && depth.dim() == 3 && depth.size(1) == camera.height() &&
                depth.size(2) == camera.width())
      << "depth: expected [S," << camera.height() << "," << camera.width() << "] (" << camera.Name()
      << " camera), got " << ShapeString(depth);
  const int64_t s = depth.size(0), h = depth.size(1), w = depth.size(2);
  const at::Tensor pixels =
      PixelGrid(h, w, depth.options()).reshape({1, h * w, 2}).expand({s, h * w, 2});
  const at::Tensor frames = at::arange(s, depth.options().dtype(at::kLong));
  return camera.Unproject(pixels, depth.reshape({s, h * w}), frames).reshape({s, h, w, 3});
}

at::Tensor DepthToWorldPoints(const at::Tensor& depth, const at::Tensor& extrinsics,
                              const CameraModel& camera) {
  const at::Tensor points = DepthToCameraPoints(depth, camera);
  const int64_t s = depth.size(0), h = depth.size(1), w = depth.size(2);
  COLON3R_CHECK(extrinsics.defined() && extrinsics.dim() == 3 && extrinsics.size(0) == s &&
                extrinsics.size(1) == 3 && extrinsics.size(2) == 4)
      << "extrinsics: expected [" << s << ",3,4], got " << ShapeString(extrinsics);
  const at::Tensor cam = points.reshape({s, h * w, 3});
  const at::Tensor world = TransformPoints(InvertExtrinsics(extrinsics.to(depth.options())), cam);
  return world.reshape({s, h, w, 3});
}

}  // namespace colon3r::geometry
