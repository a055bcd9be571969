// The capture thread of the live path: runs LiveSource::Next() in a loop and pushes every frame
// into a FrameQueue, which never blocks (frame_queue.hpp: when full it drops the oldest frame).
// So the source keeps its own pace whatever the consumer does, and Stop() returns promptly even
// when the consumer has stalled or is gone.
//
//   FrameQueue queue(32);
//   ASSIGN_OR_RETURN(auto source, LiveSource::Open(kind, uri, options));
//   LiveCapture capture(std::move(source), &queue);   // starts the thread
//   while (auto frame = queue.Pop(200ms) || !queue.drained()) ...
//   capture.Stop();                                    // or let the destructor do it
//
// The thread ends at the end of the stream (or max_frames), when the queue is closed by someone
// else (a consumer that went away), after `max_consecutive_errors` failing frames in a row (the
// last error is status()), or at Stop(). It closes the queue when it ends, so the consumer sees
// drained() after the last frame. A single failing frame (a corrupt JPEG in a video) is logged at
// warn by the "live" logger, counted in errors, and skipped.
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <thread>

#include "colon3r/core/status.hpp"
#include "colon3r/data/frame_queue.hpp"
#include "colon3r/data/live_source.hpp"

namespace colon3r::data {

class LiveCapture {
 public:
  struct Stats {
    int64_t frames = 0;     // frames the source produced (and were pushed, or refused after Close)
    int64_t errors = 0;     // frames the source failed to produce (skipped)
    bool finished = false;  // the thread has ended
  };

  // Starts the capture thread. `queue` must outlive this object (or its Stop()); `source` is
  // non-null (checked).
  LiveCapture(std::unique_ptr<LiveSource> source, FrameQueue* queue,
              int max_consecutive_errors = 10);
  LiveCapture(const LiveCapture&) = delete;
  LiveCapture& operator=(const LiveCapture&) = delete;
  ~LiveCapture();  // Stop()

  // Interrupts the source (its pacing / polling wait ends at once), joins the thread and closes
  // the queue. Never waits for the consumer. Idempotent; thread-safe.
  void Stop();

  // The thread has ended (end of stream, error, closed queue or Stop()).
  bool finished() const { return finished_.load(); }
  // The error that ended the stream (too many failing frames in a row); OK otherwise.
  Status status() const;
  Stats stats() const;
  // The source's name and rate (LiveSource::name(), fps()).
  const std::string& source_name() const { return name_; }
  double source_fps() const { return fps_; }

 private:
  void Loop();

  std::unique_ptr<LiveSource> source_;
  FrameQueue* queue_;
  const int max_consecutive_errors_;
  const std::string name_;
  const double fps_;
  std::atomic<int64_t> frames_{0}, errors_{0};
  std::atomic<bool> finished_{false};
  mutable std::mutex mutex_;  // status_
  Status status_;
  std::mutex stop_mutex_;  // Stop() against itself
  std::thread thread_;
};

}  // namespace colon3r::data
