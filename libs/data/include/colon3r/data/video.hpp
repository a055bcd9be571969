// Videos and image folders: RGB frames without ground truth of their own, plus the Colon3R
// "video + ground truth" layout written by WriteVideo:
//
//   <dir>/video.avi               the frames: Motion-JPEG in an AVI 1.0 container
//   <dir>/camera_intrinsics.txt   the camera, C3VD INI format (c3vd.hpp), when known
//   <dir>/gt/                     ground truth in the C3VD v1 layout without colour files:
//                                 NNNN_depth.tiff, NNNN_normals.tiff, pose.txt,
//                                 coverage_mesh.obj, camera_intrinsics.txt (c3vd.hpp)
//
// Frame k of the video corresponds to index k of gt/.
//
// Motion-JPEG AVI (fourcc MJPG, .avi) is read and written by colon3r::data itself in every build,
// with the JPEG codec of image_io.hpp, so the same bytes come out with or without OpenCV's videoio
// module. Other codecs and containers (H.264, MP4, MKV, ...) go through OpenCV's videoio when the
// build has it (CMake's COLON3R_HAVE_VIDEOIO) and are refused otherwise.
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
  // "MJPG" (any case) with a .avi file name: written natively; any other four characters go to
  // OpenCV's videoio (a build without it returns Unavailable).
  std::string fourcc = "MJPG";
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
// the ground truth to <dir>/gt/; creates `dir`. MJPG .avi frames are JPEGs of quality 95, the
// frame rate is stored as round(fps * 1000) / 1000; such a file is limited to 4 GiB (OutOfRange
// beyond). Unavailable for another fourcc or container when the build has no OpenCV videoio or
// no videoio backend can encode it.
Status WriteVideo(const Sequence& seq, const std::string& dir,
                  const VideoWriteOptions& options = {});

// Reads frames from `path`: a video file (an MJPG AVI, or anything OpenCV's videoio opens where
// the build has it); a folder holding one video file (video.avi preferred; *.avi, *.mp4, *.mkv,
// *.mov) with its optional gt/ and calibration; or else a folder of images (*.png, *.jpg, *.jpeg,
// *.tif, *.tiff), ordered naturally ("2.png" before "10.png"). An MJPG AVI is read through
// its index, so a range decodes only its own frames. timestamps_s = index / fps for videos with a
// known frame rate. DataLoss names a frame that cannot be decoded, a truncated or malformed file,
// or gt/ with fewer frames. FailedPrecondition, naming the file, for a video that is not an MJPG
// AVI when the build has no OpenCV videoio (extract its frames to an image folder instead).
Result<Sequence> ReadVideo(const std::string& path, const VideoReadOptions& options = {});

// Frame count: from the index of an MJPG AVI (no decoding); by grabbing every frame of another
// video (videoio); the files of an image folder. Errors as ReadVideo's.
Result<int64_t> CountVideoFrames(const std::string& path);

// Image files of an image folder in natural order (exposed for tests).
Result<std::vector<std::string>> ListImageFiles(const std::string& dir);

}  // namespace colon3r::data
