// Preprocessing of a sequence to the model's input size, keeping the camera consistent with the
// pixels, and resampling of a Scaramuzza (omnidirectional) camera to a virtual pinhole.
//
// Pixel convention as everywhere (camera_models.hpp): the centre of pixel (0,0) is at (0,0). A
// resize of W -> W' pixels maps u -> s u + (s - 1) / 2 with s = W'/W (pixel centres stay
// centres); a crop of `top` rows maps v -> v - top, a pad of `left` columns u -> u + left.
#pragma once

#include <Eigen/Core>

#include "colon3r/core/status.hpp"
#include "colon3r/data/sequence.hpp"

namespace colon3r::data {

// VGGT.md §2.1 (vggt/utils/load_fn.py, load_and_preprocess_images):
//  kCrop: width -> target, height -> round(h * target / w / patch) * patch (Python rounding,
//         half to even), then rows centre-cropped to `target` when taller;
//  kPad:  the longer side -> target, the other round(side * target / long / patch) * patch, then
//         padded to target x target (floor(pad/2) top/left, the rest bottom/right) with white
//         RGB (255) and invalid ground truth (depth 0, valid 0, normals 0, specular 0).
enum class ResizeMode { kCrop, kPad };

struct PreprocessOptions {
  ResizeMode mode = ResizeMode::kCrop;
  int target_size = 518;  // pixels; a multiple of patch_size
  int patch_size = 14;
  // InvalidArgument naming the field: patch_size < 1, target_size < patch_size or not a multiple.
  Status Validate() const;
};

// The pixel map of a preprocessing step: u' = scale_x u + offset_x, v' = scale_y v + offset_y.
struct ImageTransform {
  int in_width = 0, in_height = 0;
  int resized_width = 0, resized_height = 0;  // after the resize, before crop / pad
  int out_width = 0, out_height = 0;
  int crop_top = 0;               // rows dropped at the top (kCrop)
  int pad_top = 0, pad_left = 0;  // kPad
  double scale_x = 1, scale_y = 1, offset_x = 0, offset_y = 0;

  Eigen::Vector2d Apply(const Eigen::Vector2d& uv) const {
    return {scale_x * uv.x() + offset_x, scale_y * uv.y() + offset_y};
  }
};

// The transform VGGT's loader applies to a width x height image. InvalidArgument for a size
// <= 0 or a side that would round to 0 pixels.
Result<ImageTransform> ComputeVggtTransform(int width, int height,
                                            const PreprocessOptions& options);

// The camera of the transformed images: exact for both models.
//  Pinhole: fx' = sx fx, fy' = sy fy, cx' = sx cx + ox, cy' = sy cy + oy.
//  Scaramuzza: with s = sy, the polynomial is rescaled so rays keep their direction
//   (a0' = s a0, a1' = a1, a2' = a2 / s, a3' = a3 / s^2, a4' = a4 / s^3), the centre maps like
//   a pixel, and the anisotropy sx / sy goes into the first row of the stretch matrix
//   (kRenderer: c' = c sx/sy, e' = e sx/sy; kOCamCalib: c' = c sx/sy, d' = d sx/sy).
// InvalidArgument when the camera's size differs from the transform's input size.
Result<CameraSpec> TransformCamera(const CameraSpec& camera, const ImageTransform& transform);

// Resizes + crops / pads every frame of `seq` as ComputeVggtTransform says: RGB with area
// averaging when shrinking (INTER_AREA; bicubic when enlarging — PIL's antialiased bicubic is
// approximated, not matched bit for bit), depth / valid / normals / specular with centre-aligned
// nearest neighbour (values are never mixed, so z-depth stays exact). Poses, timestamps and the
// mesh are unchanged; the camera is TransformCamera'd.
Result<Sequence> PreprocessSequence(const Sequence& seq, const PreprocessOptions& options);
// The same for one transform (e.g. computed once for a dataset).
Result<Sequence> ApplyImageTransform(const Sequence& seq, const ImageTransform& transform);

struct VirtualPinholeOptions {
  int width = 0, height = 0;  // output size; 0 = the source size
  // Focal length in output pixels (fx = fy); 0 = a0 scaled by width / source width (matches the
  // Scaramuzza camera's resolution at the image centre).
  double focal_px = 0;
};

// A pinhole with centred principal point ((W-1)/2, (H-1)/2), as VGGT predicts, for a
// Scaramuzza camera. InvalidArgument when `scaramuzza` is not a valid Scaramuzza camera.
Result<CameraSpec> MakeVirtualPinhole(const CameraSpec& scaramuzza,
                                      const VirtualPinholeOptions& options = {});

// Resamples a Scaramuzza sequence to the pinhole camera `pinhole` (same centre and axes): each
// output pixel's ray is projected into the source image; RGB is sampled bilinearly, depth /
// valid / normals / specular by nearest neighbour. Nearest neighbour is exact for z-depth
// because both cameras share the optical centre and the z axis (DATASETS.md §1.7): the value is
// the true z of the surface point seen at the source pixel. Pixels whose ray leaves the source
// image (or the model's domain) get RGB 0 and invalid ground truth. Poses are unchanged.
Result<Sequence> ResampleToPinhole(const Sequence& seq, const CameraSpec& pinhole);

}  // namespace colon3r::data
