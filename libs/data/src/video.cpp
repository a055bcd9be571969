#include "colon3r/data/video.hpp"

#include <unistd.h>

#if COLON3R_HAVE_VIDEOIO
#include <opencv2/videoio.hpp>
#endif

#include <algorithm>
#include <cctype>
#include <cmath>
#include <filesystem>

#include "avi_mjpeg.hpp"
#include "colon3r/core/file_util.hpp"
#include "colon3r/core/logging.hpp"
#include "colon3r/data/c3vd.hpp"
#include "colon3r/data/image_io.hpp"
#include "io_util.hpp"

namespace colon3r::data {
namespace {

namespace fs = std::filesystem;

#if !COLON3R_HAVE_VIDEOIO
constexpr char kExtractFramesHint[] =
    "extract the frames to an image folder (e.g. ffmpeg -i <video> <dir>/%06d.png) and read the "
    "folder";
#endif

bool IsVideoExtension(const std::string& ext) {
  const std::string e = internal::AsciiLower(ext);
  return e == ".avi" || e == ".mp4" || e == ".mkv" || e == ".mov" || e == ".m4v";
}

bool IsImageExtension(const std::string& ext) {
  const std::string e = internal::AsciiLower(ext);
  return e == ".png" || e == ".jpg" || e == ".jpeg" || e == ".tif" || e == ".tiff";
}

// "a2" < "a10": digit runs compare by value, other characters by byte.
bool NaturalLess(const std::string& a, const std::string& b) {
  size_t i = 0, j = 0;
  while (i < a.size() && j < b.size()) {
    if (std::isdigit(static_cast<unsigned char>(a[i])) &&
        std::isdigit(static_cast<unsigned char>(b[j]))) {
      size_t ie = i, je = j;
      while (ie < a.size() && std::isdigit(static_cast<unsigned char>(a[ie]))) ++ie;
      while (je < b.size() && std::isdigit(static_cast<unsigned char>(b[je]))) ++je;
      std::string da = a.substr(i, ie - i), db = b.substr(j, je - j);
      da.erase(0, std::min(da.find_first_not_of('0'), da.size()));
      db.erase(0, std::min(db.find_first_not_of('0'), db.size()));
      if (da.size() != db.size()) return da.size() < db.size();
      if (da != db) return da < db;
      if (ie - i != je - j) return ie - i < je - j;
      i = ie;
      j = je;
    } else {
      if (a[i] != b[j]) return a[i] < b[j];
      ++i;
      ++j;
    }
  }
  return a.size() - i < b.size() - j;
}

// Where the frames of `path` come from.
struct Source {
  std::string video;                // a video file, or empty for an image folder
  std::vector<std::string> images;  // image folder
  fs::path folder;                  // folder holding gt/ and the calibration
};

Result<Source> FindSource(const std::string& path) {
  std::error_code ec;
  Source source;
  if (fs::is_regular_file(path, ec)) {
    source.video = path;
    source.folder = fs::absolute(path).parent_path();
    return source;
  }
  if (!fs::is_directory(path, ec)) return NotFoundError(path + ": no such file or directory");
  source.folder = fs::absolute(path).lexically_normal();
  if (fs::is_regular_file(source.folder / kVideoFileName, ec)) {
    source.video = (source.folder / kVideoFileName).string();
    return source;
  }
  std::vector<std::string> videos;
  for (const auto& entry : fs::directory_iterator(path, ec)) {
    if (entry.is_regular_file() && IsVideoExtension(entry.path().extension().string())) {
      videos.push_back(entry.path().string());
    }
  }
  if (videos.size() > 1) {
    return InvalidArgumentError(path + ": holds " + std::to_string(videos.size()) +
                                " video files; name one");
  }
  if (videos.size() == 1) {
    source.video = videos[0];
    return source;
  }
  ASSIGN_OR_RETURN(source.images, ListImageFiles(path));
  if (source.images.empty()) {
    return NotFoundError(path + ": no video file (*.avi, *.mp4, *.mkv, *.mov) and no images");
  }
  return source;
}

// Motion-JPEG AVI is read and written by avi_mjpeg.hpp in every build, so that the files of the
// Colon3R layout decode identically with or without OpenCV's videoio; videoio (FFmpeg,
// GStreamer) handles the rest where the build has it.
enum class Decoder { kNative, kVideoio };

Result<Decoder> ChooseDecoder(const std::string& video) {
  if (internal::LooksLikeMjpegAvi(video)) return Decoder::kNative;
#if COLON3R_HAVE_VIDEOIO
  return Decoder::kVideoio;
#else
  // A RIFF file goes to the native reader, whose error says what is wrong with it.
  if (internal::StartsWithRiff(video)) return Decoder::kNative;
  return FailedPreconditionError(video +
                                 ": not a Motion-JPEG AVI file, and this build has no OpenCV "
                                 "videoio to decode other video formats; " +
                                 kExtractFramesHint);
#endif
}

Result<internal::MjpegAviReader> OpenNative(const std::string& video) {
  auto reader = internal::MjpegAviReader::Open(video);
#if !COLON3R_HAVE_VIDEOIO
  if (!reader.ok() && reader.status().code() == StatusCode::kFailedPrecondition) {
    return FailedPreconditionError(reader.status().message() +
                                   "; this build has no OpenCV videoio: " + kExtractFramesHint);
  }
#endif
  return reader;
}

// Frames [range.start, range.start + range.count) as RGB; `fps` from the headers (0: unknown).
Status ReadNativeFrames(const std::string& video, const FrameRange& range,
                        std::vector<cv::Mat>* rgb, double* fps) {
  ASSIGN_OR_RETURN(const internal::MjpegAviReader reader, OpenNative(video));
  *fps = reader.fps();
  const int64_t total = reader.frame_count();
  if (range.start >= total && range.start > 0) {
    return OutOfRangeError(video + ": start frame " + std::to_string(range.start) +
                           " past the end (" + std::to_string(total) + " frames)");
  }
  const int64_t end = range.count < 0 ? total : std::min(total, range.start + range.count);
  for (int64_t k = range.start; k < end; ++k) {
    ASSIGN_OR_RETURN(const cv::Mat bgr, reader.ReadFrame(k));
    rgb->push_back(internal::BgrToRgb(bgr));
  }
  return OkStatus();
}

#if COLON3R_HAVE_VIDEOIO
Result<cv::VideoCapture> OpenVideo(const std::string& path) {
  cv::VideoCapture capture;
  try {
    capture.open(path);
  } catch (const cv::Exception& e) {
    return DataLossError(path + ": OpenCV cannot open the video: " + e.what());
  }
  if (!capture.isOpened()) {
    return DataLossError(path + ": OpenCV cannot open the video (corrupt, or no backend for it)");
  }
  return capture;
}

Status ReadVideoioFrames(const std::string& video, const FrameRange& range,
                         std::vector<cv::Mat>* rgb, double* fps) {
  ASSIGN_OR_RETURN(cv::VideoCapture capture, OpenVideo(video));
  *fps = capture.get(cv::CAP_PROP_FPS);
  for (int64_t k = 0; k < range.start; ++k) {
    if (!capture.grab()) {
      return OutOfRangeError(video + ": start frame " + std::to_string(range.start) +
                             " past the end (" + std::to_string(k) + " frames)");
    }
  }
  cv::Mat bgr;
  while (range.count < 0 || static_cast<int64_t>(rgb->size()) < range.count) {
    if (!capture.read(bgr) || bgr.empty()) break;
    if (bgr.type() != CV_8UC3) {
      return DataLossError(video + " frame " +
                           std::to_string(range.start + static_cast<int64_t>(rgb->size())) +
                           ": expected 8-bit BGR, got OpenCV type " + std::to_string(bgr.type()));
    }
    rgb->push_back(internal::BgrToRgb(bgr));
  }
  return OkStatus();
}

Status WriteVideoioFile(const Sequence& seq, const fs::path& temp, const fs::path& target,
                        const VideoWriteOptions& options) {
  const cv::Size size(seq.rgb[0].cols, seq.rgb[0].rows);
  cv::VideoWriter writer;
  try {
    writer.open(temp.string(),
                cv::VideoWriter::fourcc(options.fourcc[0], options.fourcc[1], options.fourcc[2],
                                        options.fourcc[3]),
                options.fps, size, true);
  } catch (const cv::Exception& e) {
    return UnavailableError(target.string() + ": OpenCV cannot write fourcc " + options.fourcc +
                            ": " + e.what());
  }
  if (!writer.isOpened()) {
    return UnavailableError(target.string() + ": no OpenCV backend writes fourcc " +
                            options.fourcc + " to " + target.extension().string());
  }
  for (const cv::Mat& frame : seq.rgb) writer.write(internal::RgbToBgr(frame));
  writer.release();
  return OkStatus();
}
#endif  // COLON3R_HAVE_VIDEOIO

Status WriteNativeFile(const Sequence& seq, const fs::path& temp, const fs::path& target,
                       const VideoWriteOptions& options) {
  auto writer = internal::MjpegAviWriter::Create(temp.string(), seq.rgb[0].cols, seq.rgb[0].rows,
                                                 options.fps);
  if (!writer.ok()) return writer.status().WithContext(target.string());
  for (const cv::Mat& frame : seq.rgb) {
    const Status status = writer->Write(internal::RgbToBgr(frame));
    if (!status.ok()) return status.WithContext(target.string());
  }
  const Status status = writer->Finish();
  if (!status.ok()) return status.WithContext(target.string());
  return OkStatus();
}

}  // namespace

Result<std::vector<std::string>> ListImageFiles(const std::string& dir) {
  std::error_code ec;
  fs::directory_iterator it(dir, ec);
  if (ec) return NotFoundError(dir + ": cannot list directory: " + ec.message());
  std::vector<std::string> names;
  for (const auto& entry : it) {
    if (entry.is_regular_file() && IsImageExtension(entry.path().extension().string())) {
      names.push_back(entry.path().filename().string());
    }
  }
  std::sort(names.begin(), names.end(), NaturalLess);
  for (auto& n : names) n = (fs::path(dir) / n).string();
  return names;
}

Status WriteVideo(const Sequence& seq, const std::string& dir, const VideoWriteOptions& options) {
  RETURN_IF_ERROR(internal::ValidateSequence(seq));
  if (options.fourcc.size() != 4) {
    return InvalidArgumentError("VideoWriteOptions.fourcc = '" + options.fourcc +
                                "', expected 4 characters");
  }
  if (!(options.fps > 0)) {
    return InvalidArgumentError("VideoWriteOptions.fps = " + std::to_string(options.fps) +
                                ", expected > 0");
  }
  RETURN_IF_ERROR(internal::MakeDirectories(dir));
  const fs::path target = fs::path(dir) / options.file_name;
  // The container is chosen by the extension, so the temporary file keeps it.
  const fs::path temp = fs::path(dir) / ("." + target.stem().string() + ".partial-" +
                                         std::to_string(::getpid()) + target.extension().string());
  const cv::Size size(seq.rgb[0].cols, seq.rgb[0].rows);
  const bool native =
      internal::AsciiLower(options.fourcc) == "mjpg" &&
      internal::AsciiLower(target.extension().string()) == ".avi";
  Status written;
  if (native) {
    written = WriteNativeFile(seq, temp, target, options);
  } else {
#if COLON3R_HAVE_VIDEOIO
    written = WriteVideoioFile(seq, temp, target, options);
#else
    return UnavailableError(target.string() + ": this build has no OpenCV videoio; only fourcc " +
                            "MJPG in a .avi file is written natively (got fourcc " +
                            options.fourcc + ", extension '" + target.extension().string() + "')");
#endif
  }
  if (!written.ok()) {
    std::error_code ec;
    fs::remove(temp, ec);
    return written;
  }
  std::error_code ec;
  fs::rename(temp, target, ec);
  if (ec) {
    fs::remove(temp, ec);
    return IoError(target.string() + ": cannot rename " + temp.string() + " over it");
  }
  const bool camera_known = seq.camera.model == CameraSpec::Model::kScaramuzza ||
                            (seq.camera.fx > 0 && seq.camera.fy > 0);
  if (camera_known && seq.camera.width == size.width && seq.camera.height == size.height) {
    RETURN_IF_ERROR(WriteFileAtomically((fs::path(dir) / kC3vdIntrinsicsFile).string(),
                                        FormatC3vdIntrinsics(C3vdCalibrationOf(seq.camera))));
  }
  if (options.write_ground_truth && (seq.has_depth() || seq.has_poses())) {
    C3vdWriteOptions gt;
    gt.write_rgb = false;
    gt.write_calibration = camera_known;
    RETURN_IF_ERROR(WriteC3vd(seq, (fs::path(dir) / kVideoGroundTruthDir).string(), gt));
  }
  return OkStatus();
}

Result<int64_t> CountVideoFrames(const std::string& path) {
  ASSIGN_OR_RETURN(const Source source, FindSource(path));
  if (source.video.empty()) return static_cast<int64_t>(source.images.size());
  ASSIGN_OR_RETURN(const Decoder decoder, ChooseDecoder(source.video));
  if (decoder == Decoder::kNative) {
    ASSIGN_OR_RETURN(const internal::MjpegAviReader reader, OpenNative(source.video));
    return reader.frame_count();
  }
#if COLON3R_HAVE_VIDEOIO
  ASSIGN_OR_RETURN(cv::VideoCapture capture, OpenVideo(source.video));
  int64_t n = 0;
  while (capture.grab()) ++n;
  return n;
#else
  return InternalError(source.video + ": no decoder");  // ChooseDecoder returned an error
#endif
}

Result<Sequence> ReadVideo(const std::string& path, const VideoReadOptions& options) {
  ASSIGN_OR_RETURN(const Source source, FindSource(path));
  Sequence seq;
  const FrameRange& range = options.range;
  if (range.start < 0) {
    return OutOfRangeError(path + ": start frame " + std::to_string(range.start) + " < 0");
  }
  double fps = 0;
  if (source.video.empty()) {
    seq.name = source.folder.filename().string();
    ASSIGN_OR_RETURN(const auto r,
                     internal::ResolveRange(range.start, range.count,
                                            static_cast<int64_t>(source.images.size()), path));
    for (int64_t k = r.first; k < r.first + r.second; ++k) {
      const std::string& file = source.images[static_cast<size_t>(k)];
      ASSIGN_OR_RETURN(const cv::Mat raw, ReadImage(file));
      ASSIGN_OR_RETURN(cv::Mat rgb, internal::ToRgb8(raw, file));
      if (!seq.rgb.empty() && rgb.size() != seq.rgb[0].size()) {
        return DataLossError(file + ": image is " + std::to_string(rgb.cols) + "x" +
                             std::to_string(rgb.rows) + ", expected " +
                             std::to_string(seq.rgb[0].cols) + "x" +
                             std::to_string(seq.rgb[0].rows) + " like the first frame");
      }
      seq.rgb.push_back(std::move(rgb));
    }
  } else {
    seq.name = fs::path(source.video).stem().string();
    if (seq.name == fs::path(kVideoFileName).stem().string()) {
      seq.name = source.folder.filename().string();
    }
    ASSIGN_OR_RETURN(const Decoder decoder, ChooseDecoder(source.video));
    if (decoder == Decoder::kNative) {
      RETURN_IF_ERROR(ReadNativeFrames(source.video, range, &seq.rgb, &fps));
    } else {
#if COLON3R_HAVE_VIDEOIO
      RETURN_IF_ERROR(ReadVideoioFrames(source.video, range, &seq.rgb, &fps));
#endif
    }
    if (seq.rgb.empty()) {
      return range.start > 0 ? OutOfRangeError(source.video + ": start frame " +
                                               std::to_string(range.start) + " past the end")
                             : DataLossError(source.video + ": no decodable frame");
    }
    if (fps > 0 && std::isfinite(fps)) {
      for (size_t i = 0; i < seq.rgb.size(); ++i) {
        seq.timestamps_s.push_back(static_cast<double>(range.start + static_cast<int64_t>(i)) /
                                   fps);
      }
    }
  }
  const int width = seq.rgb[0].cols, height = seq.rgb[0].rows;

  // Ground truth and camera.
  const fs::path gt = source.folder / kVideoGroundTruthDir;
  std::error_code ec;
  bool camera_set = false;
  if (options.load_ground_truth && fs::is_directory(gt, ec)) {
    const auto gt_frames = CountC3vdFrames(gt.string());
    const FrameRange gt_range{range.start, static_cast<int64_t>(seq.rgb.size())};
    if (gt_frames.ok() && *gt_frames > 0) {
      if (*gt_frames < range.start + static_cast<int64_t>(seq.rgb.size())) {
        return DataLossError(gt.string() + ": has " + std::to_string(*gt_frames) +
                             " frames of ground truth, the video needs " +
                             std::to_string(range.start + static_cast<int64_t>(seq.rgb.size())));
      }
      C3vdReadOptions c3vd;
      c3vd.range = gt_range;
      c3vd.load_rgb = false;
      c3vd.calibration_file = options.calibration_file;
      c3vd.default_to_v1_calibration = false;
      ASSIGN_OR_RETURN(Sequence truth, ReadC3vd(gt.string(), c3vd));
      seq.depth_cm = std::move(truth.depth_cm);
      seq.valid = std::move(truth.valid);
      seq.normals = std::move(truth.normals);
      seq.world_to_camera = std::move(truth.world_to_camera);
      seq.mesh = std::move(truth.mesh);
      seq.camera = truth.camera;
      camera_set = true;
    } else if (fs::is_regular_file(gt / "pose.txt", ec)) {
      ASSIGN_OR_RETURN(const std::string text, ReadFileToString((gt / "pose.txt").string()));
      ASSIGN_OR_RETURN(const auto poses, ParseC3vdPoses(text, (gt / "pose.txt").string()));
      const size_t end = static_cast<size_t>(range.start) + seq.rgb.size();
      if (poses.size() < end) {
        return DataLossError((gt / "pose.txt").string() + ": has " + std::to_string(poses.size()) +
                             " lines, the video needs " + std::to_string(end));
      }
      seq.world_to_camera.assign(poses.begin() + range.start, poses.begin() + end);
    }
    if (!seq.depth_cm.empty() && seq.depth_cm[0].size() != seq.rgb[0].size()) {
      return DataLossError(gt.string() + ": depth is " + std::to_string(seq.depth_cm[0].cols) +
                           "x" + std::to_string(seq.depth_cm[0].rows) + ", the video " +
                           std::to_string(width) + "x" + std::to_string(height));
    }
  }
  if (!camera_set || (seq.camera.model == CameraSpec::Model::kPinhole && seq.camera.fx <= 0)) {
    std::string calibration = options.calibration_file;
    if (calibration.empty()) {
      fs::path dir = source.folder;
      for (int up = 0; up <= 2 && calibration.empty(); ++up) {
        if (fs::is_regular_file(dir / kC3vdIntrinsicsFile, ec)) {
          calibration = (dir / kC3vdIntrinsicsFile).string();
        }
        if (!dir.has_parent_path() || dir.parent_path() == dir) break;
        dir = dir.parent_path();
      }
    }
    seq.camera = CameraSpec{};
    seq.camera.width = width;
    seq.camera.height = height;
    if (!calibration.empty()) {
      ASSIGN_OR_RETURN(const auto params, ReadC3vdIntrinsics(calibration));
      if (params.width != width || params.height != height) {
        return FailedPreconditionError(calibration + ": calibration is for " +
                                       std::to_string(params.width) + "x" +
                                       std::to_string(params.height) + ", frames are " +
                                       std::to_string(width) + "x" + std::to_string(height));
      }
      seq.camera = C3vdCameraSpec(params);
    }
  }
  return seq;
}

}  // namespace colon3r::data
