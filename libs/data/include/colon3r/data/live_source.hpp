// Live frame sources for colon3r-ingest's live path (pipeline.live): a video file played at its
// real frame rate, an image folder being written into, and a capture device or network stream
// (OpenCV videoio). One interface; LiveCapture (live_capture.hpp) runs a source on its own thread
// and pushes into a FrameQueue (frame_queue.hpp); LiveWindower (live_windower.hpp) forms windows.
//
//   ASSIGN_OR_RETURN(auto source, LiveSource::Open("video_file", "runs/demo/video.avi", {}));
//   while (true) {
//     ASSIGN_OR_RETURN(std::optional<LiveFrame> frame, source->Next());
//     if (!frame) break;  // end of stream
//     Use(*frame);
//   }
//
// Kinds (the values of pipeline.live.kind):
//  video_file    `uri` is a video file, or a folder holding video.avi / one video file. A
//                Motion-JPEG AVI is read by colon3r::data's own reader (video.hpp) in every
//                build; other containers and codecs through OpenCV's videoio where the build has
//                it (COLON3R_HAVE_VIDEOIO), else FailedPrecondition. Frames are paced in real
//                time at `fps` (0 = the file's rate) against std::chrono::steady_clock with
//                sleep_until: frame i is due at open + i / fps however slowly it is consumed, so a
//                slow consumer never slows the clock (the queue downstream drops instead). When
//                decoding itself is slower than fps, frames come as fast as they decode (late,
//                never skipped). `loop` plays the file again from the start: frame ids and
//                timestamps restart with each pass (they are the file's frame index and
//                index / fps), so a consumer sees a new pass as ids going back (the mapper starts
//                a new map); the pacing clock keeps running across passes.
//  image_folder  `uri` is a folder that another process writes images into (*.png, *.jpg, *.jpeg,
//                *.tif, *.tiff; hidden files and other names, e.g. the "x.png.tmp.<pid>" of an
//                atomic writer, are ignored). It is polled `fps` times a second (0 = 10). A file is
//                taken once, when its size is non-zero and unchanged between two consecutive
//                polls: this accepts both plain writers (a file still growing is not read yet) and
//                the write-then-rename convention (a renamed file is complete when it appears and
//                is taken one poll later). Write-then-rename is the safe one: a plain writer that
//                pauses longer than a poll interval mid-file gets its partial file read (it fails
//                to decode: DataLoss for that frame, which is skipped). Files that became ready at the same poll are taken in
//                natural name order ("2.png" before "10.png"); a file appearing later with a
//                smaller name is still taken (once), after the others. The stream ends after
//                `idle_timeout_s` without a new file.
//  capture       `uri` is a device index ("0") or a stream URL (rtsp://, http://, a GStreamer or
//                FFmpeg source string), opened with cv::VideoCapture; needs OpenCV's videoio
//                (FailedPrecondition naming pipeline.live.kind otherwise). `fps` > 0 is requested
//                from the device (CAP_PROP_FPS). A failed read ends the stream.
//
// Thread safety: Next() is called by one thread at a time; Interrupt() from any thread.
#pragma once

#include <opencv2/core.hpp>

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <utility>

#include "colon3r/core/status.hpp"

namespace colon3r::data {

// One frame of a live source.
struct LiveFrame {
  // Position in the source's stream, 0-based, consecutive as the source produced them (a video's
  // frame index, restarting at 0 with each pass of a looped file; the n-th file taken from a
  // folder; the n-th read of a device). Frames dropped downstream show up as gaps.
  int64_t frame_id = 0;
  // Source time in seconds: frame index / fps for a video file (restarting with each pass); seconds
  // since the source was opened when the frame was taken, for a folder or a capture device.
  double timestamp_s = 0;
  // Wall clock (CLOCK_REALTIME, ns since the Unix epoch) when the source emitted the frame:
  // comparable across processes on synchronised hosts, for capture -> publish -> map latency.
  int64_t capture_ns = 0;
  cv::Mat rgb;  // CV_8UC3, RGB order (not OpenCV's BGR), the source's own size
};

// The options of pipeline.live other than kind and uri (LiveConfig in idl/pipeline_config.proto).
struct LiveSourceOptions {
  // video_file: playback rate, frames/s (0 = the file's own rate); image_folder: polls/s
  // (0 = 10); capture: requested device rate (0 = the device's default).
  double fps = 0;
  bool loop = false;          // video_file: start again at the end
  double idle_timeout_s = 5;  // image_folder: end after this long without a new file
  int64_t max_frames = 0;     // end after this many frames; 0 = no limit

  // InvalidArgument naming the pipeline.live field: fps < 0 or not finite, idle_timeout_s <= 0,
  // max_frames < 0.
  Status Validate() const;
};

// CLOCK_REALTIME in ns since the Unix epoch (LiveFrame::capture_ns).
int64_t RealtimeNs();

class LiveSource {
 public:
  virtual ~LiveSource() = default;
  LiveSource(const LiveSource&) = delete;
  LiveSource& operator=(const LiveSource&) = delete;

  // Opens a source of `kind` ("video_file", "image_folder", "capture"). InvalidArgument naming
  // pipeline.live.kind for another kind, or the option field; NotFound for a missing file or
  // folder; DataLoss for a video that cannot be read; FailedPrecondition for "capture" (or a
  // non-MJPG video) in a build without OpenCV videoio, saying that videoio is needed.
  static Result<std::unique_ptr<LiveSource>> Open(const std::string& kind, const std::string& uri,
                                                  const LiveSourceOptions& options);

  // The next frame, when it is due (video: paced; folder: polled); nullopt at the end of the
  // stream, after max_frames, or once Interrupt() was called. An error concerns one frame (e.g.
  // DataLoss naming a corrupt video frame or image file): the source has moved past it and the
  // next call continues with the following frame.
  Result<std::optional<LiveFrame>> Next();

  // Makes a Next() blocked in pacing or polling return nullopt promptly, and every later call too.
  // A capture device's read() is not interruptible: it returns within one frame interval (a stalled
  // network stream within the backend's own timeout). Thread-safe, idempotent.
  void Interrupt();
  bool interrupted() const;

  // A name for the stream (WindowMsg.sequence): the video's stem (its folder's name for
  // video.avi), the folder's name, or "capture:<uri>".
  const std::string& name() const { return name_; }
  // Frames per second the source plays or polls at (0 when unknown, e.g. some devices).
  virtual double fps() const = 0;
  // Frames returned by Next() so far.
  int64_t frames() const { return frames_; }

 protected:
  LiveSource(std::string name, int64_t max_frames)
      : name_(std::move(name)), max_frames_(max_frames) {}

  // The next frame of the concrete source, with frame_id, timestamp_s and rgb set (capture_ns is
  // stamped by Next()); nullopt at its end.
  virtual Result<std::optional<LiveFrame>> NextFrame() = 0;

  // Sleeps until `deadline` on steady_clock; false when interrupted (at once if it already was).
  bool SleepUntil(std::chrono::steady_clock::time_point deadline);

 private:
  std::string name_;
  int64_t max_frames_ = 0;
  int64_t frames_ = 0;
  mutable std::mutex mutex_;
  std::condition_variable wake_;
  bool interrupted_ = false;
};

}  // namespace colon3r::data
