// Shared by the mapping tests and the eval-map CLI test: a map built from the ground truth itself
// (every valid GT depth pixel unprojected with the GT camera and pose, the cameras from the GT
// poses, all put through a known Sim(3)), and writers of the map directory's files that are
// independent of WriteMap (they follow map_io.hpp's format description byte by byte).
#pragma once

#include <ATen/ATen.h>
#include <Eigen/Geometry>

#include <cstdint>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <string>
#include <vector>

#include "colon3r/data/sequence.hpp"
#include "colon3r/data/window_tensors.hpp"
#include "colon3r/geometry/se3.hpp"
#include "colon3r/mapping/global_map.hpp"

namespace colon3r::testing {

struct GroundTruthMap {
  Eigen::Matrix3Xd world_points;               // [3,P] every valid GT pixel, world cm
  mapping::FusedCloud cloud;                   // the same points in the map frame
  std::vector<mapping::FramePose> trajectory;  // camera-to-map, one per frame
};

inline geometry::Sim3 ArbitrarySim3() {
  geometry::Sim3 s;
  s.s = 0.37;
  s.R = Eigen::AngleAxisd(1.1, Eigen::Vector3d(0.3, -0.5, 0.8).normalized()).toRotationMatrix();
  s.t = Eigen::Vector3d(4.0, -2.0, 7.0);
  return s;
}

inline geometry::Sim3 CameraToWorld(const data::Pose& world_to_camera) {
  geometry::Sim3 c;
  c.R = world_to_camera.leftCols<3>().transpose();
  c.t = -c.R * world_to_camera.col(3);
  return c;
}

// `map_from_world` maps GT world (cm) to the map frame. Timestamps: the sequence's, else the frame
// index (as `colon3r reconstruct` writes them).
inline GroundTruthMap MapFromGroundTruth(const data::Sequence& seq,
                                         const geometry::Sim3& map_from_world) {
  GroundTruthMap out;
  auto tensors = data::ToWindowTensors(seq);
  if (!tensors.ok() || !tensors->world_points.defined()) return out;
  // world_points are in frame 0's camera frame.
  const geometry::Sim3 world_from_first = CameraToWorld(seq.world_to_camera.front());
  const at::Tensor rows = tensors->valid.reshape({-1}).nonzero().squeeze(1);
  const at::Tensor first =
      tensors->world_points.reshape({-1, 3}).index_select(0, rows).to(at::kDouble).contiguous();
  out.world_points = world_from_first.Apply(Eigen::Matrix3Xd(
      Eigen::Map<const Eigen::Matrix3Xd>(first.data_ptr<double>(), 3, first.size(0))));
  const Eigen::Matrix3Xd map = map_from_world.Apply(out.world_points);
  const int64_t n = map.cols();
  out.cloud.points = at::empty({n, 3}, at::kFloat);
  out.cloud.colors = at::full({n, 3}, 200, at::kByte);
  out.cloud.confidence = at::full({n}, 2.5f, at::kFloat);
  float* p = out.cloud.points.data_ptr<float>();
  for (int64_t i = 0; i < n * 3; ++i) p[i] = static_cast<float>(map.data()[i]);
  for (size_t k = 0; k < seq.size(); ++k) {
    mapping::FramePose pose;
    pose.frame_id = static_cast<int64_t>(k);
    pose.timestamp =
        seq.timestamps_s.size() == seq.size() ? seq.timestamps_s[k] : static_cast<double>(k);
    pose.map_from_camera = map_from_world * CameraToWorld(seq.world_to_camera[k]);
    out.trajectory.push_back(pose);
  }
  return out;
}

// Binary little-endian PLY: x y z float, red green blue uchar, confidence float.
inline bool WritePlyFile(const std::string& path, const mapping::FusedCloud& cloud) {
  const int64_t n = cloud.points.size(0);
  std::string bytes = "ply\nformat binary_little_endian 1.0\ncomment test writer\nelement vertex " +
                      std::to_string(n) +
                      "\nproperty float x\nproperty float y\nproperty float z\n"
                      "property uchar red\nproperty uchar green\nproperty uchar blue\n"
                      "property float confidence\nend_header\n";
  const float* p = cloud.points.data_ptr<float>();
  const uint8_t* c = cloud.colors.data_ptr<uint8_t>();
  const float* w = cloud.confidence.data_ptr<float>();
  for (int64_t i = 0; i < n; ++i) {
    bytes.append(reinterpret_cast<const char*>(p + 3 * i), 12);
    bytes.append(reinterpret_cast<const char*>(c + 3 * i), 3);
    bytes.append(reinterpret_cast<const char*>(w + i), 4);
  }
  std::ofstream out(path, std::ios::binary);
  out << bytes;
  return static_cast<bool>(out);
}

// TUM: "timestamp tx ty tz qx qy qz qw" (camera-to-map), with a comment line.
inline bool WriteTumFile(const std::string& path,
                         const std::vector<mapping::FramePose>& trajectory) {
  std::ofstream out(path);
  out << "# timestamp tx ty tz qx qy qz qw\n";
  for (const mapping::FramePose& pose : trajectory) {
    const Eigen::Quaterniond q(pose.map_from_camera.R);
    char line[256];
    std::snprintf(line, sizeof(line), "%.9f %.9g %.9g %.9g %.12g %.12g %.12g %.12g\n",
                  pose.timestamp, pose.map_from_camera.t.x(), pose.map_from_camera.t.y(),
                  pose.map_from_camera.t.z(), q.x(), q.y(), q.z(), q.w());
    out << line;
  }
  return static_cast<bool>(out);
}

}  // namespace colon3r::testing
