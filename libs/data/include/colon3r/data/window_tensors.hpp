// A window of a Sequence as the tensors the model, the losses and the metrics take: the one
// conversion from the data library's OpenCV frames to LibTorch, shared by training, adaptation,
// evaluation and the services.
//
//   ASSIGN_OR_RETURN(data::Sequence seq, data::LoadWindow(format, root, spec));
//   ASSIGN_OR_RETURN(data::WindowTensors w, data::PrepareWindow(seq, {.image_size = 112}));
//   model->Forward(w.images);                     // [S,3,H,W] in [0,1]
//
// Conventions as everywhere (sequence.hpp): depth camera-axis z in cm, world-to-camera poses in
// cm. Ground-truth poses are re-expressed relative to the window's first camera (first extrinsic
// = identity), as VGGT predicts them, and the world points are in that first camera's frame.
#pragma once

#include <ATen/ATen.h>

#include <cstdint>
#include <string>

#include "colon3r/core/status.hpp"
#include "colon3r/data/preprocess.hpp"
#include "colon3r/data/sequence.hpp"

namespace colon3r::data {

struct WindowTensors {
  std::string sequence;  // Sequence::name
  int64_t start = 0;     // index of the first frame in its sequence (caller-provided)
  at::Tensor images;     // [S,3,H,W] float32 RGB in [0,1]
  // Ground truth: undefined when the sequence has none (in-vivo video).
  at::Tensor depth;         // [S,H,W] float32 cm, 0 where invalid
  at::Tensor valid;         // [S,H,W] bool: GT depth valid, finite and > 0
  at::Tensor extrinsics;    // [S,3,4] float32 world-to-camera, relative to frame 0 (identity)
  at::Tensor world_points;  // [S,H,W,3] float32 in frame 0's camera, (0,0,0) where invalid
  // [S,3,3] float32 pinhole K of the (prepared) camera; undefined when the camera is not a
  // pinhole or is unknown (fx = 0: video without calibration).
  at::Tensor intrinsics;

  int64_t frames() const { return images.defined() ? images.size(0) : 0; }
  int64_t height() const { return images.defined() ? images.size(2) : 0; }
  int64_t width() const { return images.defined() ? images.size(3) : 0; }
  bool has_depth() const { return depth.defined(); }
  bool has_poses() const { return extrinsics.defined(); }
};

// Converts every frame of `seq` as it is (no resizing). Depth and poses are converted when the
// sequence has them (world points need both and a pinhole or Scaramuzza camera). InvalidArgument
// for an empty sequence, frames of different sizes or non-CV_8UC3 RGB, naming the frame.
Result<WindowTensors> ToWindowTensors(const Sequence& seq, int64_t start = 0);

struct PrepareOptions {
  // Model input width in pixels (multiple of patch_size); VGGT's crop mode sets the height.
  int image_size = 518;
  int patch_size = 14;
  ResizeMode mode = ResizeMode::kCrop;
  // A Scaramuzza (omnidirectional) sequence is first resampled to a virtual pinhole with the
  // same resolution at the image centre (MakeVirtualPinhole), so that every prepared window has
  // a pinhole camera like the ones VGGT predicts.
  bool resample_scaramuzza = true;
};

// Scaramuzza -> virtual pinhole (when enabled), VGGT's resize + crop/pad to `image_size`, then
// ToWindowTensors. Errors of the preprocessing steps are passed on.
Result<WindowTensors> PrepareWindow(const Sequence& seq, const PrepareOptions& options,
                                    int64_t start = 0);

}  // namespace colon3r::data
