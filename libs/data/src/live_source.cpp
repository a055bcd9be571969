#include "colon3r/data/live_source.hpp"

#include <time.h>

#include <cmath>

#include "live_sources.hpp"

namespace colon3r::data {

Status LiveSourceOptions::Validate() const {
  if (!std::isfinite(fps) || fps < 0) {
    return InvalidArgumentError("pipeline.live.fps = " + std::to_string(fps) +
                                ": must be finite and >= 0");
  }
  if (!(idle_timeout_s > 0) || !std::isfinite(idle_timeout_s)) {
    return InvalidArgumentError("pipeline.live.idle_timeout_s = " + std::to_string(idle_timeout_s) +
                                ": must be finite and > 0");
  }
  if (max_frames < 0) {
    return InvalidArgumentError("pipeline.live.max_frames = " + std::to_string(max_frames) +
                                ": must be >= 0");
  }
  return OkStatus();
}

int64_t RealtimeNs() {
  timespec ts{};
  clock_gettime(CLOCK_REALTIME, &ts);
  return static_cast<int64_t>(ts.tv_sec) * 1000000000LL + ts.tv_nsec;
}

Result<std::unique_ptr<LiveSource>> LiveSource::Open(const std::string& kind,
                                                     const std::string& uri,
                                                     const LiveSourceOptions& options) {
  RETURN_IF_ERROR(options.Validate());
  if (uri.empty()) {
    return InvalidArgumentError("pipeline.live.uri: empty, expected the " + kind +
                                " to read frames from");
  }
  if (kind == "video_file") return internal::OpenVideoFileSource(uri, options);
  if (kind == "image_folder") return internal::OpenImageFolderSource(uri, options);
  if (kind == "capture") return internal::OpenCaptureSource(uri, options);
  return InvalidArgumentError("pipeline.live.kind = \"" + kind +
                              "\": expected video_file, image_folder or capture");
}

Result<std::optional<LiveFrame>> LiveSource::Next() {
  if (interrupted() || (max_frames_ > 0 && frames_ >= max_frames_)) {
    return std::optional<LiveFrame>();
  }
  ASSIGN_OR_RETURN(std::optional<LiveFrame> frame, NextFrame());
  if (!frame || interrupted()) return std::optional<LiveFrame>();
  frame->capture_ns = RealtimeNs();
  ++frames_;
  return frame;
}

void LiveSource::Interrupt() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    interrupted_ = true;
  }
  wake_.notify_all();
}

bool LiveSource::interrupted() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return interrupted_;
}

bool LiveSource::SleepUntil(std::chrono::steady_clock::time_point deadline) {
  std::unique_lock<std::mutex> lock(mutex_);
  return !wake_.wait_until(lock, deadline, [&] { return interrupted_; });
}

namespace internal {

std::chrono::steady_clock::duration SteadySeconds(double seconds) {
  return std::chrono::duration_cast<std::chrono::steady_clock::duration>(
      std::chrono::duration<double>(seconds));
}

}  // namespace internal
}  // namespace colon3r::data
