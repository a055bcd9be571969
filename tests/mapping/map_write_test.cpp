// WriteMap's files read back by independent readers: Open3D's Python bindings (python3-open3d)
// for the PLY files, Python's struct + json on the GLB chunk layout (glTF 2.0 §4.4) for map.glb,
// plain parsing for trajectory.txt and map.json.
#include "colon3r/mapping/map_io.hpp"

#include <gtest/gtest.h>

#include <ATen/ATen.h>
#include <Eigen/Geometry>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>

#include "colon3r/core/check.hpp"
#include "colon3r/core/file_util.hpp"
#include "colon3r/testing/command.hpp"
#include "colon3r/testing/paths.hpp"
#include "synthetic_scene.hpp"

namespace colon3r::mapping {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

// Prints one JSON object describing the files of the map directory argv[1].
constexpr const char* kReader = R"PY(
import json, os, struct, sys
import numpy as np
import open3d as o3d
o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
d = sys.argv[1]
out = {}
pc = o3d.io.read_point_cloud(os.path.join(d, "map.ply"))
p = np.asarray(pc.points)
out["ply"] = {"n": len(p), "min": p.min(0).tolist(), "max": p.max(0).tolist(),
              "colors": len(pc.colors)}
if os.path.exists(os.path.join(d, "surface.ply")):
    m = o3d.io.read_triangle_mesh(os.path.join(d, "surface.ply"))
    out["surface"] = {"vertices": len(m.vertices), "triangles": len(m.triangles)}
glb = os.path.join(d, "map.glb")
if os.path.exists(glb):
    b = open(glb, "rb").read()
    magic, version, length = struct.unpack_from("<4sII", b, 0)
    jlen, jtype = struct.unpack_from("<II", b, 12)
    doc = json.loads(b[20:20 + jlen])
    blen, btype = struct.unpack_from("<II", b, 20 + jlen)
    prims = []
    for mesh in doc["meshes"]:
        for pr in mesh["primitives"]:
            pos = doc["accessors"][pr["attributes"]["POSITION"]]
            col = doc["accessors"][pr["attributes"]["COLOR_0"]]
            view = doc["bufferViews"][pos["bufferView"]]
            prims.append({"mode": pr.get("mode", 4), "count": pos["count"], "min": pos["min"],
                          "max": pos["max"], "color_count": col["count"],
                          "color_type": col["componentType"], "view_end":
                          view.get("byteOffset", 0) + view["byteLength"]})
    out["glb"] = {"magic": magic.decode(), "version": version, "length_ok": length == len(b),
                  "json_type": jtype, "bin_type": btype, "bin_length": blen, "primitives": prims}
    model = o3d.io.read_triangle_mesh(glb)
    out["glb_open3d_vertices"] = len(model.vertices)
print(json.dumps(out))
)PY";

std::string Open3dPython() {
  for (const char* python : {"/usr/bin/python3", "python3"}) {
    if (colon3r::testing::RunCommand(std::string(python) + " -c 'import open3d'").exit_code == 0) {
      return python;
    }
  }
  return "";
}

GlobalMap MakeMap(bool surface) {
  const testing::SyntheticScene scene;
  MapOptions o;
  o.window_frames = 6;
  o.stride = 3;
  o.min_correspondences = 32;
  o.voxel_cm = 0.05;
  o.surface = surface;
  o.tsdf_voxel_cm = 0.1;
  o.tsdf_truncation_cm = 0.4;
  GlobalMap map(o);
  const geometry::Sim3 frames[3] = {testing::MakeSim3(1.0, 0.0, {0, 1, 0}, {0, 0, 0}),
                                    testing::MakeSim3(0.7, 0.5, {1, 0, 0}, {1, 2, 0}),
                                    testing::MakeSim3(1.4, -0.4, {0, 0, 1}, {0, -2, 3})};
  for (int k = 0; k < 3; ++k) {
    auto link = map.AddWindow(testing::MakeWindow(scene, 3 * k, 6, frames[k]));
    COLON3R_CHECK(link.ok()) << link.status();
  }
  return map;
}

json ReadJson(const std::string& path) {
  std::ifstream in(path);
  return json::parse(in);
}

TEST(WriteMap, WritesEveryFileAndTheSummary) {
  const GlobalMap map = MakeMap(/*surface=*/true);
  colon3r::testing::TempDir dir;
  const std::string out = dir.File("map");
  ASSERT_TRUE(WriteMap(map, out).ok());
  const MapSummary s = map.Summary();
  for (const char* name : {"map.ply", "trajectory.txt", "map.png", "map.json"}) {
    EXPECT_TRUE(fs::is_regular_file(fs::path(out) / name)) << name;
  }
  EXPECT_EQ(fs::is_regular_file(fs::path(out) / "map.glb"), COLON3R_HAVE_TINYGLTF != 0);
  EXPECT_EQ(fs::is_regular_file(fs::path(out) / "surface.ply"), GlobalMap::SurfaceSupported());
  auto png = ReadFileToString((fs::path(out) / "map.png").string());
  ASSERT_TRUE(png.ok());
  EXPECT_EQ(png->substr(1, 3), "PNG");

  const json j = ReadJson((fs::path(out) / "map.json").string());
  EXPECT_EQ(j["summary"]["points"], s.points);
  EXPECT_EQ(j["summary"]["frames"], 12);
  EXPECT_EQ(j["summary"]["windows"], 3);
  EXPECT_EQ(j["summary"]["fragments"], 1);
  EXPECT_EQ(j["links"].size(), 3u);
  EXPECT_NEAR(j["links"][1]["map_from_window"]["scale"].get<double>(), 1.0 / 0.7, 1e-5);
  EXPECT_EQ(j["options"]["stride"], 3);
  for (const auto& name : j["files"]) {
    EXPECT_TRUE(fs::is_regular_file(fs::path(out) / name.get<std::string>())) << name;
  }
}

