// image_folder: images appearing in a folder, each taken once when complete (live_source.hpp).
#include <algorithm>
#include <deque>
#include <filesystem>
#include <map>
#include <set>

#include "colon3r/data/image_io.hpp"
#include "colon3r/data/video.hpp"
#include "io_util.hpp"
#include "live_sources.hpp"

namespace colon3r::data::internal {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

constexpr double kDefaultPollHz = 10;

class ImageFolderSource final : public LiveSource {
 public:
  ImageFolderSource(std::string name, std::string dir, const LiveSourceOptions& options)
      : LiveSource(std::move(name), options.max_frames),
        dir_(std::move(dir)),
        poll_hz_(options.fps > 0 ? options.fps : kDefaultPollHz),
        idle_timeout_(SteadySeconds(options.idle_timeout_s)),
        start_(Clock::now()),
        last_activity_(start_) {}

  double fps() const override { return poll_hz_; }

 protected:
  Result<std::optional<LiveFrame>> NextFrame() override {
    while (ready_.empty()) {
      RETURN_IF_ERROR(Poll());
      if (!ready_.empty()) break;
      const Clock::time_point now = Clock::now();
      if (now - last_activity_ >= idle_timeout_) return std::optional<LiveFrame>();
      const Clock::time_point next =
          std::min(now + SteadySeconds(1.0 / poll_hz_), last_activity_ + idle_timeout_);
      if (!SleepUntil(next)) return std::optional<LiveFrame>();
    }
    const std::string path = std::move(ready_.front());
    ready_.pop_front();
    last_activity_ = Clock::now();
    LiveFrame frame;
    frame.frame_id = next_id_++;
    frame.timestamp_s = std::chrono::duration<double>(last_activity_ - start_).count();
    ASSIGN_OR_RETURN(const cv::Mat raw, ReadImage(path));
    ASSIGN_OR_RETURN(frame.rgb, ToRgb8(raw, path));
    return std::optional<LiveFrame>(std::move(frame));
  }

 private:
  // Lists the folder; a file whose size is non-zero and the same as at the previous poll becomes
  // ready (in natural name order). A new name or a changed size counts as activity for the idle
  // timeout, so a slow writer does not end the stream.
  Status Poll() {
    ASSIGN_OR_RETURN(const std::vector<std::string> files, ListImageFiles(dir_));
    std::map<std::string, uintmax_t> sizes;
    for (const std::string& path : files) {
      if (taken_.count(path) || fs::path(path).filename().string().rfind('.', 0) == 0) continue;
      std::error_code ec;
      const uintmax_t size = fs::file_size(path, ec);
      if (ec) continue;  // vanished between listing and stat
      const auto previous = sizes_.find(path);
      if (previous == sizes_.end() || previous->second != size) {
        last_activity_ = Clock::now();
      } else if (size > 0) {
        ready_.push_back(path);
        taken_.insert(path);
        continue;
      }
      sizes[path] = size;
    }
    sizes_ = std::move(sizes);
    return OkStatus();
  }

  const std::string dir_;
  const double poll_hz_;
  const Clock::duration idle_timeout_;
  const Clock::time_point start_;
  Clock::time_point last_activity_;
  std::map<std::string, uintmax_t> sizes_;  // candidates: size at the last poll
  std::set<std::string> taken_;
  std::deque<std::string> ready_;
  int64_t next_id_ = 0;
};

}  // namespace

Result<std::unique_ptr<LiveSource>> OpenImageFolderSource(const std::string& uri,
                                                          const LiveSourceOptions& options) {
  std::error_code ec;
  if (!fs::is_directory(uri, ec)) {
    return NotFoundError("pipeline.live.uri = \"" + uri +
                         "\": not a folder (pipeline.live.kind = \"image_folder\")");
  }
  std::string name = fs::absolute(uri).lexically_normal().filename().string();
  if (name.empty()) name = fs::absolute(uri).lexically_normal().parent_path().filename().string();
  return std::unique_ptr<LiveSource>(
      std::make_unique<ImageFolderSource>(std::move(name), uri, options));
}

}  // namespace colon3r::data::internal
