// A constructed scene for the map tests: cameras with known poses looking at a known depth
// function, cut into windows that each live in their own (known) similarity frame, as VGGT's
// windows do. Deterministic: no random engine, a hash decides outliers.
#pragma once

#include <ATen/ATen.h>
#include <Eigen/Geometry>

#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

#include "colon3r/geometry/se3.hpp"
#include "colon3r/mapping/global_map.hpp"

namespace colon3r::mapping::testing {

struct SyntheticScene {
  int height = 12, width = 16;
  double fx = 14, fy = 14, cx = 7.5, cy = 5.5;

  // Camera f: turning about y and moving forward along its own z, centre in world cm.
  geometry::SE3 WorldFromCamera(int f) const {
    geometry::SE3 pose;
    pose.R = Eigen::AngleAxisd(0.04 * f, Eigen::Vector3d::UnitY()).toRotationMatrix() *
             Eigen::AngleAxisd(0.02 * f, Eigen::Vector3d::UnitX()).toRotationMatrix();
    pose.t = Eigen::Vector3d(0.3 * f, -0.1 * f, 0.5 * f);
    return pose;
  }
  // Camera-axis depth (cm) of pixel (u, v) of frame f: a wavy wall 4-6 cm away.
  double Depth(int f, int v, int u) const {
    return 5.0 + 0.6 * std::sin(0.5 * u + 0.3 * f) + 0.4 * std::cos(0.7 * v - 0.2 * f);
  }
  Eigen::Vector3d WorldPoint(int f, int v, int u) const {
    const double z = Depth(f, v, u);
    return WorldFromCamera(f).Apply(Eigen::Vector3d((u - cx) / fx * z, (v - cy) / fy * z, z));
  }
};

// A similarity with rotation angle `angle` about `axis`, scale `s`, translation `t`.
inline geometry::Sim3 MakeSim3(double s, double angle, const Eigen::Vector3d& axis,
                               const Eigen::Vector3d& t) {
  geometry::Sim3 sim;
  sim.s = s;
  sim.R = Eigen::AngleAxisd(angle, axis.normalized()).toRotationMatrix();
  sim.t = t;
  return sim;
}

inline uint64_t Hash(uint64_t x) {
  x += 0x9e3779b97f4a7c15ull;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ull;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebull;
  return x ^ (x >> 31);
}
inline double Unit(uint64_t x) { return static_cast<double>(Hash(x) >> 11) * 0x1.0p-53; }

// Frames [start, start + count) seen in the frame `window_from_world`; a fraction `outliers` of
// the pixels (chosen by hash of `outlier_seed`, frame and pixel) get their point moved by up to
// 8 cm in every axis (gross errors with high confidence, like a specular highlight).
inline WindowPrediction MakeWindow(const SyntheticScene& scene, int start, int count,
                                   const geometry::Sim3& window_from_world, double outliers = 0,
                                   uint64_t outlier_seed = 0) {
  const int h = scene.height, w = scene.width;
  WindowPrediction p;
  p.sequence = "synthetic";
  p.points = at::empty({count, h, w, 3}, at::kFloat);
  p.confidence = at::empty({count, h, w}, at::kFloat);
  p.colors = at::empty({count, h, w, 3}, at::kByte);
  p.depth = at::empty({count, h, w}, at::kFloat);
  p.extrinsics = at::empty({count, 3, 4}, at::kFloat);
  p.intrinsics = at::zeros({count, 3, 3}, at::kFloat);
  for (int k = 0; k < count; ++k) {
    const int f = start + k;
    p.frame_ids.push_back(f);
    p.timestamps.push_back(0.1 * f);
    // Rigid window-to-camera in window units: the inverse of the camera's pose in the window.
    const geometry::SE3 world_from_camera = scene.WorldFromCamera(f);
    const Eigen::Matrix3d r = window_from_world.R * world_from_camera.R;
    const Eigen::Vector3d c = window_from_world.Apply(world_from_camera.t);
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) p.extrinsics[k][i][j] = r(j, i);
      p.extrinsics[k][i][3] = -(r.transpose() * c)(i);
    }
    p.intrinsics[k][0][0] = scene.fx, p.intrinsics[k][1][1] = scene.fy;
    p.intrinsics[k][0][2] = scene.cx, p.intrinsics[k][1][2] = scene.cy;
    p.intrinsics[k][2][2] = 1.0;
    float* pts = p.points[k].data_ptr<float>();
    float* conf = p.confidence[k].data_ptr<float>();
    uint8_t* rgb = p.colors[k].data_ptr<uint8_t>();
    float* depth = p.depth[k].data_ptr<float>();
    for (int v = 0; v < h; ++v) {
      for (int u = 0; u < w; ++u) {
        const int64_t i = static_cast<int64_t>(v) * w + u;
        Eigen::Vector3d x = window_from_world.Apply(scene.WorldPoint(f, v, u));
        const uint64_t id = (static_cast<uint64_t>(f) << 32) ^ static_cast<uint64_t>(i);
        if (Unit(id ^ (outlier_seed * 0x51ed27ull)) < outliers) {
          x += 8.0 * Eigen::Vector3d(Unit(id + 1) - 0.5, Unit(id + 2) - 0.5, Unit(id + 3) - 0.5) *
               window_from_world.s;
        }
        for (int a = 0; a < 3; ++a) pts[3 * i + a] = static_cast<float>(x[a]);
        conf[i] = static_cast<float>(1.0 + (u * 7 + v * 13 + f * 3) % 10);
        rgb[3 * i] = static_cast<uint8_t>(16 * u), rgb[3 * i + 1] = static_cast<uint8_t>(20 * v);
        rgb[3 * i + 2] = static_cast<uint8_t>(10 * f);
        depth[i] = static_cast<float>(window_from_world.s * scene.Depth(f, v, u));
      }
    }
  }
  return p;
}

}  // namespace colon3r::mapping::testing
