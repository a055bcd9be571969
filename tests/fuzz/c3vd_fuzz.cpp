// Fuzz target: C3VD's text files. The first byte picks the parser (pose.txt, the Scaramuzza
// camera_intrinsics.txt, the coverage_mesh.obj), the rest is the file: numbers that do not fit,
// missing or extra columns, NaN / Inf, huge or negative face indices, endless lines.
#include <Eigen/Core>

#include "colon3r/data/c3vd.hpp"
#include "fuzz_target.hpp"

COLON3R_FUZZ_TARGET(c3vd) {
  if (size == 0) return false;
  const std::string text(reinterpret_cast<const char*>(data) + 1, size - 1);
  switch (data[0] % 3) {
    case 0:
      return colon3r::data::ParseC3vdPoses(text, "pose.txt").ok();
    case 1:
      return colon3r::data::ParseC3vdIntrinsics(text, "camera_intrinsics.txt").ok();
    default: {
      auto mesh = colon3r::data::ParseObjMesh(text, "coverage_mesh.obj");
      if (!mesh.ok()) return false;
      // Every face must index a vertex: a parser that lets one through is a finding.
      for (const Eigen::Vector3i& f : mesh->faces) {
        for (int c = 0; c < 3; ++c) {
          if (f[c] < 0 || f[c] >= static_cast<int>(mesh->vertices.size())) __builtin_trap();
        }
      }
      return true;
    }
  }
}

COLON3R_FUZZ_SEEDS(c3vd) {
  std::vector<colon3r::data::Pose> poses(3, colon3r::data::Pose::Identity());
  poses[1](0, 3) = 1.5;
  poses[2](2, 3) = -0.25;
  const colon3r::geometry::ScaramuzzaParams cam = colon3r::geometry::ScaramuzzaParams::C3vdV1();
  colon3r::data::Mesh mesh;
  mesh.vertices = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
  mesh.faces = {{0, 1, 2}, {0, 2, 3}};
  return {{"pose.txt", std::string(1, '\0') + colon3r::data::FormatC3vdPoses(poses)},
          {"camera_intrinsics.txt", std::string(1, '\1') + colon3r::data::FormatC3vdIntrinsics(cam)},
          {"coverage_mesh.obj", std::string(1, '\2') + colon3r::data::FormatC3vdMesh(mesh)}};
}
