#include "colon3r/data/simcol3d.hpp"

#include <Eigen/Geometry>
#include <opencv2/imgproc.hpp>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>

#include "colon3r/core/file_util.hpp"
#include "colon3r/data/image_io.hpp"
#include "io_util.hpp"

namespace colon3r::data {
namespace {

namespace fs = std::filesystem;

struct Trajectory {
  fs::path scene;
  std::string name;  // <X>
  fs::path frames() const { return scene / ("Frames_" + name); }
  fs::path positions() const { return scene / ("SavedPosition_" + name + ".txt"); }
  fs::path quaternions() const { return scene / ("SavedRotationQuaternion_" + name + ".txt"); }
};

Result<Trajectory> FindTrajectory(const std::string& path, const std::string& trajectory) {
  std::error_code ec;
  fs::path p = fs::absolute(path).lexically_normal();
  if (p.filename().empty()) p = p.parent_path();
  if (!fs::is_directory(p, ec)) return NotFoundError(path + ": not a directory");
  const std::string base = p.filename().string();
  if (base.rfind("Frames_", 0) == 0) return Trajectory{p.parent_path(), base.substr(7)};
  if (!trajectory.empty()) {
    Trajectory t{p, trajectory};
    if (!fs::is_directory(t.frames(), ec)) {
      return NotFoundError(path + ": no trajectory folder Frames_" + trajectory);
    }
    return t;
  }
  std::vector<std::string> found;
  for (const auto& entry : fs::directory_iterator(p, ec)) {
    const std::string name = entry.path().filename().string();
    if (entry.is_directory() && name.rfind("Frames_", 0) == 0) found.push_back(name.substr(7));
  }
  if (found.size() == 1) return Trajectory{p, found[0]};
  if (found.empty()) return NotFoundError(path + ": no Frames_<X> trajectory folder");
  std::string names;
  for (const auto& f : found) names += (names.empty() ? "" : ", ") + f;
  return InvalidArgumentError(path + ": several trajectories (" + names +
                              "); name one (Frames_<X> folder or the trajectory option)");
}

template <int N>
Result<std::vector<Eigen::Matrix<double, N, 1>>> ParseRows(const std::string& text,
                                                           const std::string& source,
                                                           const char* what) {
  std::vector<Eigen::Matrix<double, N, 1>> rows;
  const auto lines = internal::SplitLines(text);
  for (size_t i = 0; i < lines.size(); ++i) {
    const std::string where = source + " line " + std::to_string(i + 1);
    const auto fields = internal::SplitFields(lines[i], " \t,");
    if (static_cast<int>(fields.size()) != N) {
      return DataLossError(where + ": expected " + std::to_string(N) + " numbers (" + what +
                           "), got " + std::to_string(fields.size()));
    }
    Eigen::Matrix<double, N, 1> row;
    for (int k = 0; k < N; ++k) {
      ASSIGN_OR_RETURN(row[k],
                       internal::ParseDouble(fields[k], where + " field " + std::to_string(k + 1)));
    }
    rows.push_back(row);
  }
  return rows;
}

std::string Scientific(double v) {
  char buffer[40];
  std::snprintf(buffer, sizeof(buffer), "%.18e", v);  // NumPy savetxt's default
  return buffer;
}

const Eigen::Matrix3d& FlipY() {
  static const Eigen::Matrix3d s = Eigen::Vector3d(1, -1, 1).asDiagonal();
  return s;
}

}  // namespace

cv::Mat EncodeSimcolDepth(const cv::Mat& depth_cm) {
  cv::Mat out(depth_cm.rows, depth_cm.cols, CV_16UC1);
  for (int r = 0; r < depth_cm.rows; ++r) {
    const float* in = depth_cm.ptr<float>(r);
    uint16_t* o = out.ptr<uint16_t>(r);
    for (int c = 0; c < depth_cm.cols; ++c) {
      const double d = in[c];
      if (!(d > 0) || !std::isfinite(d)) {
        o[c] = 0;
        continue;
      }
      const double level = std::round(std::clamp(d / kSimcolDepthMaxCm, 0.0, 1.0) * 255.0);
      o[c] = static_cast<uint16_t>(level * 256.0);
    }
  }
  return out;
}

cv::Mat DecodeSimcolDepth(const cv::Mat& depth_u16) {
  cv::Mat out(depth_u16.rows, depth_u16.cols, CV_32FC1);
  for (int r = 0; r < depth_u16.rows; ++r) {
    const uint16_t* in = depth_u16.ptr<uint16_t>(r);
    float* o = out.ptr<float>(r);
    for (int c = 0; c < depth_u16.cols; ++c) {
      const uint16_t v = in[c];
      o[c] = (v == 0 || v >= kSimcolDepthSaturated)
                 ? 0.0f
                 : static_cast<float>(v / static_cast<double>(kSimcolDepthSaturated) *
                                      kSimcolDepthMaxCm);
    }
  }
  return out;
}

Result<std::array<double, 9>> ParseSimcolCam(const std::string& text, const std::string& source) {
  const auto lines = internal::SplitLines(text);
  std::array<double, 9> values{};
  bool seen = false;
  for (size_t i = 0; i < lines.size(); ++i) {
    const std::string where = source + " line " + std::to_string(i + 1);
    const auto fields = internal::SplitFields(lines[i], " \t,");
    if (fields.empty()) continue;
    if (seen) return DataLossError(where + ": expected a single line of 9 numbers, got a second");
    if (fields.size() != 9) {
      return DataLossError(where + ": expected 9 numbers, got " + std::to_string(fields.size()));
    }
    for (int k = 0; k < 9; ++k) {
      ASSIGN_OR_RETURN(values[k],
                       internal::ParseDouble(fields[k], where + " field " + std::to_string(k + 1)));
    }
    seen = true;
  }
  if (!seen) return DataLossError(source + ": empty, expected one line of 9 numbers");
  return values;
}

Result<CameraSpec> SimcolCameraSpec(const std::array<double, 9>& v, int width, int height,
                                    const std::string& source) {
  CameraSpec spec;
  spec.model = CameraSpec::Model::kPinhole;
  spec.width = width;
  spec.height = height;
  const bool zeros = v[1] == 0 && v[3] == 0 && v[6] == 0 && v[7] == 0 && v[8] == 1;
  if (!zeros || !(v[0] > 0) || !(v[4] > 0)) {
    return DataLossError(source +
                         ": expected a row-major K 'fx 0 cx 0 fy cy 0 0 1' with fx, fy > 0");
  }
  if (v[0] == v[2] && v[4] == v[5]) {
    spec.fx = spec.fy = v[0];
    spec.cx = width / 2.0;
    spec.cy = height / 2.0;
  } else {
    spec.fx = v[0];
    spec.cx = v[2];
    spec.fy = v[4];
    spec.cy = v[5];
  }
  spec.scaramuzza.width = width;
  spec.scaramuzza.height = height;
  return spec;
}

std::string FormatSimcolCam(const CameraSpec& c) {
  const double k[9] = {c.fx, 0, c.cx, 0, c.fy, c.cy, 0, 0, 1};
  std::string out;
  for (int i = 0; i < 9; ++i) out += (i ? " " : "") + internal::FormatDouble(k[i], 17);
  return out + "\n";
}

Result<std::vector<Eigen::Vector3d>> ParseSimcolPositions(const std::string& text,
                                                          const std::string& source) {
  return ParseRows<3>(text, source, "tx ty tz");
}

Result<std::vector<Eigen::Vector4d>> ParseSimcolQuaternions(const std::string& text,
                                                            const std::string& source) {
  ASSIGN_OR_RETURN(auto rows, ParseRows<4>(text, source, "qx qy qz qw"));
  for (size_t i = 0; i < rows.size(); ++i) {
    if (rows[i].norm() < 1e-6) {
      return DataLossError(source + " line " + std::to_string(i + 1) +
                           ": quaternion has zero norm, expected a rotation");
    }
  }
  return rows;
}

Pose SimcolToWorldToCamera(const Eigen::Vector3d& position_cm, const Eigen::Vector4d& q) {
  const Eigen::Quaterniond quat(q[3], q[0], q[1], q[2]);
  const Eigen::Matrix3d r_lh = quat.normalized().toRotationMatrix();
  const Eigen::Matrix3d r_c2w = FlipY() * r_lh * FlipY();
  const Eigen::Vector3d t_c2w = FlipY() * position_cm;
  Pose pose;
  pose.leftCols<3>() = r_c2w.transpose();
  pose.col(3) = -r_c2w.transpose() * t_c2w;
  return pose;
}

std::pair<Eigen::Vector3d, Eigen::Vector4d> WorldToCameraToSimcol(const Pose& w2c) {
  const Eigen::Matrix3d r = w2c.leftCols<3>();
  const Eigen::Matrix3d r_c2w = r.transpose();
  const Eigen::Vector3d t_c2w = -r.transpose() * w2c.col(3);
  const Eigen::Matrix3d r_lh = FlipY() * r_c2w * FlipY();
  Eigen::Quaterniond q(r_lh);
  q.normalize();
  if (q.w() < 0) q.coeffs() = -q.coeffs();
  return {FlipY() * t_c2w, Eigen::Vector4d(q.x(), q.y(), q.z(), q.w())};
}

Result<int64_t> CountSimcol3dFrames(const std::string& path, const std::string& trajectory) {
  ASSIGN_OR_RETURN(const Trajectory t, FindTrajectory(path, trajectory));
  ASSIGN_OR_RETURN(const auto frames,
                   internal::ListIndexedFiles(t.frames().string(), "FrameBuffer_", ".png"));
  return static_cast<int64_t>(frames.size());
}

Result<Sequence> ReadSimcol3d(const std::string& path, const Simcol3dReadOptions& options) {
  ASSIGN_OR_RETURN(const Trajectory t, FindTrajectory(path, options.trajectory));
  const std::string frames_dir = t.frames().string();
  ASSIGN_OR_RETURN(const auto frames,
                   internal::ListIndexedFiles(frames_dir, "FrameBuffer_", ".png"));
  if (frames.empty()) return NotFoundError(frames_dir + ": no FrameBuffer_NNNN.png frames");
  ASSIGN_OR_RETURN(const auto depths, internal::ListIndexedFiles(frames_dir, "Depth_", ".png"));
  std::map<int64_t, std::string> depth_by_index;
  for (const auto& d : depths) depth_by_index.emplace(d.index, d.path);
  ASSIGN_OR_RETURN(const auto range,
                   internal::ResolveRange(options.range.start, options.range.count,
                                          static_cast<int64_t>(frames.size()), frames_dir));

  Sequence seq;
  seq.name = t.scene.filename().string() + "/" + t.name;
  int width = 0, height = 0;
  auto check_size = [&](const cv::Mat& m, const std::string& where) -> Status {
    if (width == 0) {
      width = m.cols;
      height = m.rows;
    } else if (m.cols != width || m.rows != height) {
      return DataLossError(where + ": image is " + std::to_string(m.cols) + "x" +
                           std::to_string(m.rows) + ", expected " + std::to_string(width) + "x" +
                           std::to_string(height) + " like the first frame");
    }
    return OkStatus();
  };
  std::vector<int64_t> indices;
  const bool load_depth = options.load_depth && !depths.empty();
  for (int64_t k = range.first; k < range.first + range.second; ++k) {
    const auto& frame = frames[static_cast<size_t>(k)];
    indices.push_back(frame.index);
    if (options.load_rgb || (width == 0 && !load_depth)) {
      ASSIGN_OR_RETURN(const cv::Mat raw, ReadImage(frame.path));
      ASSIGN_OR_RETURN(cv::Mat rgb, internal::ToRgb8(raw, frame.path));
      RETURN_IF_ERROR(check_size(rgb, frame.path));
      if (options.load_rgb) seq.rgb.push_back(std::move(rgb));
    }
    if (load_depth) {
      auto it = depth_by_index.find(frame.index);
      if (it == depth_by_index.end()) {
        char name[64];
        std::snprintf(name, sizeof(name), "Depth_%04lld.png", static_cast<long long>(frame.index));
        return DataLossError(frames_dir + ": frame " + std::to_string(frame.index) +
                             " has no depth file (expected " + name + ")");
      }
      ASSIGN_OR_RETURN(const cv::Mat raw, ReadImage(it->second));
      cv::Mat grey = raw;
      if (raw.channels() != 1) cv::extractChannel(raw, grey, 0);
      if (grey.depth() == CV_8U) grey.convertTo(grey, CV_16U, 256.0);
      if (grey.depth() != CV_16U) {
        return DataLossError(it->second + ": expected a 16-bit grey depth PNG, got OpenCV depth " +
                             std::to_string(raw.depth()));
      }
      RETURN_IF_ERROR(check_size(grey, it->second));
      cv::Mat depth = DecodeSimcolDepth(grey);
      seq.valid.push_back(depth > 0);
      seq.depth_cm.push_back(std::move(depth));
    }
  }

  std::error_code ec;
  const bool has_pos = fs::is_regular_file(t.positions(), ec);
  const bool has_quat = fs::is_regular_file(t.quaternions(), ec);
  if (has_pos != has_quat) {
    return NotFoundError((has_pos ? t.quaternions() : t.positions()).string() +
                         ": missing (the other pose file of the trajectory exists)");
  }
  if (has_pos) {
    ASSIGN_OR_RETURN(const std::string pos_text, ReadFileToString(t.positions().string()));
    ASSIGN_OR_RETURN(const std::string quat_text, ReadFileToString(t.quaternions().string()));
    ASSIGN_OR_RETURN(const auto positions, ParseSimcolPositions(pos_text, t.positions().string()));
    ASSIGN_OR_RETURN(const auto quats, ParseSimcolQuaternions(quat_text, t.quaternions().string()));
    if (positions.size() != quats.size()) {
      return DataLossError(t.quaternions().string() + ": has " + std::to_string(quats.size()) +
                           " lines, " + t.positions().filename().string() + " has " +
                           std::to_string(positions.size()));
    }
    for (const int64_t index : indices) {
      if (index >= static_cast<int64_t>(positions.size())) {
        return DataLossError(t.positions().string() + ": has " + std::to_string(positions.size()) +
                             " lines, frame " + std::to_string(index) + " needs line " +
                             std::to_string(index + 1) + " (truncated?)");
      }
      seq.world_to_camera.push_back(SimcolToWorldToCamera(positions[static_cast<size_t>(index)],
                                                          quats[static_cast<size_t>(index)]));
    }
  }

  const fs::path cam_path = t.scene / "cam.txt";
  ASSIGN_OR_RETURN(const std::string cam_text, ReadFileToString(cam_path.string()));
  ASSIGN_OR_RETURN(const auto cam_values, ParseSimcolCam(cam_text, cam_path.string()));
  ASSIGN_OR_RETURN(seq.camera, SimcolCameraSpec(cam_values, width, height, cam_path.string()));
  return seq;
}

Status WriteSimcol3d(const Sequence& seq, const std::string& scene_dir,
                     const Simcol3dWriteOptions& options) {
  RETURN_IF_ERROR(internal::ValidateSequence(seq));
  if (seq.camera.model != CameraSpec::Model::kPinhole || !(seq.camera.fx > 0) ||
      !(seq.camera.fy > 0)) {
    return InvalidArgumentError("sequence '" + seq.name +
                                "': SimCol3D stores a pinhole camera (fx, fy > 0); resample the "
                                "Scaramuzza camera to a pinhole first (ResampleToPinhole)");
  }
  if (options.trajectory.empty() || options.trajectory.find('/') != std::string::npos) {
    return InvalidArgumentError("Simcol3dWriteOptions.trajectory = '" + options.trajectory +
                                "', expected a non-empty name without '/'");
  }
  const Trajectory t{fs::path(scene_dir), options.trajectory};
  RETURN_IF_ERROR(internal::MakeDirectories(t.frames().string()));
  for (size_t i = 0; i < seq.size(); ++i) {
    char rgb_name[64], depth_name[64];
    std::snprintf(rgb_name, sizeof(rgb_name), "FrameBuffer_%04zu.png", i);
    std::snprintf(depth_name, sizeof(depth_name), "Depth_%04zu.png", i);
    cv::Mat bgra8, bgra16;
    cv::cvtColor(seq.rgb[i], bgra8, cv::COLOR_RGB2BGRA);
    bgra8.convertTo(bgra16, CV_16U, 256.0);
    RETURN_IF_ERROR(WriteImage((t.frames() / rgb_name).string(), bgra16));
    if (seq.has_depth()) {
      RETURN_IF_ERROR(WriteImage(
          (t.frames() / depth_name).string(), EncodeSimcolDepth(internal::MaskedDepth(seq, i))));
    }
  }
  if (seq.has_poses()) {
    std::string pos, quat;
    for (const Pose& pose : seq.world_to_camera) {
      const auto [p, q] = WorldToCameraToSimcol(pose);
      pos += Scientific(p[0]) + " " + Scientific(p[1]) + " " + Scientific(p[2]) + "\n";
      quat += Scientific(q[0]) + " " + Scientific(q[1]) + " " + Scientific(q[2]) + " " +
              Scientific(q[3]) + "\n";
    }
    RETURN_IF_ERROR(WriteFileAtomically(t.positions().string(), pos));
    RETURN_IF_ERROR(WriteFileAtomically(t.quaternions().string(), quat));
  }
  return WriteFileAtomically((fs::path(scene_dir) / "cam.txt").string(),
                             FormatSimcolCam(seq.camera));
}

}  // namespace colon3r::data
