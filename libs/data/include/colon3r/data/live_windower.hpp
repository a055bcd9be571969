// Windows of a live stream: frames as the consumer pops them (live_capture.hpp) grouped into
// windows of `window_frames` frames, a new window every `stride` frames, so consecutive windows
// share window_frames - stride frames (the mapper chains windows through them). Frames the queue
// dropped are simply absent: they show up as gaps in a window's frame ids, never as a stall.
//
// Each frame is prepared once, when it arrives, exactly as WindowDataset prepares a window
// (PrepareWindow of window_tensors.hpp on that single frame: VGGT's resize + crop / pad to the
// model's input size, then the [3,H,W] float32 RGB in [0,1] conversion). Preparation is per frame,
// so the window images equal PrepareWindow of the window's frames, bit for bit, and a frame shared
// by two windows is not prepared twice.
//
//   ASSIGN_OR_RETURN(LiveWindower windower, LiveWindower::Create({.window_frames = 8, .stride = 4},
//                                                                source->name()));
//   ASSIGN_OR_RETURN(std::optional<LiveWindow> w, windower.Add(frame));
//   if (w) Publish(*w);
//
// The stream starts over at a frame whose id is not after the previous one (a looped video file
// begins its next pass) or whose prepared size differs from the frames buffered before it (an
// image folder with mixed sizes or aspect ratios): the buffered frames are discarded (those in no
// window yet are counted in discarded()) and the next window begins at this frame, so no window
// mixes two passes or two sizes. Not thread-safe (one consumer).
#pragma once

#include <ATen/ATen.h>

#include <cstdint>
#include <deque>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "colon3r/core/status.hpp"
#include "colon3r/data/live_source.hpp"
#include "colon3r/data/window_tensors.hpp"

namespace colon3r::data {

struct LiveWindowerOptions {
  int64_t window_frames = 8;  // S, frames per window (window.frames)
  int64_t stride = 4;         // frames between window starts, 1..window_frames (map.stride)
  PrepareOptions prepare;     // model input size (model.image_size or the model's own)
  // InvalidArgument naming the field: window_frames < 1, stride outside [1, window_frames],
  // image_size not a positive multiple of patch_size.
  Status Validate() const;
};

struct LiveWindow {
  int64_t index = 0;  // running number of the window, 0-based
  // images [S,3,H,W] float32 RGB in [0,1]; sequence = the source's name; start = first frame id.
  // No labels, no camera (a live source has no calibration here).
  WindowTensors tensors;
  std::vector<int64_t> frame_ids;    // [S], increasing; gaps where frames were dropped
  std::vector<double> timestamps_s;  // [S] LiveFrame::timestamp_s
  std::vector<int64_t> capture_ns;   // [S] LiveFrame::capture_ns

  int64_t frames() const { return static_cast<int64_t>(frame_ids.size()); }
};

class LiveWindower {
 public:
  static Result<LiveWindower> Create(const LiveWindowerOptions& options, std::string sequence);

  // Prepares `frame` and buffers it; returns the window it completes, if any. InvalidArgument
  // naming the frame id for an empty or non-CV_8UC3 image; errors of the preparation are passed
  // on with the frame id. The windower is unchanged by a failed Add.
  Result<std::optional<LiveWindow>> Add(const LiveFrame& frame);

  int64_t windows() const { return windows_; }  // windows returned so far
  int64_t frames() const { return frames_; }    // frames accepted by Add
  // Frames that never made it into a window because the stream started over after them.
  int64_t discarded() const { return discarded_; }
  const LiveWindowerOptions& options() const { return options_; }

 private:
  struct Prepared {
    at::Tensor image;  // [3,H,W] float32
    int64_t frame_id = 0;
    double timestamp_s = 0;
    int64_t capture_ns = 0;
  };

  LiveWindower(LiveWindowerOptions options, std::string sequence)
      : options_(options), sequence_(std::move(sequence)) {}
  Result<Prepared> Prepare(const LiveFrame& frame) const;
  LiveWindow MakeWindow();

  LiveWindowerOptions options_;
  std::string sequence_;
  std::deque<Prepared> buffer_;  // at most window_frames frames
  int64_t until_next_ = 0;       // frames still to add before the next window is complete
  int64_t unwindowed_ = 0;       // buffered frames that are in no window yet
  int64_t windows_ = 0, frames_ = 0, discarded_ = 0;
};

}  // namespace colon3r::data
