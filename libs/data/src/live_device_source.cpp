// capture: a device index or a stream URL through OpenCV's videoio (live_source.hpp).
#if COLON3R_HAVE_VIDEOIO
#include <opencv2/videoio.hpp>
#endif

#include <algorithm>
#include <cctype>

#include "io_util.hpp"
#include "live_sources.hpp"

namespace colon3r::data::internal {
namespace {

#if COLON3R_HAVE_VIDEOIO
using Clock = std::chrono::steady_clock;

bool IsDeviceIndex(const std::string& uri) {
  return !uri.empty() && uri.size() <= 4 &&
         std::all_of(uri.begin(), uri.end(), [](unsigned char c) { return std::isdigit(c); });
}

class CaptureSource final : public LiveSource {
 public:
  CaptureSource(const std::string& uri, const LiveSourceOptions& options, cv::VideoCapture capture)
      : LiveSource("capture:" + uri, options.max_frames),
        uri_(uri),
        capture_(std::move(capture)),
        fps_(std::max(0.0, capture_.get(cv::CAP_PROP_FPS))),
        start_(Clock::now()) {}

  double fps() const override { return fps_; }

 protected:
  Result<std::optional<LiveFrame>> NextFrame() override {
    cv::Mat bgr;
    if (!capture_.read(bgr) || bgr.empty()) return std::optional<LiveFrame>();
    LiveFrame frame;
    frame.frame_id = next_id_++;
    frame.timestamp_s = std::chrono::duration<double>(Clock::now() - start_).count();
    ASSIGN_OR_RETURN(frame.rgb, ToRgb8(bgr, uri_ + " frame " + std::to_string(frame.frame_id)));
    return std::optional<LiveFrame>(std::move(frame));
  }

 private:
  const std::string uri_;
  cv::VideoCapture capture_;
  const double fps_;
  const Clock::time_point start_;
  int64_t next_id_ = 0;
};
#endif  // COLON3R_HAVE_VIDEOIO

}  // namespace

Result<std::unique_ptr<LiveSource>> OpenCaptureSource(const std::string& uri,
                                                      const LiveSourceOptions& options) {
#if COLON3R_HAVE_VIDEOIO
  cv::VideoCapture capture;
  const bool device = IsDeviceIndex(uri);
  try {
    if (device) {
      capture.open(std::stoi(uri));
    } else {
      capture.open(uri);
    }
  } catch (const cv::Exception& e) {
    return UnavailableError("pipeline.live.uri = \"" + uri +
                            "\": OpenCV cannot open it: " + e.what());
  }
  if (!capture.isOpened()) {
    const std::string what = "pipeline.live.uri = \"" + uri + "\": OpenCV videoio cannot open " +
                             (device ? "capture device " + uri : "the stream");
    return device ? NotFoundError(what) : UnavailableError(what);
  }
  if (options.fps > 0) capture.set(cv::CAP_PROP_FPS, options.fps);
  return std::unique_ptr<LiveSource>(
      std::make_unique<CaptureSource>(uri, options, std::move(capture)));
#else
  (void)options;
  return FailedPreconditionError(
      "pipeline.live.kind = \"capture\" (uri \"" + uri +
      "\") needs OpenCV's videoio, which this build lacks (COLON3R_HAVE_VIDEOIO is off): install "
      "libopencv-videoio-dev and rebuild, or use kind video_file (an MJPG AVI) or image_folder");
#endif
}

}  // namespace colon3r::data::internal
