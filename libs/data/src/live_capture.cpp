#include "colon3r/data/live_capture.hpp"

#include <utility>

#include "colon3r/core/check.hpp"
#include "colon3r/core/logging.hpp"

namespace colon3r::data {

LiveCapture::LiveCapture(std::unique_ptr<LiveSource> source, FrameQueue* queue,
                         int max_consecutive_errors)
    : source_(std::move(source)),
      queue_(queue),
      max_consecutive_errors_(max_consecutive_errors),
      name_(source_ != nullptr ? source_->name() : std::string()),
      fps_(source_ != nullptr ? source_->fps() : 0.0) {
  COLON3R_CHECK(source_ != nullptr && queue_ != nullptr)
      << "LiveCapture needs a source and a queue";
  thread_ = std::thread([this] { Loop(); });
}

LiveCapture::~LiveCapture() { Stop(); }

void LiveCapture::Loop() {
  auto log = GetLogger("live");
  int consecutive_errors = 0;
  while (true) {
    auto frame = source_->Next();
    if (!frame.ok()) {
      errors_.fetch_add(1);
      log->warn("live source {}: {} (frame skipped)", name_, frame.status().ToString());
      if (++consecutive_errors >= max_consecutive_errors_) {
        std::lock_guard<std::mutex> lock(mutex_);
        status_ = frame.status().WithContext("live source " + name_ + ": " +
                                             std::to_string(consecutive_errors) +
                                             " failing frames in a row, the last");
        break;
      }
      continue;
    }
    consecutive_errors = 0;
    if (!frame->has_value()) break;  // end of stream, max_frames or Stop()
    frames_.fetch_add(1);
    // Never blocks: a full queue drops its oldest frame. False: the consumer closed it.
    if (!queue_->Push(std::move(**frame))) break;
  }
  queue_->Close();
  finished_.store(true);
}

void LiveCapture::Stop() {
  std::lock_guard<std::mutex> lock(stop_mutex_);
  source_->Interrupt();
  if (thread_.joinable()) thread_.join();
  queue_->Close();
}

Status LiveCapture::status() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return status_;
}

LiveCapture::Stats LiveCapture::stats() const {
  return Stats{frames_.load(), errors_.load(), finished_.load()};
}

}  // namespace colon3r::data
