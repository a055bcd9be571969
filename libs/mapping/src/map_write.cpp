// WriteMap: the files of a map directory (map_io.hpp), each written atomically.
#include <ATen/ATen.h>
#include <Eigen/Geometry>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#if COLON3R_HAVE_TINYGLTF
#include <tiny_gltf.h>
#endif

#include "colon3r/core/file_util.hpp"
#include "colon3r/core/logging.hpp"
#include "colon3r/data/image_io.hpp"
#include "colon3r/mapping/map_io.hpp"
#include "colon3r/mapping/point_cloud_render.hpp"

namespace colon3r::mapping {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

constexpr int kRenderWidth = 960, kRenderHeight = 720;

void AppendBytes(const void* data, size_t size, std::string* out) {
  out->append(static_cast<const char*>(data), size);
}

// Binary little-endian PLY of a triangle mesh: vertex x y z float, red green blue uchar; face
// vertex_indices as a uchar-counted int list.
Status WriteMeshPly(const GlobalMap::Mesh& mesh, const std::string& path) {
  const at::Tensor v = mesh.vertices.to(at::kFloat).contiguous();
  const at::Tensor c = mesh.colors.to(at::kByte).contiguous();
  const at::Tensor f = mesh.faces.to(at::kInt).contiguous();
  std::string bytes =
      "ply\nformat binary_little_endian 1.0\ncomment Colon3R map surface (TSDF, "
      "marching cubes; map frame, OpenCV axes)\nelement vertex " +
      std::to_string(v.size(0)) +
      "\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\n"
      "property uchar green\nproperty uchar blue\nelement face " +
      std::to_string(f.size(0)) + "\nproperty list uchar int vertex_indices\nend_header\n";
  const float* vp = v.data_ptr<float>();
  const uint8_t* cp = c.data_ptr<uint8_t>();
  for (int64_t i = 0; i < v.size(0); ++i) {
    AppendBytes(vp + 3 * i, 3 * sizeof(float), &bytes);
    AppendBytes(cp + 3 * i, 3, &bytes);
  }
  const int32_t* fp = f.data_ptr<int32_t>();
  for (int64_t i = 0; i < f.size(0); ++i) {
    bytes.push_back(3);
    AppendBytes(fp + 3 * i, 3 * sizeof(int32_t), &bytes);
  }
  return WriteFileAtomically(path, bytes);
}

std::string TrajectoryText(const std::vector<FramePose>& poses) {
  std::string text =
      "# Colon3R map trajectory, TUM format: timestamp tx ty tz qx qy qz qw\n"
      "# camera-to-map: (tx ty tz) is the camera centre in the map, q its rotation (Hamilton, "
      "qw last)\n"
      "# map frame: the first window's first camera, OpenCV axes (x right, y down, z forward)\n"
      "# units: timestamp in seconds (the frame index when the source has no timestamps); "
      "positions in map units (cm at the first window's predicted scale)\n";
  char line[256];
  for (const FramePose& p : poses) {
    const Eigen::Quaterniond q(p.map_from_camera.R);
    std::snprintf(line, sizeof(line), "%.6f %.9g %.9g %.9g %.9g %.9g %.9g %.9g\n", p.timestamp,
                  p.map_from_camera.t.x(), p.map_from_camera.t.y(), p.map_from_camera.t.z(), q.x(),
                  q.y(), q.z(), q.w());
    text += line;
  }
  return text;
}

json Vec(const Eigen::Vector3d& v) { return json::array({v.x(), v.y(), v.z()}); }

json Sim3Json(const geometry::Sim3& sim) {
  json r = json::array();
  for (int i = 0; i < 3; ++i) r.push_back(json::array({sim.R(i, 0), sim.R(i, 1), sim.R(i, 2)}));
  return {{"scale", sim.s}, {"rotation", r}, {"translation", Vec(sim.t)}};
}

json OptionsJson(const MapOptions& o) {
  return {{"window_frames", o.window_frames},
          {"stride", o.EffectiveStride()},
          {"confidence_quantile", o.confidence_quantile},
          {"voxel_cm", o.voxel_cm},
          {"max_points", o.max_points},
          {"ransac_iterations", o.ransac_iterations},
          {"inlier_fraction", o.inlier_fraction},
          {"min_correspondences", o.min_correspondences},
          {"max_correspondences", o.max_correspondences},
          {"surface", o.surface},
          {"tsdf_voxel_cm", o.tsdf_voxel_cm},
          {"tsdf_truncation_cm", o.tsdf_truncation_cm},
          {"seed", o.seed}};
}

json MapJson(const GlobalMap& map, const std::optional<GlobalMap::Mesh>& surface,
             const std::vector<std::string>& files) {
  const MapSummary s = map.Summary();
  json links = json::array();
  for (const ChainLink& l : map.links()) {
    links.push_back({{"window", l.window},
                     {"new_fragment", l.new_fragment},
                     {"correspondences", l.correspondences},
                     {"inliers", l.inliers},
                     {"residual_cm", l.residual_cm},
                     {"map_from_window", Sim3Json(l.map_from_window)}});
  }
  json out = {{"summary",
               {{"frames", s.frames},
                {"windows", s.windows},
                {"points", s.points},
                {"fragments", s.fragments},
                {"extent_min", Vec(s.extent_min)},
                {"extent_max", Vec(s.extent_max)},
                {"drift_cm", s.drift_cm},
                {"teacher_version", s.teacher_version},
                {"voxel_cm", s.voxel_cm}}},
              {"conventions",
               "map frame = the first window's first camera, OpenCV axes (x right, y down, z "
               "forward), cm at its predicted scale; poses camera-to-map"},
              {"options", OptionsJson(map.options())},
              {"links", links},
              {"files", files}};
  if (surface) {
    out["surface"] = {{"vertices", surface->vertices.size(0)}, {"faces", surface->faces.size(0)}};
  }
  return out;
}

Status WritePreview(const FusedCloud& cloud, const std::vector<FramePose>& poses,
                    const std::string& path) {
  at::Tensor centres = at::empty({static_cast<int64_t>(poses.size()), 3}, at::kDouble);
  for (size_t i = 0; i < poses.size(); ++i) {
    for (int k = 0; k < 3; ++k) {
      centres[static_cast<int64_t>(i)][k] = poses[i].map_from_camera.t[k];
    }
  }
  const cv::Mat image =
      RenderPointCloud(cloud.points, cloud.colors, kRenderWidth, kRenderHeight, centres);
  return data::WriteImage(path, image);
}

}  // namespace

