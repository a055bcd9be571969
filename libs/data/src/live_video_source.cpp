// video_file: a video played at its real frame rate (live_source.hpp).
#if COLON3R_HAVE_VIDEOIO
#include <opencv2/videoio.hpp>
#endif

#include <cmath>
#include <filesystem>
#include <optional>

#include "avi_mjpeg.hpp"
#include "colon3r/data/video.hpp"
#include "io_util.hpp"
#include "live_sources.hpp"

namespace colon3r::data::internal {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

// Frames of one pass through the file, decoded natively (MJPG AVI) or by videoio.
class VideoDecoder {
 public:
  static Result<VideoDecoder> Open(const std::string& path) {
    VideoDecoder d;
    d.path_ = path;
    if (LooksLikeMjpegAvi(path) || StartsWithRiff(path)) {
      // A RIFF file that is not MJPG goes to the native reader too when videoio is absent: its
      // error says what the file is.
      auto reader = MjpegAviReader::Open(path);
#if COLON3R_HAVE_VIDEOIO
      if (!reader.ok() && reader.status().code() == StatusCode::kFailedPrecondition) {
        RETURN_IF_ERROR(d.OpenVideoio());
        return d;
      }
#endif
      if (!reader.ok()) return reader.status().WithContext("pipeline.live.uri");
      d.native_.emplace(std::move(*reader));
      d.fps_ = d.native_->fps();
      return d;
    }
#if COLON3R_HAVE_VIDEOIO
    RETURN_IF_ERROR(d.OpenVideoio());
    return d;
#else
    return FailedPreconditionError(
        "pipeline.live.uri = \"" + path +
        "\": not a Motion-JPEG AVI, and this build has no OpenCV videoio to decode other video "
        "formats (convert it: ffmpeg -i <in> -c:v mjpeg -q:v 2 video.avi)");
#endif
  }

  double fps() const { return fps_; }

  // Frame `k` of the pass (k counts up from 0 after Rewind); nullopt past the end.
  Result<std::optional<cv::Mat>> Read(int64_t k) {
    if (native_) {
      if (k >= native_->frame_count()) return std::optional<cv::Mat>();
      ASSIGN_OR_RETURN(const cv::Mat bgr, native_->ReadFrame(k));
      return std::optional<cv::Mat>(BgrToRgb(bgr));
    }
#if COLON3R_HAVE_VIDEOIO
    cv::Mat frame;
    if (!capture_.read(frame) || frame.empty()) return std::optional<cv::Mat>();
    ASSIGN_OR_RETURN(cv::Mat rgb, ToRgb8(frame, path_ + " frame " + std::to_string(k)));
    return std::optional<cv::Mat>(std::move(rgb));
#else
    return InternalError(path_ + ": no decoder");
#endif
  }

  // Back to frame 0 for the next pass.
  Status Rewind() {
    if (native_) return OkStatus();
#if COLON3R_HAVE_VIDEOIO
    capture_.release();
    return OpenVideoio();
#else
    return OkStatus();
#endif
  }

 private:
#if COLON3R_HAVE_VIDEOIO
  Status OpenVideoio() {
    try {
      capture_.open(path_);
    } catch (const cv::Exception& e) {
      return DataLossError("pipeline.live.uri = \"" + path_ +
                           "\": OpenCV cannot open it: " + e.what());
    }
    if (!capture_.isOpened()) {
      return DataLossError("pipeline.live.uri = \"" + path_ +
                           "\": OpenCV cannot open the video (corrupt, or no backend for it)");
    }
    fps_ = capture_.get(cv::CAP_PROP_FPS);
    return OkStatus();
  }
  cv::VideoCapture capture_;
#endif
  std::string path_;
  std::optional<MjpegAviReader> native_;
  double fps_ = 0;
};

class VideoFileSource final : public LiveSource {
 public:
  VideoFileSource(std::string name, const LiveSourceOptions& options, VideoDecoder decoder,
                  double fps)
      : LiveSource(std::move(name), options.max_frames),
        decoder_(std::move(decoder)),
        fps_(fps),
        loop_(options.loop) {}

  double fps() const override { return fps_; }

 protected:
  Result<std::optional<LiveFrame>> NextFrame() override {
    if (!started_) {
      start_ = Clock::now();
      started_ = true;
    }
    ASSIGN_OR_RETURN(std::optional<cv::Mat> rgb, ReadWithLoop());
    if (!rgb) return std::optional<LiveFrame>();
    // Due at its place on the source's clock (counting every pass), however late the consumer is.
    if (!SleepUntil(start_ + SteadySeconds(static_cast<double>(played_++) / fps_))) {
      return std::optional<LiveFrame>();
    }
    LiveFrame frame;
    frame.frame_id = k_ - 1;
    frame.timestamp_s = static_cast<double>(k_ - 1) / fps_;
    frame.rgb = std::move(*rgb);
    return std::optional<LiveFrame>(std::move(frame));
  }

 private:
  // The next frame of the file, starting a new pass at its end when looping. A frame that fails
  // to decode still takes its index and its time slot.
  Result<std::optional<cv::Mat>> ReadWithLoop() {
    auto rgb = decoder_.Read(k_);
    if (rgb.ok() && !*rgb) {
      if (!loop_ || k_ == 0) return rgb;  // the end (or an empty file)
      RETURN_IF_ERROR(decoder_.Rewind());
      k_ = 0;
      rgb = decoder_.Read(k_);
      if (rgb.ok() && !*rgb) return rgb;
    }
    ++k_;
    if (!rgb.ok()) ++played_;
    return rgb;
  }

  VideoDecoder decoder_;
  const double fps_;
  const bool loop_;
  bool started_ = false;
  Clock::time_point start_{};
  int64_t k_ = 0;       // index in the file of the next frame to read
  int64_t played_ = 0;  // frames played (or skipped as corrupt) in every pass so far
};

// The file `uri` names: itself, or video.avi in a folder.
Result<std::string> ResolveVideoPath(const std::string& uri) {
  std::error_code ec;
  if (fs::is_regular_file(uri, ec)) return uri;
  if (fs::is_directory(uri, ec)) {
    const fs::path inside = fs::path(uri) / kVideoFileName;
    if (fs::is_regular_file(inside, ec)) return inside.string();
    return NotFoundError("pipeline.live.uri = \"" + uri + "\": a folder without " + kVideoFileName +
                         "; name the video file");
  }
  return NotFoundError("pipeline.live.uri = \"" + uri + "\": no such file or folder");
}

}  // namespace

Result<std::unique_ptr<LiveSource>> OpenVideoFileSource(const std::string& uri,
                                                        const LiveSourceOptions& options) {
  ASSIGN_OR_RETURN(const std::string path, ResolveVideoPath(uri));
  ASSIGN_OR_RETURN(VideoDecoder decoder, VideoDecoder::Open(path));
  const double fps = options.fps > 0 ? options.fps : decoder.fps();
  if (!(fps > 0) || !std::isfinite(fps)) {
    return InvalidArgumentError("pipeline.live.fps = 0 and " + path +
                                " declares no frame rate: set pipeline.live.fps");
  }
  std::string name = fs::path(path).stem().string();
  if (name == fs::path(kVideoFileName).stem().string()) {
    name = fs::absolute(path).parent_path().filename().string();
  }
  return std::unique_ptr<LiveSource>(
      std::make_unique<VideoFileSource>(std::move(name), options, std::move(decoder), fps));
}

}  // namespace colon3r::data::internal
