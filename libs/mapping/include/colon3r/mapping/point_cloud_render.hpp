// Point clouds as people look at them: a z-buffer splat rendering from an oblique virtual camera
// (the evaluation report's snapshots, the map's map.png) and the binary PLY writer of the
// evaluation report's clouds and of map.ply. Images are OpenCV BGR CV_8UC3.
#pragma once

#include <ATen/ATen.h>
#include <opencv2/core.hpp>

#include <cstdint>
#include <string>

#include "colon3r/core/status.hpp"

namespace colon3r::mapping {

// Renders points [N,3] (float, any frame, OpenCV axes: y down, z forward) with colours [N,3]
// uint8 RGB into a width x height image seen by an oblique virtual pinhole camera (50 degrees
// horizontal field of view) that looks at the points' centroid from above-right-behind the
// first camera, at a distance that frames 95% of the points. Each point is a 3x3 splat resolved
// by a z-buffer (nearest wins) and dimmed with distance; `path` [K,3] (optional) is drawn as a
// red polyline with dots, the first one larger (e.g. the camera centres). Non-finite points are
// skipped; more than 400000 points are subsampled with a constant step.
cv::Mat RenderPointCloud(const at::Tensor& points, const at::Tensor& colors, int width, int height,
                         const at::Tensor& path = at::Tensor());

// Binary little-endian PLY with float x, y, z and uchar red, green, blue of points [N,3] (float)
// and colours [N,3] (uint8 RGB), plus float `confidence` when `confidence` [N] is defined,
// written atomically; points with a non-finite coordinate are dropped. `comment` (one line, no
// newline) goes into the header. Returns the number of vertices written; InvalidArgument naming
// the path when the counts differ.
Result<int64_t> WritePly(const at::Tensor& points, const at::Tensor& colors,
                         const std::string& path, const at::Tensor& confidence = at::Tensor(),
                         const std::string& comment = "Colon3R point cloud (OpenCV axes)");

}  // namespace colon3r::mapping