#if COLON3R_HAVE_TINYGLTF
namespace {

// Appends `bytes` to the single buffer (4-byte aligned) as a new buffer view; returns its index.
int AddView(tinygltf::Model* model, const void* bytes, size_t size, int target) {
  std::vector<unsigned char>& data = model->buffers[0].data;
  data.resize((data.size() + 3) & ~size_t{3}, 0);
  tinygltf::BufferView view;
  view.buffer = 0;
  view.byteOffset = data.size();
  view.byteLength = size;
  view.target = target;
  const auto* p = static_cast<const unsigned char*>(bytes);
  data.insert(data.end(), p, p + size);
  model->bufferViews.push_back(view);
  return static_cast<int>(model->bufferViews.size()) - 1;
}

int AddAccessor(tinygltf::Model* model, int view, int component, int type, size_t count,
                std::vector<double> min = {}, std::vector<double> max = {}) {
  tinygltf::Accessor a;
  a.bufferView = view;
  a.byteOffset = 0;
  a.componentType = component;
  a.type = type;
  a.count = count;
  a.minValues = std::move(min);
  a.maxValues = std::move(max);
  model->accessors.push_back(a);
  return static_cast<int>(model->accessors.size()) - 1;
}

// POSITION (with the bounds glTF requires) and float COLOR_0 in [0, 1] of `points` [N,3] and
// `colors` [N,3] uint8.
std::map<std::string, int> AddVertices(tinygltf::Model* model, const at::Tensor& points,
                                       const at::Tensor& colors) {
  const at::Tensor p = points.to(at::kFloat).contiguous();
  const at::Tensor c = (colors.to(at::kFloat) / 255.0).contiguous();
  const size_t n = static_cast<size_t>(p.size(0));
  std::vector<double> lo(3, 0.0), hi(3, 0.0);
  if (n > 0) {
    const at::Tensor mn = std::get<0>(p.min(0)).to(at::kDouble),
                     mx = std::get<0>(p.max(0)).to(at::kDouble);
    for (int k = 0; k < 3; ++k) lo[k] = mn[k].item<double>(), hi[k] = mx[k].item<double>();
  }
  const int pv = AddView(model, p.data_ptr<float>(), n * 12, TINYGLTF_TARGET_ARRAY_BUFFER);
  const int colors_view = AddView(model, c.data_ptr<float>(), n * 12, TINYGLTF_TARGET_ARRAY_BUFFER);
  return {{"POSITION",
           AddAccessor(model, pv, TINYGLTF_COMPONENT_TYPE_FLOAT, TINYGLTF_TYPE_VEC3, n, lo, hi)},
          {"COLOR_0",
           AddAccessor(model, colors_view, TINYGLTF_COMPONENT_TYPE_FLOAT, TINYGLTF_TYPE_VEC3, n)}};
}

void AddMesh(tinygltf::Model* model, const std::string& name, tinygltf::Primitive primitive) {
  tinygltf::Mesh mesh;
  mesh.name = name;
  mesh.primitives.push_back(std::move(primitive));
  model->meshes.push_back(mesh);
  tinygltf::Node node;
  node.name = name;
  node.mesh = static_cast<int>(model->meshes.size()) - 1;
  // OpenCV axes (y down, z forward) -> glTF's (y up, z backward): 180 degrees about x.
  node.rotation = {1.0, 0.0, 0.0, 0.0};
  model->nodes.push_back(node);
  model->scenes[0].nodes.push_back(static_cast<int>(model->nodes.size()) - 1);
}

Status WriteGlb(const FusedCloud& cloud, const std::optional<GlobalMap::Mesh>& surface,
                const std::string& path) {
  tinygltf::Model model;
  model.asset.version = "2.0";
  model.asset.generator = "Colon3R";
  model.buffers.emplace_back();
  model.scenes.emplace_back();
  model.defaultScene = 0;
  if (cloud.points.size(0) > 0) {  // glTF accessors hold at least one element
    tinygltf::Primitive points;
    points.mode = TINYGLTF_MODE_POINTS;
    points.attributes = AddVertices(&model, cloud.points, cloud.colors);
    AddMesh(&model, "points", std::move(points));
  }
  if (surface && surface->faces.size(0) > 0) {
    tinygltf::Primitive triangles;
    triangles.mode = TINYGLTF_MODE_TRIANGLES;
    triangles.attributes = AddVertices(&model, surface->vertices, surface->colors);
    const at::Tensor f = surface->faces.to(at::kInt).contiguous();  // indices < 2^31: as uint32
    const size_t n = static_cast<size_t>(f.numel());
    const int view =
        AddView(&model, f.data_ptr<int32_t>(), n * 4, TINYGLTF_TARGET_ELEMENT_ARRAY_BUFFER);
    triangles.indices =
        AddAccessor(&model, view, TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT, TINYGLTF_TYPE_SCALAR, n);
    AddMesh(&model, "surface", std::move(triangles));
  }
  std::ostringstream out;
  tinygltf::TinyGLTF writer;
  if (!writer.WriteGltfSceneToStream(&model, out, /*prettyPrint=*/false, /*writeBinary=*/true)) {
    return InternalError(path + ": tinygltf could not serialise the map");
  }
  return WriteFileAtomically(path, out.str());
}

}  // namespace
#endif  // COLON3R_HAVE_TINYGLTF

