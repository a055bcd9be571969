// C3VD (Bobrow et al. 2023) and C3VDv2 reader and writer (DATASETS.md §1).
//
// On disk (v1 flat layout, what WriteC3vd emits):
//   <seq>/NNNN_color.png      8-bit RGB (colour names may be unpadded: "0_color.png")
//         NNNN_depth.tiff     uint16 z-depth, value = trunc(65535 * clamp(z / 100 mm, 0, 1));
//                             0 = no hit, 65535 = >= 100 mm: both invalid
//         NNNN_normals.tiff   uint16 RGB, each of x, y, z: trunc(65535 * (n + 1) / 2), camera frame
//         pose.txt            line k = frame k: 16 comma-separated numbers, the COLUMN-MAJOR 4x4
//                             camera-to-world matrix, translation in mm
//         coverage_mesh.obj   "v x y z" (mm, world frame of pose.txt), "vt 0.0 0.0", "vt 1.0 1.0",
//                             "f i/t j/t k/t" (1-based)
//         camera_intrinsics.txt  v2 INI-style Scaramuzza calibration (see ParseC3vdIntrinsics)
// v2 layout (also read): rgb/NNNN.png, depth/NNNN_depth.tiff, normals/NNNN_normals.tiff, pose.txt,
// coverage_mesh.obj; camera_intrinsics.txt at the dataset level. A folder that holds neither
// layout but exactly one sub-folder that does is read through that sub-folder.
//
// In memory (sequence.hpp): depth in cm (0 = invalid), world-to-camera poses in cm, mesh in cm,
// normals unit-length camera-frame (x, y, z) with 0 where there was no hit.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "colon3r/core/status.hpp"
#include "colon3r/data/sequence.hpp"
#include "colon3r/data/windows.hpp"
#include "colon3r/geometry/camera_models.hpp"

namespace colon3r::data {

inline constexpr double kC3vdDepthMaxMm = 100.0;
inline constexpr uint16_t kC3vdDepthSaturated = 65535;
inline constexpr char kC3vdIntrinsicsFile[] = "camera_intrinsics.txt";

struct C3vdReadOptions {
  FrameRange range;  // frames to load (indices of the sorted frame list)
  // Calibration: this file when non-empty (INI format of ParseC3vdIntrinsics); else
  // camera_intrinsics.txt in the sequence folder or up to two folders above it; else the v1
  // CF-HQ190L values (ScaramuzzaParams::C3vdV1()) with a logged notice.
  std::string calibration_file;
  // false: when no calibration file is found, the camera is left unknown (a pinhole with
  // fx = fy = 0 and the image size) instead of the v1 values.
  bool default_to_v1_calibration = true;
  bool load_rgb = true;  // false: rgb stays empty (frame enumeration still uses it)
  bool load_depth = true;
  bool load_normals = true;
  bool load_mesh = true;
  geometry::ScaramuzzaParams::Stretch stretch = geometry::ScaramuzzaParams::Stretch::kRenderer;
};

struct C3vdWriteOptions {
  bool v2_layout = false;             // rgb/, depth/, normals/ sub-folders
  bool unpadded_color_names = false;  // "7_color.png" instead of "0007_color.png" (v1 only)
  bool write_rgb = true;              // false: ground truth only (video's gt/ folder)
  bool write_normals = true;          // when the sequence has normals
  bool write_mesh = true;             // when the sequence has a mesh
  bool write_calibration = true;      // camera_intrinsics.txt in the sequence folder
};

// Reads a C3VD sequence folder (v1 or v2 layout, see above). Frames are enumerated from the
// colour files (integer before the first '_' for v1, file stem for v2), sorted numerically;
// depth/normals are matched by the same integer (padded or not). pose.txt line k belongs to
// frame index k. Missing depth/normals/pose/mesh for the whole sequence leave those fields
// empty; a file missing for some frames only, or a malformed file, fails naming it.
// The camera is Scaramuzza, except for a calibration whose a2 = a3 = a4 = d = e = 0, which is an
// exact pinhole (fx = c a0, fy = a0) and is returned as one (what WriteC3vd emits for pinhole).
Result<Sequence> ReadC3vd(const std::string& dir, const C3vdReadOptions& options = {});

// Number of frames of a C3VD folder (colour files, else depth files), without decoding.
Result<int64_t> CountC3vdFrames(const std::string& dir);

// Writes `seq` (which must satisfy the Sequence invariants; camera width/height = image size)
// as a C3VD folder, creating `dir`. Every file is written atomically. Pinhole cameras are stored
// as the equivalent Scaramuzza calibration (a0 = fy, c = fx / fy, a2 = a3 = a4 = d = e = 0).
Status WriteC3vd(const Sequence& seq, const std::string& dir, const C3vdWriteOptions& options = {});

// ---- Individual files (exposed for tests and tools) ----

// camera_intrinsics.txt: ';' or '#' comments, optional "[section]" headers, "key = value" or
// "key=value" lines with keys width, height, cx, cy, a0..a4, c, d, e (all required; others are
// ignored). `source` names the file in errors: "<source> line 4: ...".
Result<geometry::ScaramuzzaParams> ParseC3vdIntrinsics(const std::string& text,
                                                       const std::string& source);
Result<geometry::ScaramuzzaParams> ReadC3vdIntrinsics(const std::string& path);
std::string FormatC3vdIntrinsics(const geometry::ScaramuzzaParams& params);
// The CameraSpec of a calibration (pinhole when exactly representable, see ReadC3vd).
CameraSpec C3vdCameraSpec(const geometry::ScaramuzzaParams& params);
// The calibration that WriteC3vd stores for `camera` (exact for both models).
geometry::ScaramuzzaParams C3vdCalibrationOf(const CameraSpec& camera);

// Calibration lookup of C3vdReadOptions::calibration_file for a sequence folder.
Result<geometry::ScaramuzzaParams> FindC3vdCalibration(const std::string& sequence_dir,
                                                       const std::string& explicit_file = "");

// pose.txt <-> world-to-camera poses in cm. Parse errors: "<source> line 17: expected 16
// comma-separated numbers, got 12", a non-number field, or a bottom row other than 0 0 0 1.
Result<std::vector<Pose>> ParseC3vdPoses(const std::string& text, const std::string& source);
std::string FormatC3vdPoses(const std::vector<Pose>& world_to_camera_cm);

// OBJ (mm) <-> Mesh (cm). Reads "v" and "f" lines (face corners "i", "i/t", "i//n", "i/t/n",
// negative = relative; polygons are fan-triangulated), ignores other records.
Result<Mesh> ParseObjMesh(const std::string& text, const std::string& source);
// C3VD's coverage_mesh.obj layout; every face is marked observed (vt index 1).
std::string FormatC3vdMesh(const Mesh& mesh_cm);

// 16-bit depth <-> cm: cm = v / 65535 * 10; 0 and 65535 decode to 0 (invalid).
cv::Mat EncodeC3vdDepth(const cv::Mat& depth_cm);   // CV_32FC1 -> CV_16UC1
cv::Mat DecodeC3vdDepth(const cv::Mat& depth_u16);  // CV_16UC1 -> CV_32FC1

// C3VD v1 sequence name -> its v2 re-release name ("cecum_t1_a" -> "c0_cecum_t1_v1") and back;
// nullopt for names outside the 22 registered v1 videos.
std::optional<std::string> C3vdV2NameOf(const std::string& v1_name);
std::optional<std::string> C3vdV1NameOf(const std::string& v2_name);

}  // namespace colon3r::data
