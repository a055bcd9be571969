#include "colon3r/data/frame_queue.hpp"

#include <utility>

#include "colon3r/core/check.hpp"
#include "colon3r/core/logging.hpp"

namespace colon3r::data {

FrameQueue::FrameQueue(size_t capacity, std::chrono::milliseconds log_interval)
    : capacity_(capacity), log_interval_(log_interval) {
  COLON3R_CHECK(capacity >= 1) << "FrameQueue capacity must be >= 1";
}

bool FrameQueue::Push(LiveFrame frame) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (closed_) return false;
    if (frames_.size() >= capacity_) {
      frames_.pop_front();
      ++dropped_;
    }
    frames_.push_back(std::move(frame));
    ++pushed_;
  }
  ready_.notify_one();
  MaybeLogDrops();
  return true;
}

std::optional<LiveFrame> FrameQueue::Pop(std::chrono::milliseconds timeout) {
  std::unique_lock<std::mutex> lock(mutex_);
  if (!ready_.wait_for(lock, timeout, [&] { return !frames_.empty() || closed_; })) {
    return std::nullopt;
  }
  if (frames_.empty()) return std::nullopt;  // closed and drained
  LiveFrame frame = std::move(frames_.front());
  frames_.pop_front();
  ++popped_;
  return frame;
}

void FrameQueue::Close() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    closed_ = true;
  }
  ready_.notify_all();
}

bool FrameQueue::closed() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return closed_;
}

bool FrameQueue::drained() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return closed_ && frames_.empty();
}

size_t FrameQueue::size() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return frames_.size();
}

int64_t FrameQueue::pushed() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return pushed_;
}

int64_t FrameQueue::dropped() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return dropped_;
}

int64_t FrameQueue::popped() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return popped_;
}

FrameQueue::Stats FrameQueue::stats() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return Stats{pushed_, dropped_, popped_, frames_.size()};
}

void FrameQueue::MaybeLogDrops() {
  int64_t since = 0, total = 0;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    const auto now = std::chrono::steady_clock::now();
    if (dropped_ == dropped_logged_ || now - last_log_ < log_interval_) return;
    since = dropped_ - dropped_logged_;
    total = dropped_;
    dropped_logged_ = dropped_;
    last_log_ = now;
  }
  // Logged outside the lock: a slow log sink must not hold up the consumer.
  GetLogger("live")->warn(
      "live queue full (capacity {}): dropped {} oldest frame(s) since the last report, {} in all "
      "(the consumer is slower than the source; newest frames are kept)",
      capacity_, since, total);
}

}  // namespace colon3r::data
