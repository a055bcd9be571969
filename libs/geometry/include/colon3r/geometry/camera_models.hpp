// Camera models, batched on at::Tensor. Conventions everywhere in Colon3R:
//  * camera frame = OpenCV axes: x right, y down, z forward; depth = camera-axis z (cm for data,
//    the model's unit for predictions), never range;
//  * pixel coordinates (u = column, v = row) with the centre of pixel (0,0) at (0,0) (no +0.5);
//  * poses are world-to-camera extrinsics [R|t]: X_cam = R X_world + t.
// Tensors may be float32 or float64 on any device; outputs keep the input dtype and device.
#pragma once

#include <ATen/ATen.h>

#include <memory>
#include <string>

#include "colon3r/core/status.hpp"

namespace colon3r::geometry {

// Result of projecting camera-frame points.
struct Projection {
  at::Tensor pixels;  // [...,2] (u, v); unspecified where !valid
  at::Tensor depth;   // [...]   camera-axis z of the point
  at::Tensor valid;   // [...]   bool: z > 0 (pinhole) / inside the model's domain (Scaramuzza),
                      //         finite; NOT an image-bounds test (see InImage)
};

// A camera model for the frames of one window. `frames` ([N] int64, values in [0, S)) selects,
// per leading row of the point/pixel tensors, whose intrinsics to use; models with one set of
// intrinsics for every frame ignore it.
class CameraModel {
 public:
  virtual ~CameraModel() = default;
  virtual std::string Name() const = 0;   // "pinhole" / "scaramuzza"
  virtual int64_t width() const = 0;      // image size in pixels
  virtual int64_t height() const = 0;
  // pixels [N,M,2], depth [N,M] (camera-axis) -> camera-frame points [N,M,3].
  virtual at::Tensor Unproject(const at::Tensor& pixels, const at::Tensor& depth,
                               const at::Tensor& frames) const = 0;
  // points [N,M,3] in camera frames -> Projection with pixels [N,M,2], depth/valid [N,M].
  virtual Projection Project(const at::Tensor& points, const at::Tensor& frames) const = 0;
};

// Pinhole cameras, one K [S,3,3] per frame (no skew: K = [[fx,0,cx],[0,fy,cy],[0,0,1]]).
class PinholeCameras final : public CameraModel {
 public:
  // InvalidArgument when K is not [S,3,3] or a focal length is not > 0.
  static Result<PinholeCameras> Create(at::Tensor intrinsics, int64_t width, int64_t height);
  // Create without reading the device (for a CUDA graph): the shape, dtype and size checks only;
  // *bad_focal = the count of focal lengths non-finite or <= 0 (0-dim int64 on K's device), for
  // the caller to read with its other values and refuse the cameras when it is not 0.
  static Result<PinholeCameras> CreateUnread(at::Tensor intrinsics, int64_t width, int64_t height,
                                             at::Tensor* bad_focal);
  std::string Name() const override { return "pinhole"; }
  int64_t width() const override { return width_; }
  int64_t height() const override { return height_; }
  const at::Tensor& intrinsics() const { return intrinsics_; }
  at::Tensor Unproject(const at::Tensor& pixels, const at::Tensor& depth,
                       const at::Tensor& frames) const override;
  Projection Project(const at::Tensor& points, const at::Tensor& frames) const override;

 private:
  PinholeCameras(at::Tensor k, int64_t w, int64_t h) : intrinsics_(std::move(k)), width_(w), height_(h) {}
  at::Tensor intrinsics_;
  int64_t width_, height_;
};

// Scaramuzza omnidirectional parameters as C3VD calibrates them (DATASETS.md §1.6).
struct ScaramuzzaParams {
  int64_t width = 1350, height = 1080;
  double cx = 0, cy = 0;
  double a0 = 1, a1 = 0, a2 = 0, a3 = 0, a4 = 0;  // a1 is read and discarded (renderer)
  double c = 1, d = 0, e = 0;                     // stretch (affine) matrix entries
  // Stretch matrix A for (u - cx, v - cy) = A (x'', y''):
  //   kRenderer (default, how the GT was rendered): A = [[c, e], [d, 1]];
  //   kOCamCalib (the official Python example):     A = [[c, d], [e, 1]].
  enum class Stretch { kRenderer, kOCamCalib } stretch = Stretch::kRenderer;

  // The C3VD v1 (Olympus CF-HQ190L) calibration of DATASETS.md §1.6.
  static ScaramuzzaParams C3vdV1();
  // InvalidArgument naming the field for a0 <= 0, a singular stretch matrix, size <= 0.
  Status Validate() const;
};

// The Scaramuzza model on tensors (one calibration shared by every frame).
class ScaramuzzaCamera final : public CameraModel {
 public:
  static Result<ScaramuzzaCamera> Create(const ScaramuzzaParams& params);
  std::string Name() const override { return "scaramuzza"; }
  int64_t width() const override { return params_.width; }
  int64_t height() const override { return params_.height; }
  const ScaramuzzaParams& params() const { return params_; }
  // Ray (x'', y'', z(rho)) scaled so its z equals `depth` (renderer's back-projection).
  at::Tensor Unproject(const at::Tensor& pixels, const at::Tensor& depth,
                       const at::Tensor& frames) const override;
  // rho = smallest positive root of a4 rho^4 + a3 rho^3 + a2 rho^2 - m rho + a0 = 0,
  // m = Z / sqrt(X^2 + Y^2); invalid where no such root exists.
  Projection Project(const at::Tensor& points, const at::Tensor& frames) const override;

 private:
  explicit ScaramuzzaCamera(ScaramuzzaParams p) : params_(p) {}
  ScaramuzzaParams params_;
};

// Pixel grid [H,W,2] (u, v) of an image, in `options`' dtype/device.
at::Tensor PixelGrid(int64_t height, int64_t width, const at::TensorOptions& options);

// True where pixels [...,2] lie inside [border, W-1-border] x [border, H-1-border].
at::Tensor InImage(const at::Tensor& pixels, int64_t width, int64_t height, double border = 0);

}  // namespace colon3r::geometry
