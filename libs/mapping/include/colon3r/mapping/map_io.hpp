// The files of a map directory (what people open and what `colon3r eval-map` reads back):
//   map.ply         binary little-endian PLY: x y z (float, cm), red green blue (uchar),
//                   confidence (float); MeshLab / Open3D / CloudCompare open it
//   map.glb         glTF 2.0 binary: the points (POINTS, COLOR_0) and, when built, the surface
//                   mesh (TRIANGLES) — browsers' glTF viewers, Blender, Open3D open it
//   surface.ply     the surface mesh (when built)
//   trajectory.txt  TUM format, one camera per line: "timestamp tx ty tz qx qy qz qw"
//                   (camera-to-map, map units: cm at the first window's scale; '#' comments)
//   map.png         a rendering of the cloud with the trajectory
//   map.json        MapSummary, the options, the chain links
// Every file is written atomically (temporary file + rename): a kill never leaves half a map.
#pragma once

#include <string>
#include <vector>

#include "colon3r/core/status.hpp"
#include "colon3r/mapping/global_map.hpp"

namespace colon3r::mapping {

Status WriteMap(const GlobalMap& map, const std::string& dir);

// Readers of the files WriteMap writes (and of TUM files of other tools), with errors naming the
// file, the line / element and what was expected.
// PLY: binary little-endian or ASCII; the vertex element needs x y z (float or double) and may
// have red green blue (uchar; absent: 0) and confidence (float; absent: 1) and any other scalar
// properties (skipped); other elements are skipped (before the vertices: scalar ones only, in
// binary). NotFound for a missing file, DataLoss naming "<file> line N" for a bad header line and
// the incomplete vertex for truncated data.
Result<FusedCloud> ReadPointCloudPly(const std::string& path);
// TUM: blank lines and '#' comments skipped; frame_id = the pose's index in the file, s = 1, the
// quaternion normalised. DataLoss "<file>:<line>: ..." for a line that is not 8 finite numbers
// or has a zero quaternion.
Result<std::vector<FramePose>> ReadTumTrajectory(const std::string& path);

}  // namespace colon3r::mapping
