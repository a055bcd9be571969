#include "colon3r/data/c3vd.hpp"

#include <opencv2/imgproc.hpp>

#include <array>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <set>
#include <utility>

#include "colon3r/core/file_util.hpp"
#include "colon3r/core/logging.hpp"
#include "colon3r/geometry/se3.hpp"
#include "colon3r/data/image_io.hpp"
#include "io_util.hpp"

namespace colon3r::data {
namespace {

namespace fs = std::filesystem;
using internal::IndexedFile;

constexpr double kMmPerCm = 10.0;

// The v1 -> v2 renaming of DATASETS.md §1.1 (DurrLab/C3VDv2 C3VD_data_summary_registered.csv).
constexpr std::array<std::pair<const char*, const char*>, 22> kV1ToV2 = {{
    {"cecum_t1_a", "c0_cecum_t1_v1"},      {"cecum_t1_b", "c0_cecum_t1_v2"},
    {"cecum_t2_a", "c0_cecum_t2_v1"},      {"cecum_t2_b", "c0_cecum_t2_v2"},
    {"cecum_t2_c", "c0_cecum_t2_v3"},      {"cecum_t3_a", "c0_cecum_t3_v1"},
    {"cecum_t4_a", "c0_cecum_t4_v1"},      {"cecum_t4_b", "c0_cecum_t4_v2"},
    {"desc_t4_a", "c0_descending_t4_v1"},  {"sigmoid_t1_a", "c0_sigmoid_t1_v1"},
    {"sigmoid_t2_a", "c0_sigmoid_t2_v1"},  {"sigmoid_t3_a", "c0_sigmoid_t3_v1"},
    {"sigmoid_t3_b", "c0_sigmoid_t3_v2"},  {"trans_t1_a", "c0_transverse_t1_v1"},
    {"trans_t1_b", "c0_transverse_t1_v2"}, {"trans_t2_a", "c0_transverse_t2_v1"},
    {"trans_t2_b", "c0_transverse_t2_v2"}, {"trans_t2_c", "c0_transverse_t2_v3"},
    {"trans_t3_a", "c0_transverse_t3_v1"}, {"trans_t3_b", "c0_transverse_t3_v2"},
    {"trans_t4_a", "c0_transverse_t4_v1"}, {"trans_t4_b", "c0_transverse_t4_v2"},
}};

std::string Padded(int64_t index) {
  char buffer[32];
  std::snprintf(buffer, sizeof(buffer), "%04lld", static_cast<long long>(index));
  return buffer;
}

// Where the files of one sequence live.
struct Layout {
  std::string dir;  // the sequence folder actually holding the data
  bool v2 = false;
  std::vector<IndexedFile> color, depth, normals;
};

Result<Layout> ListLayout(const std::string& dir) {
  Layout layout;
  layout.dir = dir;
  std::error_code ec;
  if (fs::is_directory(fs::path(dir) / "rgb", ec) ||
      fs::is_directory(fs::path(dir) / "depth", ec)) {
    layout.v2 = true;
    auto list = [&](const char* sub, const char* suffix) -> Result<std::vector<IndexedFile>> {
      const fs::path folder = fs::path(dir) / sub;
      if (!fs::is_directory(folder, ec)) return std::vector<IndexedFile>{};
      return internal::ListIndexedFiles(folder.string(), "", suffix);
    };
    ASSIGN_OR_RETURN(layout.color, list("rgb", ".png"));
    ASSIGN_OR_RETURN(layout.depth, list("depth", "_depth.tiff"));
    ASSIGN_OR_RETURN(layout.normals, list("normals", "_normals.tiff"));
  } else {
    ASSIGN_OR_RETURN(layout.color, internal::ListIndexedFiles(dir, "", "_color.png"));
    ASSIGN_OR_RETURN(layout.depth, internal::ListIndexedFiles(dir, "", "_depth.tiff"));
    ASSIGN_OR_RETURN(layout.normals, internal::ListIndexedFiles(dir, "", "_normals.tiff"));
  }
  return layout;
}

// The layout of `dir`, or of its only sub-folder holding one (a nested archive).
Result<Layout> FindLayout(const std::string& dir) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return NotFoundError(dir + ": not a directory");
  ASSIGN_OR_RETURN(Layout layout, ListLayout(dir));
  if (!layout.color.empty() || !layout.depth.empty()) return layout;
  std::vector<Layout> nested;
  for (const auto& entry : fs::directory_iterator(dir, ec)) {
    if (!entry.is_directory()) continue;
    auto inner = ListLayout(entry.path().string());
    if (inner.ok() && (!inner->color.empty() || !inner->depth.empty())) {
      nested.push_back(std::move(inner).value());
    }
  }
  if (nested.size() == 1) return nested[0];
  return NotFoundError(dir +
                       ": no C3VD frames (expected NNNN_color.png / NNNN_depth.tiff, or "
                       "rgb/NNNN.png / depth/NNNN_depth.tiff" +
                       std::string(nested.size() > 1 ? ", found several nested sequences)" : ")"));
}

std::map<int64_t, std::string> ByIndex(const std::vector<IndexedFile>& files) {
  std::map<int64_t, std::string> map;
  for (const auto& f : files) map.emplace(f.index, f.path);
  return map;
}

Result<cv::Mat> ReadDepthTiff(const std::string& path) {
  ASSIGN_OR_RETURN(cv::Mat raw, ReadImage(path));
  if (raw.type() != CV_16UC1) {
    return DataLossError(path + ": expected a 16-bit single-channel depth TIFF, got " +
                         std::to_string(raw.channels()) + " channel(s) of OpenCV depth " +
                         std::to_string(raw.depth()));
  }
  return DecodeC3vdDepth(raw);
}

Result<cv::Mat> ReadNormalsTiff(const std::string& path) {
  ASSIGN_OR_RETURN(cv::Mat raw, ReadImage(path));
  if (raw.type() != CV_16UC3 && raw.type() != CV_16UC4) {
    return DataLossError(path + ": expected a 16-bit 3-channel normals TIFF, got " +
                         std::to_string(raw.channels()) + " channel(s) of OpenCV depth " +
                         std::to_string(raw.depth()));
  }
  cv::Mat normals(raw.rows, raw.cols, CV_32FC3);
  const int ch = raw.channels();
  for (int r = 0; r < raw.rows; ++r) {
    const uint16_t* in = raw.ptr<uint16_t>(r);
    cv::Vec3f* out = normals.ptr<cv::Vec3f>(r);
    for (int c = 0; c < raw.cols; ++c) {
      const uint16_t* px = in + c * ch;  // OpenCV order: B = z, G = y, R = x
      if (px[0] == 0 && px[1] == 0 && px[2] == 0) {
        out[c] = cv::Vec3f(0, 0, 0);
        continue;
      }
      out[c] = cv::Vec3f(2.0f * px[2] / 65535.0f - 1.0f, 2.0f * px[1] / 65535.0f - 1.0f,
                         2.0f * px[0] / 65535.0f - 1.0f);
    }
  }
  return normals;
}

cv::Mat EncodeNormals(const cv::Mat& normals) {
  cv::Mat out(normals.rows, normals.cols, CV_16UC3);
  auto q = [](float n) {
    const double v = std::clamp((static_cast<double>(n) + 1.0) / 2.0, 0.0, 1.0);
    return static_cast<uint16_t>(65535.0 * v);  // truncation, as the renderer
  };
  for (int r = 0; r < normals.rows; ++r) {
    const cv::Vec3f* in = normals.ptr<cv::Vec3f>(r);
    cv::Vec<uint16_t, 3>* o = out.ptr<cv::Vec<uint16_t, 3>>(r);
    for (int c = 0; c < normals.cols; ++c) {
      const cv::Vec3f& n = in[c];
      if (!(std::isfinite(n[0]) && std::isfinite(n[1]) && std::isfinite(n[2])) ||
          n.dot(n) < 1e-12f) {
        o[c] = cv::Vec<uint16_t, 3>(0, 0, 0);
      } else {
        o[c] = cv::Vec<uint16_t, 3>(q(n[2]), q(n[1]), q(n[0]));
      }
    }
  }
  return out;
}

// Absolute, normalised, without a trailing separator (so parent_path() goes one level up).
fs::path CleanDir(const std::string& dir) {
  fs::path p = fs::absolute(dir).lexically_normal();
  if (p.filename().empty() && p.has_parent_path()) p = p.parent_path();
  return p;
}

bool HasCalibrationNearby(const std::string& sequence_dir) {
  fs::path dir = CleanDir(sequence_dir);
  for (int up = 0; up <= 2; ++up) {
    std::error_code ec;
    if (fs::is_regular_file(dir / kC3vdIntrinsicsFile, ec)) return true;
    if (!dir.has_parent_path() || dir.parent_path() == dir) break;
    dir = dir.parent_path();
  }
  return false;
}

cv::Mat ValidOf(const cv::Mat& depth_cm) {
  cv::Mat valid = depth_cm > 0;
  return valid;
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// Depth, poses, mesh, calibration.

cv::Mat EncodeC3vdDepth(const cv::Mat& depth_cm) {
  cv::Mat out(depth_cm.rows, depth_cm.cols, CV_16UC1);
  for (int r = 0; r < depth_cm.rows; ++r) {
    const float* in = depth_cm.ptr<float>(r);
    uint16_t* o = out.ptr<uint16_t>(r);
    for (int c = 0; c < depth_cm.cols; ++c) {
      const double mm = static_cast<double>(in[c]) * kMmPerCm;
      if (!(mm > 0) || !std::isfinite(mm)) {
        o[c] = 0;
        continue;
      }
      o[c] = static_cast<uint16_t>(65535.0 * std::clamp(mm / kC3vdDepthMaxMm, 0.0, 1.0));
    }
  }
  return out;
}

cv::Mat DecodeC3vdDepth(const cv::Mat& depth_u16) {
  cv::Mat out(depth_u16.rows, depth_u16.cols, CV_32FC1);
  for (int r = 0; r < depth_u16.rows; ++r) {
    const uint16_t* in = depth_u16.ptr<uint16_t>(r);
    float* o = out.ptr<float>(r);
    for (int c = 0; c < depth_u16.cols; ++c) {
      const uint16_t v = in[c];
      o[c] = (v == 0 || v == kC3vdDepthSaturated)
                 ? 0.0f
                 : static_cast<float>(v / 65535.0 * kC3vdDepthMaxMm / kMmPerCm);
    }
  }
  return out;
}

Result<std::vector<Pose>> ParseC3vdPoses(const std::string& text, const std::string& source) {
  std::vector<Pose> poses;
  const std::vector<std::string> lines = internal::SplitLines(text);
  for (size_t i = 0; i < lines.size(); ++i) {
    const std::string where = source + " line " + std::to_string(i + 1);
    const std::string_view line = internal::Trim(lines[i]);
    if (line.empty()) return DataLossError(where + ": empty line inside the file");
    // Fields are comma-separated; empty fields ("1,,2") count, so split by hand.
    std::vector<std::string_view> fields;
    size_t start = 0;
    while (true) {
      const size_t comma = line.find(',', start);
      fields.push_back(line.substr(start, comma == std::string_view::npos ? comma : comma - start));
      if (comma == std::string_view::npos) break;
      start = comma + 1;
    }
    if (fields.size() != 16) {
      return DataLossError(where + ": expected 16 comma-separated numbers, got " +
                           std::to_string(fields.size()));
    }
    Eigen::Matrix4d m;
    for (int k = 0; k < 16; ++k) {
      ASSIGN_OR_RETURN(const double v,
                       internal::ParseDouble(fields[k], where + " field " + std::to_string(k + 1)));
      m(k % 4, k / 4) = v;  // column-major
    }
    const Eigen::RowVector4d bottom = m.row(3);
    if ((bottom - Eigen::RowVector4d(0, 0, 0, 1)).cwiseAbs().maxCoeff() > 1e-4) {
      return DataLossError(
          where + ": fields 4, 8, 12, 16 are (" + internal::FormatDouble(bottom[0]) + ", " +
          internal::FormatDouble(bottom[1]) + ", " + internal::FormatDouble(bottom[2]) + ", " +
          internal::FormatDouble(bottom[3]) +
          "), expected (0, 0, 0, 1) of a column-major camera-to-world matrix");
    }
    const Eigen::Matrix3d r_c2w = m.topLeftCorner<3, 3>();
    const Eigen::Vector3d t_c2w_cm = m.topRightCorner<3, 1>() / kMmPerCm;
    Pose pose;
    pose.leftCols<3>() = r_c2w.transpose();
    pose.col(3) = -r_c2w.transpose() * t_c2w_cm;
    poses.push_back(pose);
  }
  return poses;
}

std::string FormatC3vdPoses(const std::vector<Pose>& world_to_camera_cm) {
  std::string out;
  for (const Pose& pose : world_to_camera_cm) {
    const Eigen::Matrix3d r = pose.leftCols<3>();
    Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
    m.topLeftCorner<3, 3>() = r.transpose();
    m.topRightCorner<3, 1>() = -r.transpose() * pose.col(3) * kMmPerCm;
    for (int k = 0; k < 16; ++k) {
      if (k > 0) out += ',';
      out += internal::FormatDouble(m(k % 4, k / 4), 10);
    }
    out += '\n';
  }
  return out;
}

Result<Mesh> ParseObjMesh(const std::string& text, const std::string& source) {
  Mesh mesh;
  const std::vector<std::string> lines = internal::SplitLines(text);
  for (size_t i = 0; i < lines.size(); ++i) {
    const std::string where = source + " line " + std::to_string(i + 1);
    const auto fields = internal::SplitFields(lines[i], " \t");
    if (fields.empty() || fields[0][0] == '#') continue;
    if (fields[0] == "v") {
      if (fields.size() < 4) {
        return DataLossError(where + ": expected 'v x y z', got " +
                             std::to_string(fields.size() - 1) + " numbers");
      }
      Eigen::Vector3f v;
      for (int k = 0; k < 3; ++k) {
        ASSIGN_OR_RETURN(const double x, internal::ParseDouble(fields[k + 1], where));
        v[k] = static_cast<float>(x / kMmPerCm);
      }
      mesh.vertices.push_back(v);
    } else if (fields[0] == "f") {
      if (fields.size() < 4) {
        return DataLossError(where + ": expected a face of at least 3 vertices, got " +
                             std::to_string(fields.size() - 1));
      }
      std::vector<int> corners;
      const int64_t nv = static_cast<int64_t>(mesh.vertices.size());
      for (size_t k = 1; k < fields.size(); ++k) {
        const std::string_view corner = fields[k].substr(0, fields[k].find('/'));
        ASSIGN_OR_RETURN(int64_t index, internal::ParseInt(corner, where));
        if (index < 0) index = nv + index + 1;
        if (index < 1 || index > nv) {
          return DataLossError(where + ": vertex index " + std::string(corner) + " outside [1, " +
                               std::to_string(nv) + "]");
        }
        corners.push_back(static_cast<int>(index - 1));
      }
      for (size_t k = 1; k + 1 < corners.size(); ++k) {
        mesh.faces.emplace_back(corners[0], corners[k], corners[k + 1]);
      }
    }
  }
  return mesh;
}

std::string FormatC3vdMesh(const Mesh& mesh_cm) {
  std::string out;
  out.reserve(mesh_cm.vertices.size() * 40 + mesh_cm.faces.size() * 30);
  for (const auto& v : mesh_cm.vertices) {
    out += "v " + internal::FormatDouble(v.x() * kMmPerCm, 9) + " " +
           internal::FormatDouble(v.y() * kMmPerCm, 9) + " " +
           internal::FormatDouble(v.z() * kMmPerCm, 9) + "\n";
  }
  out += "vt 0.0 0.0\nvt 1.0 1.0\n";
  for (const auto& f : mesh_cm.faces) {
    out += "f " + std::to_string(f.x() + 1) + "/1 " + std::to_string(f.y() + 1) + "/1 " +
           std::to_string(f.z() + 1) + "/1\n";
  }
  return out;
}

Result<geometry::ScaramuzzaParams> ParseC3vdIntrinsics(const std::string& text,
                                                       const std::string& source) {
  std::map<std::string, double> values;
  const std::vector<std::string> lines = internal::SplitLines(text);
  for (size_t i = 0; i < lines.size(); ++i) {
    const std::string where = source + " line " + std::to_string(i + 1);
    std::string_view line = lines[i];
    if (line.size() >= 3 && static_cast<unsigned char>(line[0]) == 0xEF) line.remove_prefix(3);
    const size_t comment = line.find_first_of(";#");
    line = internal::Trim(line.substr(0, comment));
    if (line.empty()) continue;
    if (line.front() == '[') {
      if (line.back() != ']') {
        return DataLossError(where + ": expected a section header '[name]', got '" +
                             std::string(line) + "'");
      }
      continue;
    }
    const size_t eq = line.find('=');
    if (eq == std::string_view::npos) {
      return DataLossError(where + ": expected 'key = value', got '" + std::string(line) + "'");
    }
    const std::string key =
        internal::AsciiLower(std::string(internal::Trim(line.substr(0, eq))));
    ASSIGN_OR_RETURN(const double value,
                     internal::ParseDouble(line.substr(eq + 1), where + " key '" + key + "'"));
    values[key] = value;
  }
  geometry::ScaramuzzaParams p;
  const std::pair<const char*, double*> doubles[] = {
      {"cx", &p.cx}, {"cy", &p.cy}, {"a0", &p.a0}, {"a1", &p.a1}, {"a2", &p.a2},
      {"a3", &p.a3}, {"a4", &p.a4}, {"c", &p.c},   {"d", &p.d},   {"e", &p.e}};
  for (const char* key : {"width", "height"}) {
    auto it = values.find(key);
    if (it == values.end()) return DataLossError(source + ": missing key '" + key + "'");
    if (it->second != std::floor(it->second) || it->second < 1 ||
        it->second > static_cast<double>(kMaxImageSide)) {
      return DataLossError(source + ": key '" + key + "' = " + internal::FormatDouble(it->second) +
                           ", expected an integer in [1, " + std::to_string(kMaxImageSide) + "]");
    }
  }
  p.width = static_cast<int64_t>(values["width"]);
  p.height = static_cast<int64_t>(values["height"]);
  for (const auto& [key, field] : doubles) {
    auto it = values.find(key);
    if (it == values.end()) return DataLossError(source + ": missing key '" + key + "'");
    if (!std::isfinite(it->second)) {
      return DataLossError(source + ": key '" + key + "' = " + internal::FormatDouble(it->second) +
                           ", expected a finite number");
    }
    *field = it->second;
  }
  if (Status s = p.Validate(); !s.ok()) return DataLossError(source + ": " + s.message());
  return p;
}

Result<geometry::ScaramuzzaParams> ReadC3vdIntrinsics(const std::string& path) {
  ASSIGN_OR_RETURN(const std::string text, ReadFileToString(path));
  return ParseC3vdIntrinsics(text, path);
}

std::string FormatC3vdIntrinsics(const geometry::ScaramuzzaParams& p) {
  std::string out = "; omnidirectional camera intrinsics\n";
  out += "width = " + std::to_string(p.width) + "\n";
  out += "height = " + std::to_string(p.height) + "\n";
  const std::pair<const char*, double> fields[] = {
      {"cx", p.cx}, {"cy", p.cy}, {"a0", p.a0}, {"a1", p.a1}, {"a2", p.a2},
      {"a3", p.a3}, {"a4", p.a4}, {"c", p.c},   {"d", p.d},   {"e", p.e}};
  for (const auto& [key, value] : fields) {
    out += std::string(key) + " = " + internal::FormatDouble(value, 17) + "\n";
  }
  return out;
}

CameraSpec C3vdCameraSpec(const geometry::ScaramuzzaParams& p) {
  CameraSpec spec;
  spec.width = static_cast<int>(p.width);
  spec.height = static_cast<int>(p.height);
  spec.scaramuzza = p;
  if (p.a2 == 0 && p.a3 == 0 && p.a4 == 0 && p.d == 0 && p.e == 0) {
    spec.model = CameraSpec::Model::kPinhole;
    spec.fx = p.c * p.a0;
    spec.fy = p.a0;
    spec.cx = p.cx;
    spec.cy = p.cy;
  } else {
    spec.model = CameraSpec::Model::kScaramuzza;
  }
  return spec;
}

geometry::ScaramuzzaParams C3vdCalibrationOf(const CameraSpec& camera) {
  if (camera.model == CameraSpec::Model::kScaramuzza) {
    geometry::ScaramuzzaParams p = camera.scaramuzza;
    p.width = camera.width;
    p.height = camera.height;
    return p;
  }
  geometry::ScaramuzzaParams p;
  p.width = camera.width;
  p.height = camera.height;
  p.cx = camera.cx;
  p.cy = camera.cy;
  p.a0 = camera.fy;
  p.a1 = p.a2 = p.a3 = p.a4 = 0;
  p.c = camera.fy != 0 ? camera.fx / camera.fy : 1.0;
  p.d = p.e = 0;
  return p;
}

Result<geometry::ScaramuzzaParams> FindC3vdCalibration(const std::string& sequence_dir,
                                                       const std::string& explicit_file) {
  if (!explicit_file.empty()) return ReadC3vdIntrinsics(explicit_file);
  fs::path dir = CleanDir(sequence_dir);
  for (int up = 0; up <= 2; ++up) {
    const fs::path candidate = dir / kC3vdIntrinsicsFile;
    std::error_code ec;
    if (fs::is_regular_file(candidate, ec)) return ReadC3vdIntrinsics(candidate.string());
    if (!dir.has_parent_path() || dir.parent_path() == dir) break;
    dir = dir.parent_path();
  }
  GetLogger("data")->info(
      "{}: no {} in the folder or up to two above it; using the C3VD v1 (Olympus CF-HQ190L) "
      "calibration",
      sequence_dir, kC3vdIntrinsicsFile);
  return geometry::ScaramuzzaParams::C3vdV1();
}

std::optional<std::string> C3vdV2NameOf(const std::string& v1_name) {
  for (const auto& [v1, v2] : kV1ToV2) {
    if (v1_name == v1) return std::string(v2);
  }
  return std::nullopt;
}

std::optional<std::string> C3vdV1NameOf(const std::string& v2_name) {
  for (const auto& [v1, v2] : kV1ToV2) {
    if (v2_name == v2) return std::string(v1);
  }
  return std::nullopt;
}

// ---------------------------------------------------------------------------------------------
// Sequences.

Result<int64_t> CountC3vdFrames(const std::string& dir) {
  ASSIGN_OR_RETURN(const Layout layout, FindLayout(dir));
  return static_cast<int64_t>(layout.color.empty() ? layout.depth.size() : layout.color.size());
}

Result<Sequence> ReadC3vd(const std::string& dir, const C3vdReadOptions& options) {
  ASSIGN_OR_RETURN(const Layout layout, FindLayout(dir));
  const bool by_color = !layout.color.empty();
  const std::vector<IndexedFile>& frames = by_color ? layout.color : layout.depth;
  ASSIGN_OR_RETURN(const auto range,
                   internal::ResolveRange(options.range.start, options.range.count,
                                          static_cast<int64_t>(frames.size()), layout.dir));
  const auto depth_by_index = ByIndex(layout.depth);
  const auto normals_by_index = ByIndex(layout.normals);
  const bool load_depth = options.load_depth && !layout.depth.empty();
  const bool load_normals = options.load_normals && !layout.normals.empty();

  Sequence seq;
  seq.name = CleanDir(layout.dir).filename().string();
  auto expected_name = [&](const char* kind, int64_t index) {
    const std::string p = Padded(index);
    if (layout.v2) return std::string(kind) + "/" + p + "_" + kind + ".tiff";
    return p + "_" + kind + ".tiff";
  };
  int width = 0, height = 0;
  auto check_size = [&](const cv::Mat& m, const std::string& path) -> Status {
    if (width == 0) {
      width = m.cols;
      height = m.rows;
    } else if (m.cols != width || m.rows != height) {
      return DataLossError(path + ": image is " + std::to_string(m.cols) + "x" +
                           std::to_string(m.rows) + ", expected " + std::to_string(width) + "x" +
                           std::to_string(height) + " like the first frame");
    }
    return OkStatus();
  };
  std::vector<int64_t> indices;
  for (int64_t k = range.first; k < range.first + range.second; ++k) {
    const IndexedFile& frame = frames[static_cast<size_t>(k)];
    indices.push_back(frame.index);
    if (by_color && (options.load_rgb || (width == 0 && !load_depth))) {
      ASSIGN_OR_RETURN(const cv::Mat raw, ReadImage(frame.path));
      ASSIGN_OR_RETURN(cv::Mat rgb, internal::ToRgb8(raw, frame.path));
      RETURN_IF_ERROR(check_size(rgb, frame.path));
      if (options.load_rgb) seq.rgb.push_back(rgb);
    }
    if (load_depth) {
      auto it = depth_by_index.find(frame.index);
      if (it == depth_by_index.end()) {
        return DataLossError(layout.dir + ": frame " + std::to_string(frame.index) +
                             " has no depth file (expected " + expected_name("depth", frame.index) +
                             ")");
      }
      ASSIGN_OR_RETURN(cv::Mat depth, ReadDepthTiff(it->second));
      RETURN_IF_ERROR(check_size(depth, it->second));
      seq.valid.push_back(ValidOf(depth));
      seq.depth_cm.push_back(std::move(depth));
    }
    if (load_normals) {
      auto it = normals_by_index.find(frame.index);
      if (it == normals_by_index.end()) {
        return DataLossError(layout.dir + ": frame " + std::to_string(frame.index) +
                             " has no normals file (expected " +
                             expected_name("normals", frame.index) + ")");
      }
      ASSIGN_OR_RETURN(cv::Mat normals, ReadNormalsTiff(it->second));
      RETURN_IF_ERROR(check_size(normals, it->second));
      seq.normals.push_back(std::move(normals));
    }
  }

  const fs::path pose_path = fs::path(layout.dir) / "pose.txt";
  std::error_code ec;
  if (fs::is_regular_file(pose_path, ec)) {
    ASSIGN_OR_RETURN(const std::string text, ReadFileToString(pose_path.string()));
    ASSIGN_OR_RETURN(const std::vector<Pose> poses, ParseC3vdPoses(text, pose_path.string()));
    for (const int64_t index : indices) {
      if (index >= static_cast<int64_t>(poses.size())) {
        return DataLossError(pose_path.string() + ": has " + std::to_string(poses.size()) +
                             " lines, frame " + std::to_string(index) + " needs line " +
                             std::to_string(index + 1) + " (truncated?)");
      }
      seq.world_to_camera.push_back(poses[static_cast<size_t>(index)]);
    }
  }
  const fs::path mesh_path = fs::path(layout.dir) / "coverage_mesh.obj";
  if (options.load_mesh && fs::is_regular_file(mesh_path, ec)) {
    ASSIGN_OR_RETURN(const std::string text, ReadFileToString(mesh_path.string()));
    ASSIGN_OR_RETURN(Mesh mesh, ParseObjMesh(text, mesh_path.string()));
    seq.mesh = std::move(mesh);
  }

  if (!options.default_to_v1_calibration && options.calibration_file.empty() &&
      !HasCalibrationNearby(layout.dir)) {
    seq.camera.model = CameraSpec::Model::kPinhole;
    seq.camera.width = width;
    seq.camera.height = height;
    return seq;
  }
  ASSIGN_OR_RETURN(geometry::ScaramuzzaParams calibration,
                   FindC3vdCalibration(layout.dir, options.calibration_file));
  calibration.stretch = options.stretch;
  if (width > 0 && (calibration.width != width || calibration.height != height)) {
    return FailedPreconditionError(
        layout.dir + ": frames are " + std::to_string(width) + "x" + std::to_string(height) +
        " but the calibration is for " + std::to_string(calibration.width) + "x" +
        std::to_string(calibration.height) + " (pass a matching camera_intrinsics.txt)");
  }
  seq.camera = C3vdCameraSpec(calibration);
  return seq;
}

Status WriteC3vd(const Sequence& seq, const std::string& dir, const C3vdWriteOptions& options) {
  RETURN_IF_ERROR(internal::ValidateSequence(seq));
  if (seq.camera.width != seq.rgb[0].cols || seq.camera.height != seq.rgb[0].rows) {
    return InvalidArgumentError(
        "sequence '" + seq.name + "': camera is " + std::to_string(seq.camera.width) + "x" +
        std::to_string(seq.camera.height) + ", frames are " + std::to_string(seq.rgb[0].cols) +
        "x" + std::to_string(seq.rgb[0].rows));
  }
  const geometry::ScaramuzzaParams calibration = C3vdCalibrationOf(seq.camera);
  if (options.write_calibration) {
    if (Status s = calibration.Validate(); !s.ok()) {
      return InvalidArgumentError("sequence '" + seq.name +
                                  "': camera cannot be stored: " + s.message());
    }
  }
  RETURN_IF_ERROR(internal::MakeDirectories(dir));
  const fs::path root(dir);
  if (options.v2_layout) {
    if (options.write_rgb) RETURN_IF_ERROR(internal::MakeDirectories((root / "rgb").string()));
    if (seq.has_depth()) RETURN_IF_ERROR(internal::MakeDirectories((root / "depth").string()));
    if (options.write_normals && !seq.normals.empty()) {
      RETURN_IF_ERROR(internal::MakeDirectories((root / "normals").string()));
    }
  }
  for (size_t i = 0; i < seq.size(); ++i) {
    const int64_t index = static_cast<int64_t>(i);
    const std::string p = Padded(index);
    if (options.write_rgb) {
      const std::string name = options.v2_layout              ? "rgb/" + p + ".png"
                               : options.unpadded_color_names ? std::to_string(index) + "_color.png"
                                                              : p + "_color.png";
      RETURN_IF_ERROR(
          WriteImage((root / name).string(), internal::RgbToBgr(seq.rgb[i])));
    }
    if (seq.has_depth()) {
      const std::string name = (options.v2_layout ? "depth/" : "") + p + "_depth.tiff";
      RETURN_IF_ERROR(WriteImage(
          (root / name).string(), EncodeC3vdDepth(internal::MaskedDepth(seq, i))));
    }
    if (options.write_normals && !seq.normals.empty()) {
      const std::string name = (options.v2_layout ? "normals/" : "") + p + "_normals.tiff";
      RETURN_IF_ERROR(
          WriteImage((root / name).string(), EncodeNormals(seq.normals[i])));
    }
  }
  if (seq.has_poses()) {
    RETURN_IF_ERROR(
        WriteFileAtomically((root / "pose.txt").string(), FormatC3vdPoses(seq.world_to_camera)));
  }
  if (options.write_mesh && seq.mesh.has_value()) {
    RETURN_IF_ERROR(
        WriteFileAtomically((root / "coverage_mesh.obj").string(), FormatC3vdMesh(*seq.mesh)));
  }
  if (options.write_calibration) {
    RETURN_IF_ERROR(WriteFileAtomically((root / kC3vdIntrinsicsFile).string(),
                                        FormatC3vdIntrinsics(calibration)));
  }
  return OkStatus();
}

}  // namespace colon3r::data