TEST(WriteMap, TrajectoryIsTumCameraToMap) {
  const GlobalMap map = MakeMap(/*surface=*/false);
  colon3r::testing::TempDir dir;
  ASSERT_TRUE(WriteMap(map, dir.path()).ok());
  std::ifstream in(dir.File("trajectory.txt"));
  const std::vector<FramePose> poses = map.Trajectory();
  std::string line;
  size_t n = 0, comments = 0;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#') {
      ++comments;
      continue;
    }
    std::istringstream fields(line);
    double v[8];
    for (double& x : v) ASSERT_TRUE(fields >> x) << line;
    ASSERT_LT(n, poses.size());
    const FramePose& p = poses[n++];
    EXPECT_NEAR(v[0], p.timestamp, 1e-6);
    EXPECT_LT((Eigen::Vector3d(v[1], v[2], v[3]) - p.map_from_camera.t).norm(), 1e-6);
    const Eigen::Quaterniond q(v[7], v[4], v[5], v[6]);
    EXPECT_NEAR(q.norm(), 1.0, 1e-7);
    EXPECT_LT(geometry::RotationAngle(q.toRotationMatrix().transpose() * p.map_from_camera.R),
              1e-6);
  }
  EXPECT_EQ(n, poses.size());
  EXPECT_GE(comments, 2u);  // the format, the convention and the units
}

TEST(WriteMap, IndependentReadersSeeThePointsAndTheirBounds) {
  const std::string python = Open3dPython();
  if (python.empty()) GTEST_SKIP() << "no python3 with open3d (Debian python3-open3d)";
  const GlobalMap map = MakeMap(/*surface=*/true);
  colon3r::testing::TempDir dir;
  ASSERT_TRUE(WriteMap(map, dir.path()).ok());
  ASSERT_TRUE(WriteFileAtomically(dir.File("reader.py"), kReader).ok());
  const auto r = colon3r::testing::RunCommand(
      python + " " + dir.File("reader.py") + " " + dir.path(), /*merge_stderr=*/false);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  // The last line: Open3D may print messages of its own before it.
  const size_t start = r.output.find_last_of('\n', r.output.size() - 2);
  const json got = json::parse(start == std::string::npos ? r.output : r.output.substr(start + 1));
  const MapSummary s = map.Summary();
  EXPECT_EQ(got["ply"]["n"], s.points);
  EXPECT_EQ(got["ply"]["colors"], s.points);
  for (int k = 0; k < 3; ++k) {
    EXPECT_NEAR(got["ply"]["min"][k].get<double>(), s.extent_min[k], 1e-6);
    EXPECT_NEAR(got["ply"]["max"][k].get<double>(), s.extent_max[k], 1e-6);
  }
  const auto surface = map.Surface();
  if (surface) {
    EXPECT_EQ(got["surface"]["vertices"], surface->vertices.size(0));
    EXPECT_EQ(got["surface"]["triangles"], surface->faces.size(0));
    EXPECT_GT(surface->faces.size(0), 100);
  }
#if COLON3R_HAVE_TINYGLTF
  const json& glb = got["glb"];
  EXPECT_EQ(glb["magic"], "glTF");
  EXPECT_EQ(glb["version"], 2);
  EXPECT_TRUE(glb["length_ok"].get<bool>());
  EXPECT_EQ(glb["json_type"], 0x4E4F534Au);  // "JSON"
  EXPECT_EQ(glb["bin_type"], 0x004E4942u);   // "BIN\0"
  ASSERT_EQ(glb["primitives"].size(), surface && surface->faces.size(0) > 0 ? 2u : 1u);
  const json& points = glb["primitives"][0];
  EXPECT_EQ(points["mode"], 0);  // POINTS
  EXPECT_EQ(points["count"], s.points);
  EXPECT_EQ(points["color_count"], s.points);
  EXPECT_LE(points["view_end"].get<int64_t>(), glb["bin_length"].get<int64_t>());
  for (int k = 0; k < 3; ++k) {
    EXPECT_NEAR(points["min"][k].get<double>(), s.extent_min[k], 1e-6);
    EXPECT_NEAR(points["max"][k].get<double>(), s.extent_max[k], 1e-6);
  }
  if (glb["primitives"].size() == 2) {
    EXPECT_EQ(glb["primitives"][1]["mode"], 4);  // TRIANGLES
    EXPECT_EQ(glb["primitives"][1]["count"], surface->vertices.size(0));
    // Open3D's glTF reader loads the triangle mesh (it skips POINTS primitives).
    EXPECT_GE(got["glb_open3d_vertices"].get<int64_t>(), surface->vertices.size(0));
  }
#endif
}

}  // namespace
}  // namespace colon3r::mapping
