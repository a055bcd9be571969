// The bounded queue between a live source's capture thread and the consumer that forms windows.
//
// Drop policy: Push never blocks. When the queue holds `capacity` frames, Push drops the OLDEST
// queued frame and appends the new one. Why: live video is only useful while it is recent, so the
// newest frames are the ones to keep (the map follows the endoscope as it is now), and a capture
// thread that waited for its consumer would lose frames at the device instead (a camera does not
// wait) and make latency grow without bound. The survivors stay in FIFO order; a dropped frame
// leaves a gap in the frame ids the consumer sees. Drops are counted (dropped()) and logged at warn
// by the "live" logger at most once per `log_interval` (with the count since the last line).
//
// Counters hold exactly: pushed() = popped() + dropped() + size() (+ frames discarded by Push
// after Close, which are not counted as pushed).
//
// Thread safety: every method may be called from any thread; typically one producer (LiveCapture)
// and one consumer.
#pragma once

#include <chrono>
#include <condition_variable>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <mutex>
#include <optional>

#include "colon3r/data/live_source.hpp"

namespace colon3r::data {

class FrameQueue {
 public:
  struct Stats {
    int64_t pushed = 0;   // frames accepted by Push
    int64_t dropped = 0;  // queued frames dropped to make room (oldest first)
    int64_t popped = 0;   // frames handed to the consumer
    size_t depth = 0;     // frames queued now
  };

  // capacity >= 1 (checked: a programmer error otherwise).
  explicit FrameQueue(size_t capacity,
                      std::chrono::milliseconds log_interval = std::chrono::seconds(1));
  FrameQueue(const FrameQueue&) = delete;
  FrameQueue& operator=(const FrameQueue&) = delete;

  // Appends `frame`, dropping the oldest queued frame first when full; never blocks. False (and
  // the frame is discarded) once the queue is closed.
  bool Push(LiveFrame frame);

  // The oldest queued frame; waits up to `timeout` for one. nullopt on timeout, or at once when the
  // queue is closed and empty (drained()).
  std::optional<LiveFrame> Pop(std::chrono::milliseconds timeout);

  // No more frames: later Pushes are refused, waiting Pops wake up; queued frames can still be
  // popped. Idempotent.
  void Close();
  bool closed() const;
  // Closed and empty: the consumer has seen every frame it will get.
  bool drained() const;

  size_t capacity() const { return capacity_; }
  size_t size() const;
  int64_t pushed() const;
  int64_t dropped() const;
  int64_t popped() const;
  Stats stats() const;

 private:
  // Logs the drops since the last line when `log_interval_` has passed (called without the lock).
  void MaybeLogDrops();

  const size_t capacity_;
  const std::chrono::milliseconds log_interval_;
  mutable std::mutex mutex_;
  std::condition_variable ready_;
  std::deque<LiveFrame> frames_;
  bool closed_ = false;
  int64_t pushed_ = 0, dropped_ = 0, popped_ = 0;
  int64_t dropped_logged_ = 0;  // dropped_ at the last log line
  std::chrono::steady_clock::time_point last_log_{};
};

}  // namespace colon3r::data
