// Small hand-built sequences for the dataset reader/writer tests (no simulator needed).
#pragma once

#include <Eigen/Geometry>
#include <opencv2/core.hpp>

#include <cmath>

#include "colon3r/data/sequence.hpp"
#include "colon3r/geometry/camera_models.hpp"

namespace colon3r::data::testing {

// A world-to-camera pose: rotation about `axis` by `angle` rad, camera centre `centre` (cm).
inline Pose MakePose(const Eigen::Vector3d& axis, double angle, const Eigen::Vector3d& centre) {
  const Eigen::Matrix3d r = Eigen::AngleAxisd(angle, axis.normalized()).toRotationMatrix();
  Pose pose;
  pose.leftCols<3>() = r;
  pose.col(3) = -r * centre;
  return pose;
}

inline CameraSpec SmallPinhole(int width = 32, int height = 24) {
  CameraSpec c;
  c.model = CameraSpec::Model::kPinhole;
  c.width = width;
  c.height = height;
  c.fx = 0.9 * width;
  c.fy = 0.85 * width;
  c.cx = 0.5 * (width - 1) + 0.3;
  c.cy = 0.5 * (height - 1) - 0.2;
  c.scaramuzza.width = width;
  c.scaramuzza.height = height;
  return c;
}

// The C3VD v1 calibration rescaled (uniformly, exactly) to a small image of the same aspect.
inline geometry::ScaramuzzaParams SmallScaramuzzaParams(int width = 40, double aspect = 0.8) {
  geometry::ScaramuzzaParams p = geometry::ScaramuzzaParams::C3vdV1();
  const double s = static_cast<double>(width) / p.width;
  p.width = width;
  p.height = static_cast<int64_t>(std::lround(width * aspect));
  p.cx = s * p.cx + 0.5 * (s - 1);
  p.cy = s * p.cy + 0.5 * (s - 1);
  p.a0 *= s;
  p.a2 /= s;
  p.a3 /= s * s;
  p.a4 /= s * s * s;
  return p;
}

inline CameraSpec SmallScaramuzza(int width = 40, double aspect = 0.8) {
  CameraSpec c;
  c.model = CameraSpec::Model::kScaramuzza;
  c.scaramuzza = SmallScaramuzzaParams(width, aspect);
  c.width = static_cast<int>(c.scaramuzza.width);
  c.height = static_cast<int>(c.scaramuzza.height);
  return c;
}

// `frames` frames with a smooth colour pattern, depth in (0.5, 9.5) cm with a few invalid
// pixels, unit normals (0 where invalid), valid masks, moving poses and a 2-triangle mesh.
inline Sequence MakeSequence(int frames, const CameraSpec& camera) {
  Sequence seq;
  seq.name = "tiny";
  seq.camera = camera;
  const int w = camera.width, h = camera.height;
  for (int f = 0; f < frames; ++f) {
    cv::Mat rgb(h, w, CV_8UC3), depth(h, w, CV_32FC1), normals(h, w, CV_32FC3);
    for (int v = 0; v < h; ++v) {
      for (int u = 0; u < w; ++u) {
        rgb.at<cv::Vec3b>(v, u) = cv::Vec3b(static_cast<uchar>((u * 7 + f * 20) % 256),
                                            static_cast<uchar>((v * 9 + 3) % 256),
                                            static_cast<uchar>((u * v + 5 * f) % 256));
        depth.at<float>(v, u) = 0.5f + 9.0f * static_cast<float>((u + 2 * v + 3 * f) % 37) / 37.0f;
        Eigen::Vector3f n(std::sin(0.2f * u), std::cos(0.3f * v), -1.5f);
        n.normalize();
        normals.at<cv::Vec3f>(v, u) = cv::Vec3f(n.x(), n.y(), n.z());
      }
    }
    depth.at<float>(1, 2) = 0;  // invalid pixels
    depth.at<float>(h - 1, w - 1) = 0;
    normals.at<cv::Vec3f>(1, 2) = cv::Vec3f(0, 0, 0);
    normals.at<cv::Vec3f>(h - 1, w - 1) = cv::Vec3f(0, 0, 0);
    seq.rgb.push_back(rgb);
    seq.depth_cm.push_back(depth);
    seq.valid.push_back(depth > 0);
    seq.normals.push_back(normals);
    seq.world_to_camera.push_back(
        MakePose(Eigen::Vector3d(0.3, 1.0, -0.2), 0.1 * f + 0.05,
                 Eigen::Vector3d(0.5 * f, -0.25 * f + 1.0, 2.0 + 0.75 * f)));
  }
  Mesh mesh;
  mesh.vertices = {Eigen::Vector3f(0, 0, 5), Eigen::Vector3f(1, 0, 5.5f), Eigen::Vector3f(0, 1, 6),
                   Eigen::Vector3f(1.25f, 1.5f, 6.5f)};
  mesh.faces = {Eigen::Vector3i(0, 1, 2), Eigen::Vector3i(1, 3, 2)};
  seq.mesh = mesh;
  return seq;
}

inline double MaxAbsDiff(const cv::Mat& a, const cv::Mat& b) {
  return cv::norm(a, b, cv::NORM_INF);
}

inline double MaxPoseDiff(const Pose& a, const Pose& b) { return (a - b).cwiseAbs().maxCoeff(); }

}  // namespace colon3r::data::testing
