#include "colon3r/data/preprocess.hpp"

#include <opencv2/imgproc.hpp>

#include <cmath>
#include <cstring>

#include "colon3r/geometry/scaramuzza.hpp"
#include "io_util.hpp"

namespace colon3r::data {
namespace {

// Python's round(): half to even.
int RoundHalfEven(double x) { return static_cast<int>(std::nearbyint(x)); }

cv::Mat ResizeCropPad(const cv::Mat& image, const ImageTransform& t, int interpolation,
                      const cv::Scalar& pad_value) {
  cv::Mat resized;
  if (image.cols == t.resized_width && image.rows == t.resized_height) {
    resized = image.clone();
  } else {
    cv::resize(image, resized, cv::Size(t.resized_width, t.resized_height), 0, 0, interpolation);
  }
  if (t.crop_top > 0 || resized.rows > t.out_height || resized.cols > t.out_width) {
    resized = resized(cv::Rect(0, t.crop_top, t.out_width, t.out_height)).clone();
  }
  if (t.pad_top > 0 || t.pad_left > 0 || resized.rows < t.out_height ||
      resized.cols < t.out_width) {
    cv::Mat padded;
    cv::copyMakeBorder(resized, padded, t.pad_top, t.out_height - t.resized_height - t.pad_top,
                       t.pad_left, t.out_width - t.resized_width - t.pad_left, cv::BORDER_CONSTANT,
                       pad_value);
    return padded;
  }
  return resized;
}

std::vector<cv::Mat> MapAll(const std::vector<cv::Mat>& images, const ImageTransform& t,
                            int interpolation, const cv::Scalar& pad) {
  std::vector<cv::Mat> out;
  out.reserve(images.size());
  for (const cv::Mat& m : images) out.push_back(ResizeCropPad(m, t, interpolation, pad));
  return out;
}

bool IsScaramuzza(const CameraSpec& c) { return c.model == CameraSpec::Model::kScaramuzza; }

}  // namespace

Status PreprocessOptions::Validate() const {
  if (patch_size < 1) {
    return InvalidArgumentError("PreprocessOptions.patch_size = " + std::to_string(patch_size) +
                                ", expected >= 1");
  }
  if (target_size < patch_size || target_size % patch_size != 0) {
    return InvalidArgumentError("PreprocessOptions.target_size = " + std::to_string(target_size) +
                                ", expected a positive multiple of patch_size " +
                                std::to_string(patch_size));
  }
  return OkStatus();
}

Result<ImageTransform> ComputeVggtTransform(int width, int height,
                                            const PreprocessOptions& options) {
  RETURN_IF_ERROR(options.Validate());
  if (width <= 0 || height <= 0) {
    return InvalidArgumentError("image size " + std::to_string(width) + "x" +
                                std::to_string(height) + ", expected positive");
  }
  const int target = options.target_size, patch = options.patch_size;
  ImageTransform t;
  t.in_width = width;
  t.in_height = height;
  if (options.mode == ResizeMode::kCrop || width >= height) {
    t.resized_width = target;
    t.resized_height =
        RoundHalfEven(height * (static_cast<double>(target) / width) / patch) * patch;
  } else {
    t.resized_height = target;
    t.resized_width = RoundHalfEven(width * (static_cast<double>(target) / height) / patch) * patch;
  }
  if (t.resized_width <= 0 || t.resized_height <= 0) {
    return InvalidArgumentError("image size " + std::to_string(width) + "x" +
                                std::to_string(height) + " rounds to a side of 0 pixels at " +
                                std::to_string(target));
  }
  t.scale_x = static_cast<double>(t.resized_width) / width;
  t.scale_y = static_cast<double>(t.resized_height) / height;
  t.offset_x = 0.5 * (t.scale_x - 1.0);
  t.offset_y = 0.5 * (t.scale_y - 1.0);
  if (options.mode == ResizeMode::kCrop) {
    t.out_width = t.resized_width;
    t.out_height = std::min(t.resized_height, target);
    t.crop_top = t.resized_height > target ? (t.resized_height - target) / 2 : 0;
    t.offset_y -= t.crop_top;
  } else {
    t.out_width = t.out_height = target;
    t.pad_top = (target - t.resized_height) / 2;
    t.pad_left = (target - t.resized_width) / 2;
    t.offset_x += t.pad_left;
    t.offset_y += t.pad_top;
  }
  return t;
}

Result<CameraSpec> TransformCamera(const CameraSpec& camera, const ImageTransform& t) {
  if (camera.width != t.in_width || camera.height != t.in_height) {
    return InvalidArgumentError("camera is " + std::to_string(camera.width) + "x" +
                                std::to_string(camera.height) + ", the transform expects " +
                                std::to_string(t.in_width) + "x" + std::to_string(t.in_height));
  }
  CameraSpec out = camera;
  out.width = t.out_width;
  out.height = t.out_height;
  out.fx = t.scale_x * camera.fx;
  out.fy = t.scale_y * camera.fy;
  out.cx = t.scale_x * camera.cx + t.offset_x;
  out.cy = t.scale_y * camera.cy + t.offset_y;
  geometry::ScaramuzzaParams& p = out.scaramuzza;
  p.width = t.out_width;
  p.height = t.out_height;
  if (IsScaramuzza(camera)) {
    const geometry::ScaramuzzaParams& q = camera.scaramuzza;
    const double s = t.scale_y, r = t.scale_x / t.scale_y;
    p.cx = t.scale_x * q.cx + t.offset_x;
    p.cy = t.scale_y * q.cy + t.offset_y;
    p.a0 = q.a0 * s;
    p.a1 = q.a1;
    p.a2 = q.a2 / s;
    p.a3 = q.a3 / (s * s);
    p.a4 = q.a4 / (s * s * s);
    p.c = q.c * r;
    if (q.stretch == geometry::ScaramuzzaParams::Stretch::kRenderer) {
      p.e = q.e * r;
      p.d = q.d;
    } else {
      p.d = q.d * r;
      p.e = q.e;
    }
  }
  return out;
}

Result<Sequence> ApplyImageTransform(const Sequence& seq, const ImageTransform& t) {
  RETURN_IF_ERROR(internal::ValidateSequence(seq));
  Sequence out;
  out.name = seq.name;
  out.timestamps_s = seq.timestamps_s;
  out.world_to_camera = seq.world_to_camera;
  out.mesh = seq.mesh;
  const bool shrink = t.scale_x <= 1.0 && t.scale_y <= 1.0;
  out.rgb = MapAll(seq.rgb, t, shrink ? cv::INTER_AREA : cv::INTER_CUBIC, cv::Scalar::all(255));
  out.depth_cm = MapAll(seq.depth_cm, t, cv::INTER_NEAREST_EXACT, cv::Scalar::all(0));
  out.valid = MapAll(seq.valid, t, cv::INTER_NEAREST_EXACT, cv::Scalar::all(0));
  out.normals = MapAll(seq.normals, t, cv::INTER_NEAREST_EXACT, cv::Scalar::all(0));
  out.specular = MapAll(seq.specular, t, cv::INTER_NEAREST_EXACT, cv::Scalar::all(0));
  CameraSpec camera = seq.camera;
  if (camera.width == 0 && camera.height == 0) {
    camera.width = seq.rgb[0].cols;
    camera.height = seq.rgb[0].rows;
  }
  ASSIGN_OR_RETURN(out.camera, TransformCamera(camera, t));
  return out;
}

Result<Sequence> PreprocessSequence(const Sequence& seq, const PreprocessOptions& options) {
  if (seq.size() == 0) return InvalidArgumentError("sequence '" + seq.name + "' has no frames");
  ASSIGN_OR_RETURN(const ImageTransform t,
                   ComputeVggtTransform(seq.rgb[0].cols, seq.rgb[0].rows, options));
  return ApplyImageTransform(seq, t);
}

Result<CameraSpec> MakeVirtualPinhole(const CameraSpec& source,
                                      const VirtualPinholeOptions& options) {
  if (!IsScaramuzza(source)) {
    return InvalidArgumentError("MakeVirtualPinhole: the source camera is not Scaramuzza");
  }
  RETURN_IF_ERROR(source.scaramuzza.Validate());
  CameraSpec out;
  out.model = CameraSpec::Model::kPinhole;
  out.width = options.width > 0 ? options.width : source.width;
  out.height = options.height > 0 ? options.height : source.height;
  if (options.focal_px < 0) {
    return InvalidArgumentError(
        "VirtualPinholeOptions.focal_px = " + std::to_string(options.focal_px) + ", expected >= 0");
  }
  const double focal = options.focal_px > 0
                           ? options.focal_px
                           : source.scaramuzza.a0 * out.width / static_cast<double>(source.width);
  out.fx = out.fy = focal;
  out.cx = (out.width - 1) / 2.0;
  out.cy = (out.height - 1) / 2.0;
  out.scaramuzza.width = out.width;
  out.scaramuzza.height = out.height;
  return out;
}

Result<Sequence> ResampleToPinhole(const Sequence& seq, const CameraSpec& pinhole) {
  RETURN_IF_ERROR(internal::ValidateSequence(seq));
  if (!IsScaramuzza(seq.camera)) {
    return InvalidArgumentError("ResampleToPinhole: sequence '" + seq.name +
                                "' does not have a Scaramuzza camera");
  }
  if (pinhole.model != CameraSpec::Model::kPinhole || !(pinhole.fx > 0) || !(pinhole.fy > 0) ||
      pinhole.width <= 0 || pinhole.height <= 0) {
    return InvalidArgumentError(
        "ResampleToPinhole: target camera must be a pinhole with fx, fy > 0 "
        "and a positive size");
  }
  geometry::ScaramuzzaParams params = seq.camera.scaramuzza;
  params.width = seq.camera.width;
  params.height = seq.camera.height;
  RETURN_IF_ERROR(params.Validate());
  const int w = pinhole.width, h = pinhole.height;
  const int sw = seq.camera.width, sh = seq.camera.height;
  cv::Mat map_x(h, w, CV_32FC1), map_y(h, w, CV_32FC1);
  cv::Mat nearest(h, w, CV_32SC1);  // source pixel index, -1 = outside
  for (int v = 0; v < h; ++v) {
    for (int u = 0; u < w; ++u) {
      const Eigen::Vector3d ray((u - pinhole.cx) / pinhole.fx, (v - pinhole.cy) / pinhole.fy, 1.0);
      const auto px = geometry::ScaramuzzaProjectScalar(params, ray);
      float mx = -1e6f, my = -1e6f;
      int index = -1;
      if (px.has_value() && std::isfinite(px->x()) && std::isfinite(px->y())) {
        mx = static_cast<float>(px->x());
        my = static_cast<float>(px->y());
        const long iu = std::lround(px->x()), iv = std::lround(px->y());
        if (iu >= 0 && iu < sw && iv >= 0 && iv < sh) index = static_cast<int>(iv * sw + iu);
      }
      map_x.at<float>(v, u) = mx;
      map_y.at<float>(v, u) = my;
      nearest.at<int>(v, u) = index;
    }
  }
  auto sample_nearest = [&](const cv::Mat& src) {
    cv::Mat dst(h, w, src.type(), cv::Scalar::all(0));
    const size_t elem = src.elemSize();
    for (int v = 0; v < h; ++v) {
      for (int u = 0; u < w; ++u) {
        const int index = nearest.at<int>(v, u);
        if (index < 0) continue;
        std::memcpy(dst.ptr(v, u), src.ptr(index / sw, index % sw), elem);
      }
    }
    return dst;
  };
  Sequence out;
  out.name = seq.name;
  out.camera = pinhole;
  out.timestamps_s = seq.timestamps_s;
  out.world_to_camera = seq.world_to_camera;
  out.mesh = seq.mesh;
  for (const cv::Mat& rgb : seq.rgb) {
    cv::Mat dst;
    cv::remap(rgb, dst, map_x, map_y, cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar::all(0));
    out.rgb.push_back(dst);
  }
  for (const cv::Mat& m : seq.depth_cm) out.depth_cm.push_back(sample_nearest(m));
  for (const cv::Mat& m : seq.valid) out.valid.push_back(sample_nearest(m));
  for (const cv::Mat& m : seq.normals) out.normals.push_back(sample_nearest(m));
  for (const cv::Mat& m : seq.specular) out.specular.push_back(sample_nearest(m));
  return out;
}

}  // namespace colon3r::data
