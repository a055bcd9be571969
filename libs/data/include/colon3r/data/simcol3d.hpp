// SimCol3D / SyntheticColon (Rau et al. 2023) reader and writer (DATASETS.md §2).
//
// On disk (one scene folder, one or more trajectories <X>, e.g. S1, B5, O1):
//   <scene>/cam.txt                          one line of 9 numbers (see SimcolCameraSpec)
//   <scene>/SavedPosition_<X>.txt            per frame "tx ty tz", cm, Unity left-handed
//   <scene>/SavedRotationQuaternion_<X>.txt  per frame "qx qy qz qw" (scalar last), Unity
//   <scene>/Frames_<X>/FrameBuffer_NNNN.png  16-bit RGBA holding 8-bit data x 256, alpha 65280
//   <scene>/Frames_<X>/Depth_NNNN.png        16-bit grey, 8-bit data x 256; cm = v / 65280 * 20
// Poses are camera-to-world in Unity's left-handed frame: P = [R(q) t; 0 1] and the right-handed
// camera-to-world (OpenCV camera axes) is S P S with S = diag(1, -1, 1, 1) (official eval script).
// Depth 0 and the saturation value 65280 (>= 20 cm) are invalid (decoded to 0).
#pragma once

#include <Eigen/Core>

#include <array>
#include <string>
#include <utility>
#include <vector>

#include "colon3r/core/status.hpp"
#include "colon3r/data/sequence.hpp"
#include "colon3r/data/windows.hpp"

namespace colon3r::data {

inline constexpr double kSimcolDepthMaxCm = 20.0;
inline constexpr uint16_t kSimcolDepthSaturated = 65280;  // 255 * 256

struct Simcol3dReadOptions {
  FrameRange range;
  // Trajectory suffix (e.g. "O1") when the path is a scene folder holding several Frames_<X>.
  std::string trajectory;
  bool load_rgb = true;
  bool load_depth = true;
};

struct Simcol3dWriteOptions {
  std::string trajectory = "T1";  // <X> of Frames_<X>, SavedPosition_<X>.txt, ...
};

// Reads one trajectory. `path` is its Frames_<X> folder, or the scene folder (then
// options.trajectory selects <X>, or the scene must hold exactly one Frames_* folder). Frames are
// the FrameBuffer_<int>.png files sorted numerically; line k of the pose files belongs to frame
// index k. Depth, pose files are optional for the whole trajectory; cam.txt is required.
// The sequence name is "<scene>/<X>".
Result<Sequence> ReadSimcol3d(const std::string& path, const Simcol3dReadOptions& options = {});
Result<int64_t> CountSimcol3dFrames(const std::string& path, const std::string& trajectory = "");

// Writes `seq` as trajectory options.trajectory of the scene folder `scene_dir` (created).
// The camera must be pinhole (resample a Scaramuzza sequence first, preprocess.hpp).
// Atomic per file. Depth is rounded to the 20/255 cm grid; >= 20 cm is stored saturated.
Status WriteSimcol3d(const Sequence& seq, const std::string& scene_dir,
                     const Simcol3dWriteOptions& options = {});

// ---- Individual files ----

// cam.txt: exactly one non-empty line of 9 numbers (whitespace- or comma-separated).
Result<std::array<double, 9>> ParseSimcolCam(const std::string& text, const std::string& source);
// Interpretation of the 9 numbers for an image of width x height. A proper row-major K
// (fx 0 cx / 0 fy cy / 0 0 1) is read as such, except the pattern of the released files
// (K[0] == K[2] and K[4] == K[5], e.g. "227.60416 0 227.60416 0 237.5 237.5 0 0 1"), which is
// read as most peers do: fx = fy = K[0], cx = width / 2, cy = height / 2 (DATASETS.md §2.5).
// DataLoss when the numbers are neither.
Result<CameraSpec> SimcolCameraSpec(const std::array<double, 9>& values, int width, int height,
                                    const std::string& source);
// Row-major K of a pinhole camera, one line.
std::string FormatSimcolCam(const CameraSpec& pinhole);

// Position (3 numbers) / quaternion (4 numbers) files, one line per frame, whitespace-separated.
// "<source> line 5: expected 4 numbers (qx qy qz qw), got 3".
Result<std::vector<Eigen::Vector3d>> ParseSimcolPositions(const std::string& text,
                                                          const std::string& source);
Result<std::vector<Eigen::Vector4d>> ParseSimcolQuaternions(const std::string& text,
                                                            const std::string& source);

// Unity left-handed camera-to-world (position cm, quaternion qx qy qz qw, normalised here) ->
// world-to-camera in cm, right-handed, OpenCV camera axes. And the inverse (quaternion with
// qw >= 0).
Pose SimcolToWorldToCamera(const Eigen::Vector3d& position_cm, const Eigen::Vector4d& quat_xyzw);
std::pair<Eigen::Vector3d, Eigen::Vector4d> WorldToCameraToSimcol(const Pose& world_to_camera);

// 16-bit depth <-> cm (see the file comment).
cv::Mat EncodeSimcolDepth(const cv::Mat& depth_cm);   // CV_32FC1 -> CV_16UC1
cv::Mat DecodeSimcolDepth(const cv::Mat& depth_u16);  // CV_16UC1 -> CV_32FC1

}  // namespace colon3r::data