Status WriteMap(const GlobalMap& map, const std::string& dir) {
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) return IoError("WriteMap: cannot create folder '" + dir + "': " + ec.message());
  const fs::path root(dir);
  const FusedCloud cloud = map.Cloud();
  const std::vector<FramePose> poses = map.Trajectory();
  const std::optional<GlobalMap::Mesh> surface = map.Surface();
  std::vector<std::string> files = {"map.ply", "trajectory.txt", "map.png"};
  RETURN_IF_ERROR(WritePly(cloud.points, cloud.colors, (root / "map.ply").string(),
                           cloud.confidence,
                           "Colon3R map: fused points (map frame = the first window's first "
                           "camera, OpenCV axes, cm at its scale); confidence = summed weight")
                      .status());
  RETURN_IF_ERROR(WriteFileAtomically((root / "trajectory.txt").string(), TrajectoryText(poses)));
  RETURN_IF_ERROR(WritePreview(cloud, poses, (root / "map.png").string()));
  if (surface) {
    RETURN_IF_ERROR(WriteMeshPly(*surface, (root / "surface.ply").string()));
    files.push_back("surface.ply");
  }
#if COLON3R_HAVE_TINYGLTF
  RETURN_IF_ERROR(WriteGlb(cloud, surface, (root / "map.glb").string()));
  files.push_back("map.glb");
#else
  GetLogger("mapping")->warn("map {}: no map.glb (this build has no tinygltf)", dir);
#endif
  files.push_back("map.json");
  return WriteFileAtomically((root / "map.json").string(),
                             MapJson(map, surface, files).dump(1) + "\n");
}

}  // namespace colon3r::mapping
