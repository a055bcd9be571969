// The one in-memory representation every dataset reader produces and every writer consumes: a
// sequence of frames with optional ground truth. Units and conventions as everywhere in Colon3R:
// depth is camera-axis z in cm (0 = invalid), poses are world-to-camera [R|t] in cm with OpenCV
// camera axes (x right, y down, z forward), pixel (u, v) = (column, row).
#pragma once

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include <optional>
#include <string>
#include <vector>

#include "colon3r/geometry/camera_models.hpp"

namespace colon3r::data {

// A camera model by value (the geometry library's CameraModel classes are built from it).
struct CameraSpec {
  enum class Model { kPinhole, kScaramuzza };
  Model model = Model::kPinhole;
  int width = 0, height = 0;
  double fx = 0, fy = 0, cx = 0, cy = 0;   // pinhole
  geometry::ScaramuzzaParams scaramuzza;  // Scaramuzza (its width/height equal the above)
};

// A triangle mesh in world coordinates (cm), e.g. the simulated lumen or C3VD's coverage mesh.
struct Mesh {
  std::vector<Eigen::Vector3f> vertices;
  std::vector<Eigen::Vector3i> faces;  // 0-based vertex indices
};

using Pose = Eigen::Matrix<double, 3, 4>;  // world-to-camera [R|t], t in cm

struct Sequence {
  std::string name;
  CameraSpec camera;
  std::vector<cv::Mat> rgb;          // CV_8UC3, RGB order (not OpenCV's BGR), H x W
  std::vector<double> timestamps_s;  // per frame; empty = frame index / fps unknown

  // Ground truth; each vector is empty when the source has none, else one entry per frame.
  std::vector<cv::Mat> depth_cm;         // CV_32FC1, 0 where invalid
  std::vector<Pose> world_to_camera;     // cm
  std::vector<cv::Mat> normals;          // CV_32FC3, camera frame, unit length (simulator, C3VD)
  std::vector<cv::Mat> valid;            // CV_8UC1, 255 = valid depth
  std::vector<cv::Mat> specular;         // CV_8UC1, 255 = specular highlight (simulator)
  std::optional<Mesh> mesh;              // surface (rigid domains) or rest surface (deforming)

  size_t size() const { return rgb.size(); }
  bool has_depth() const { return !depth_cm.empty(); }
  bool has_poses() const { return !world_to_camera.empty(); }
};

}  // namespace colon3r::data
