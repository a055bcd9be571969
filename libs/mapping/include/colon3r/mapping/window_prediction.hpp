// A model's prediction of one window as the map takes it (WindowPrediction), shared by
// colon3r-mapper and `colon3r reconstruct` so that both map the same points.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <ATen/Tensor.h>

#include "colon3r/core/status.hpp"
#include "colon3r/mapping/global_map.hpp"
#include "colon3r/model/vggt.hpp"

namespace colon3r::mapping {

// `out`: Vggt::Forward of one window (batch 1); `images` [S,3,H,W] float in [0,1] (its input).
// The points are the predicted depth unprojected with the predicted cameras (VGGT's own finding:
// depth + camera is more accurate than the point head), their confidence the depth confidence.
// InvalidArgument naming the tensor when shapes disagree with `images` or the frame ids.
Result<WindowPrediction> ToWindowPrediction(const model::VggtOutput& out, const at::Tensor& images,
                                            std::vector<int64_t> frame_ids,
                                            std::vector<double> timestamps, std::string sequence,
                                            int64_t teacher_version);

}  // namespace colon3r::mapping
