// The live path of colon3r-ingest (pipeline.live): a capture thread runs the live source
// (colon3r/data/live_source.hpp) into a bounded FrameQueue that drops its oldest frame when full
// (frame_queue.hpp: capture never waits), and a window thread pops frames, forms windows of
// window.frames frames every map.stride frames (0 = half a window; LiveWindower), prepared to the
// model's input size exactly as the training windows are, and publishes each on
// colon3r/LiveWindow (stream QoS: reliable, KEEP_LAST 2, latest wins) as a WindowMsg:
//
//   run_id, update = 0, slot = 0, window_index = running number (0, 1, ...),
//   sequence = the source's name, start = first frame id,
//   tensors  images       [S,3,H,W] F32 RGB in [0,1] (as WindowDataset prepares them)
//            frame_ids    [S] I64   increasing; gaps where the queue dropped frames
//            timestamps   [S] F64   source time, s (video: index / fps)
//            capture_ns   [S] I64   CLOCK_REALTIME ns when each frame was captured
//            published_ns [1] I64   CLOCK_REALTIME ns just before the write
//
// At the end of the stream (the source ended, or the service is stopping) one end-of-stream
// marker: slot = -1, window_index = windows published, update = frames captured, start = frames
// dropped by the queue, no tensors. Each window is logged at info (window, frames, dropped so
// far, queue depth, capture -> publish latency of its newest frame in ms).
//
// Before capturing, the path waits up to pipeline.startup_timeout_s for a reader of
// colon3r/LiveWindow (the mapper), so that a video file's first windows are not published into
// the void; it goes on without one after that (a live camera does not wait).
#pragma once

#include <atomic>
#include <memory>
#include <string>
#include <thread>

#include "colon3r/core/status.hpp"
#include "colon3r/data/frame_queue.hpp"
#include "colon3r/data/live_capture.hpp"
#include "colon3r/data/live_source.hpp"
#include "colon3r/data/live_windower.hpp"
#include "colon3r/service/runtime.hpp"

namespace colon3r::service {

// The windower options of a configuration: window.frames, map.stride (0 = max(1, frames / 2)),
// the model's input size (model.image_size, else the size and patch of the Theta_0 weights when
// the file is there, of model.weights, or of model.preset). Errors name the field.
Result<data::LiveWindowerOptions> LiveWindowerOptionsOf(const ServiceContext& context);

class LiveIngest {
 public:
  // Opens the source of pipeline.live and the colon3r/LiveWindow writer and starts the window
  // thread (which starts the capture). Errors name the pipeline.live field.
  static Result<std::unique_ptr<LiveIngest>> Start(ServiceContext& context);
  LiveIngest(const LiveIngest&) = delete;
  LiveIngest& operator=(const LiveIngest&) = delete;
  ~LiveIngest();  // Stop()

  // The end marker is published (or the path failed): nothing more will come.
  bool finished() const { return finished_.load(); }

  // Stops the capture if it still runs, lets the window thread publish the end marker and joins
  // it; returns the path's status (the first error of the source, windower or writer). Idempotent.
  Status Stop();

 private:
  LiveIngest(ServiceContext& context, std::unique_ptr<data::LiveSource> source,
             data::LiveWindower windower, transport::Writer<transport::WindowMsg> writer,
             size_t queue_frames);
  bool Stopping() const;
  void WaitForReader();
  Status Run();
  Status Publish(const data::LiveWindow& window);
  Status PublishEnd();

  ServiceContext& c_;
  std::unique_ptr<data::LiveSource> source_;  // moved into capture_ when it starts
  std::string source_name_;
  data::LiveWindower windower_;
  transport::Writer<transport::WindowMsg> writer_;
  data::FrameQueue queue_;
  std::unique_ptr<data::LiveCapture> capture_;  // created and stopped by the window thread
  std::atomic<bool> stop_{false}, finished_{false};
  Status status_;  // set by the window thread before finished_
  std::thread thread_;
};

}  // namespace colon3r::service
