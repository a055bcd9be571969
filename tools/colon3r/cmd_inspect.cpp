// `colon3r inspect DIR [--format c3vd|simcol3d|video] [--json] [--camera FILE]`: what a
// dataset folder holds, read through the libs/data readers: frame count, image size, camera
// model and parameters, depth range in cm (valid pixels only: the formats' 0 and saturation
// values are invalid), first and last world-to-camera pose (cm) and the trajectory length (sum
// of distances between consecutive camera centres, cm). Frames are read in chunks, so long
// sequences do not have to fit in memory.
//
// JSON keys: frames, width, height, camera ({"model":"scaramuzza", width, height, cx, cy,
// a0..a4, c, d, e} | {"model":"pinhole", width, height, fx, fy, cx, cy} | {"model":"unknown",
// width, height}), depth_min_cm, depth_max_cm (null without depth), first_pose, last_pose
// (3x4 row-major arrays, null without poses), path_length_cm (null without poses).
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <optional>

#include "colon3r/data/c3vd.hpp"
#include "colon3r/data/simcol3d.hpp"
#include "colon3r/data/video.hpp"
#include "colon3r/data/window_dataset.hpp"
#include "colon3r/data/windows.hpp"
#include "commands.hpp"

namespace colon3r::cli {
namespace {

constexpr int64_t kChunkFrames = 32;

struct Summary {
  int64_t frames = 0;
  data::CameraSpec camera;
  double depth_min = std::numeric_limits<double>::infinity();
  double depth_max = -std::numeric_limits<double>::infinity();
  bool has_depth = false;
  std::optional<data::Pose> first_pose, last_pose;
  double path_length = 0;
};

Result<data::Sequence> ReadChunk(data::DatasetFormat format, const std::string& dir,
                                 const std::string& calibration, int64_t start) {
  const data::FrameRange range{start, kChunkFrames};
  switch (format) {
    case data::DatasetFormat::kC3vd: {
      data::C3vdReadOptions o;
      o.range = range;
      o.calibration_file = calibration;
      o.load_rgb = false;
      o.load_normals = false;
      o.load_mesh = false;
      return data::ReadC3vd(dir, o);
    }
    case data::DatasetFormat::kSimcol3d: {
      data::Simcol3dReadOptions o;
      o.range = range;
      o.load_rgb = false;
      return data::ReadSimcol3d(dir, o);
    }
    case data::DatasetFormat::kVideo: {
      data::VideoReadOptions o;
      o.range = range;
      o.calibration_file = calibration;
      return data::ReadVideo(dir, o);
    }
  }
  return InternalError("unknown format");
}

Result<Summary> Summarise(data::DatasetFormat format, const std::string& dir,
                          const std::string& calibration) {
  Summary s;
  ASSIGN_OR_RETURN(s.frames, data::CountDatasetFrames(format, dir));
  if (s.frames == 0) return NotFoundError(dir + ": no frames");
  std::optional<Eigen::Vector3d> previous_centre;
  for (int64_t start = 0; start < s.frames; start += kChunkFrames) {
    ASSIGN_OR_RETURN(const data::Sequence chunk, ReadChunk(format, dir, calibration, start));
    if (start == 0) s.camera = chunk.camera;
    for (const cv::Mat& depth : chunk.depth_cm) {
      const cv::Mat valid = depth > 0;
      if (cv::countNonZero(valid) == 0) continue;
      double lo = 0, hi = 0;
      cv::minMaxLoc(depth, &lo, &hi, nullptr, nullptr, valid);
      s.depth_min = std::min(s.depth_min, lo);
      s.depth_max = std::max(s.depth_max, hi);
      s.has_depth = true;
    }
    for (const data::Pose& pose : chunk.world_to_camera) {
      if (!s.first_pose) s.first_pose = pose;
      s.last_pose = pose;
      const Eigen::Vector3d centre = -pose.leftCols<3>().transpose() * pose.col(3);
      if (previous_centre) s.path_length += (centre - *previous_centre).norm();
      previous_centre = centre;
    }
  }
  return s;
}

nlohmann::json CameraJson(const data::CameraSpec& c) {
  nlohmann::json j;
  if (c.model == data::CameraSpec::Model::kScaramuzza) {
    const auto& p = c.scaramuzza;
    j = {{"model", "scaramuzza"},
         {"width", c.width},
         {"height", c.height},
         {"cx", p.cx},
         {"cy", p.cy},
         {"a0", p.a0},
         {"a1", p.a1},
         {"a2", p.a2},
         {"a3", p.a3},
         {"a4", p.a4},
         {"c", p.c},
         {"d", p.d},
         {"e", p.e}};
  } else if (c.fx > 0 && c.fy > 0) {
    j = {{"model", "pinhole"}, {"width", c.width}, {"height", c.height}, {"fx", c.fx},
         {"fy", c.fy},         {"cx", c.cx},       {"cy", c.cy}};
  } else {
    j = {{"model", "unknown"}, {"width", c.width}, {"height", c.height}};
  }
  return j;
}

nlohmann::json PoseJson(const std::optional<data::Pose>& pose) {
  if (!pose) return nullptr;
  nlohmann::json rows = nlohmann::json::array();
  for (int r = 0; r < 3; ++r) {
    rows.push_back({(*pose)(r, 0), (*pose)(r, 1), (*pose)(r, 2), (*pose)(r, 3)});
  }
  return rows;
}

void PrintPose(const char* label, const std::optional<data::Pose>& pose) {
  if (!pose) {
    std::printf("%s: none\n", label);
    return;
  }
  std::printf("%s (world-to-camera [R|t], t in cm):\n", label);
  for (int r = 0; r < 3; ++r) {
    std::printf("  % .6f % .6f % .6f  % .4f\n", (*pose)(r, 0), (*pose)(r, 1), (*pose)(r, 2),
                (*pose)(r, 3));
  }
}

Status RunInspect(const Flags& flags) {
  if (flags.positional().size() != 1) {
    return InvalidArgumentError("expected one dataset folder (or video file), got " +
                                std::to_string(flags.positional().size()) + " arguments");
  }
  const std::string dir = flags.positional()[0];
  ASSIGN_OR_RETURN(const data::DatasetFormat format,
                   data::ResolveDatasetFormat(flags.Get("format"), dir));
  ASSIGN_OR_RETURN(const Summary s, Summarise(format, dir, flags.Get("camera")));
  const nlohmann::json camera = CameraJson(s.camera);
  if (flags.GetSwitch("json")) {
    nlohmann::json j = {{"frames", s.frames},
                        {"width", s.camera.width},
                        {"height", s.camera.height},
                        {"camera", camera},
                        {"depth_min_cm", s.has_depth ? nlohmann::json(s.depth_min) : nullptr},
                        {"depth_max_cm", s.has_depth ? nlohmann::json(s.depth_max) : nullptr},
                        {"first_pose", PoseJson(s.first_pose)},
                        {"last_pose", PoseJson(s.last_pose)},
                        {"path_length_cm", s.first_pose ? nlohmann::json(s.path_length) : nullptr}};
    std::printf("%s\n", j.dump().c_str());
    return OkStatus();
  }
  std::printf("dataset: %s (%s)\n", dir.c_str(), data::DatasetFormatName(format));
  std::printf("frames: %lld\n", static_cast<long long>(s.frames));
  std::printf("image: %dx%d\n", s.camera.width, s.camera.height);
  std::string params;
  for (const auto& [key, value] : camera.items()) {
    if (key == "model" || key == "width" || key == "height") continue;
    char buffer[64];
    std::snprintf(buffer, sizeof(buffer), " %s=%.10g", key.c_str(), value.get<double>());
    params += buffer;
  }
  std::printf("camera: %s%s\n", camera["model"].get<std::string>().c_str(), params.c_str());
  if (s.has_depth) {
    std::printf("depth range: %.4f .. %.4f cm (valid pixels)\n", s.depth_min, s.depth_max);
  } else {
    std::printf("depth range: none (no depth)\n");
  }
  PrintPose("first pose", s.first_pose);
  PrintPose("last pose", s.last_pose);
  if (s.first_pose) {
    std::printf("trajectory length: %.4f cm\n", s.path_length);
  } else {
    std::printf("trajectory length: none (no poses)\n");
  }
  return OkStatus();
}

}  // namespace

Command InspectCommand() {
  return {"inspect",
          "summarise a dataset folder: frames, image size, camera, depth range, poses, path length",
          "colon3r inspect DIR [--format c3vd|simcol3d|video] [--json] [--camera FILE]",
          {{"format", "layout of DIR: c3vd, simcol3d or video (default: detected)", false, false, ""},
           {"json", "print one JSON object", true, false, ""},
           {"camera",
            "camera_intrinsics.txt (c3vd, video); takes precedence over one found beside the data",
            false, false, ""}},
          &RunInspect};
}

}  // namespace colon3r::cli
