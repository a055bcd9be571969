// Videos and image folders: RGB frames through OpenCV, without ground truth of their own, plus
// the Colon3R "video + ground truth" layout written by WriteVideo:
//
//   <dir>/video.avi               the frames (MJPG in AVI: writable by every OpenCV build)
//   <dir>/camera_intrinsics.txt   the camera, C3VD INI format (c3vd.hpp), when known
//   <dir>/gt/                     ground truth in the C3VD v1 layout without colour files:
//                                 NNNN_depth.tiff, NNNN_normals.tiff, pose.txt,
//                                 coverage_mesh.obj, camera_intrinsics.txt (c3vd.hpp)
//
// Frame k of the video corresponds to index k of gt/.
#pragma once

#include <string>
#include <vector>

#include "colon3r/core/status.hpp"
#include "colon3r/data/sequence.hpp"
#include "colon3r/data/windows.hpp"

namespace colon3r::data {

inline constexpr char kVideoFileName[] = "video.avi";
inline constexpr char kVideoGroundTruthDir[] = "gt";

struct VideoWriteOptions {
  double fps = 30.0;
  std::string fourcc = "MJPG";             // any four characters OpenCV's backends accept
  std::string file_name = kVideoFileName;  // extension picks the container (.avi, .mp4)
  bool write_ground_truth = true;          // gt/ when the sequence has depth or poses
};

struct VideoReadOptions {
  FrameRange range;
  // Camera: this C3VD-format file when non-empty; else gt/camera_intrinsics.txt or
  // camera_intrinsics.txt beside the video (or up to two folders above); else unknown
  // (pinhole with fx = fy = 0 and the frame size).
  std::string calibration_file;
  bool load_ground_truth = true;  // attach gt/ when present
};

// Writes seq.rgb to <dir>/<file_name> (atomically: temporary file + rename) and, when enabled,
// the ground truth to <dir>/gt/; creates `dir`. Unavailable when no OpenCV backend can encode
// the fourcc in that container.
Status WriteVideo(const Sequence& seq, const std::string& dir,
                  const VideoWriteOptions& options = {});

// Reads frames from `path`: a video file (anything OpenCV's backends open); a folder holding
// one video file (video.avi preferred; *.avi, *.mp4, *.mkv, *.mov) with its optional gt/ and
// calibration; or else a folder of images (*.png, *.jpg, *.jpeg, *.bmp, *.tif, *.tiff),
// ordered naturally ("2.png" before "10.png"). timestamps_s = index / fps for videos with a
// known frame rate. DataLoss names a frame that cannot be decoded, or gt/ with fewer frames.
Result<Sequence> ReadVideo(const std::string& path, const VideoReadOptions& options = {});

// Frame count: decodes (grabs) every frame of a video; counts files of an image folder.
Result<int64_t> CountVideoFrames(const std::string& path);

// Image files of an image folder in natural order (exposed for tests).
Result<std::vector<std::string>> ListImageFiles(const std::string& dir);

}  // namespace colon3r::data
