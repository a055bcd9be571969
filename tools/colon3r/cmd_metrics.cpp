// `colon3r metrics --pred P.safetensors --gt G.safetensors [--json]`: the METHOD.md §6 metrics of
// one evaluation window (AbsRel, delta_1, pointmap L2 and p95, RPE rotation and translation).
//
// Both files hold depth [S,H,W] (cm, camera-axis), world_points [S,H,W,3] (first-camera frame) and
// extrinsics [S,3,4] (world-to-camera, first camera identity); G also holds valid [S,H,W] (U8 or
// BOOL). A leading batch dimension of 1 ([1,S,H,W], ...) is accepted on any tensor.
//
// The ground-truth pixel set is the same for depth and pointmap: valid AND G depth finite and
// > 0 (the pointmap metric also drops pixels whose G point is not finite).
#include <cstdio>
#include <string>
#include <vector>

#include "colon3r/core/logging.hpp"
#include "colon3r/core/safetensors.hpp"
#include "colon3r/metrics/depth_metrics.hpp"
#include "colon3r/metrics/pointmap_metrics.hpp"
#include "colon3r/metrics/pose_metrics.hpp"
#include "colon3r/metrics/report.hpp"
#include "colon3r/tensor/tensor_io.hpp"
#include "commands.hpp"

namespace colon3r::cli {
namespace {

std::string Sizes(at::IntArrayRef sizes) {
  std::vector<int64_t> shape(sizes.begin(), sizes.end());
  return ShapeString(shape);
}

// Drops a leading batch dimension of 1 when `tensor` has rank `rank` + 1.
at::Tensor DropBatch(const at::Tensor& tensor, int64_t rank) {
  return tensor.dim() == rank + 1 && tensor.size(0) == 1 ? tensor.squeeze(0) : tensor;
}

// Reads `name` and checks its shape against `expected` (the window's shape, no batch); the
// error names the file, the tensor, the shape seen and the one expected, with `like` saying where
// the expectation comes from ("like 'depth'").
Result<at::Tensor> ReadWindowTensor(const SafetensorsFile& file, const std::string& name,
                                    std::optional<DType> as, const std::vector<int64_t>& expected,
                                    const std::string& like) {
  ASSIGN_OR_RETURN(at::Tensor raw, ReadTensor(file, name, as));
  const int64_t rank = static_cast<int64_t>(expected.size());
  const at::Tensor tensor = DropBatch(raw, rank);
  if (tensor.sizes() != at::IntArrayRef(expected)) {
    std::vector<int64_t> shown = expected;
    if (raw.dim() == rank + 1) shown.insert(shown.begin(), 1);
    return InvalidArgumentError(file.path() + ": tensor '" + name + "' has shape " +
                                Sizes(raw.sizes()) + ", expected " + ShapeString(shown) + " " +
                                like);
  }
  return tensor;
}

// The reference shape [S,H,W] of a window: the 'depth' of `file` (batch of 1 dropped).
Result<at::Tensor> ReadDepth(const SafetensorsFile& file) {
  ASSIGN_OR_RETURN(at::Tensor raw, ReadTensor(file, "depth", DType::kF64));
  const at::Tensor depth = DropBatch(raw, 3);
  if (depth.dim() != 3) {
    return InvalidArgumentError(file.path() + ": tensor 'depth' has shape " + Sizes(raw.sizes()) +
                                ", expected [S,H,W] or [1,S,H,W]");
  }
  return depth;
}

struct Window {
  at::Tensor depth;         // [S,H,W] float64
  at::Tensor world_points;  // [S,H,W,3] float64
  at::Tensor extrinsics;    // [S,3,4] float64
};

// Reads world_points and extrinsics of `file` to match `depth` [S,H,W]; `like_depth` names where
// the reference shape comes from.
Result<Window> ReadWindow(const SafetensorsFile& file, at::Tensor depth,
                          const std::string& like_depth) {
  const int64_t s = depth.size(0), h = depth.size(1), w = depth.size(2);
  Window window;
  window.depth = std::move(depth);
  ASSIGN_OR_RETURN(window.world_points,
                   ReadWindowTensor(file, "world_points", DType::kF64, {s, h, w, 3}, like_depth));
  ASSIGN_OR_RETURN(window.extrinsics, ReadWindowTensor(file, "extrinsics", DType::kF64, {s, 3, 4},
                                                       "([S,3,4] with S " + like_depth + ")"));
  return window;
}

Status RunMetrics(const Flags& flags) {
  const std::string pred_path = flags.Get("pred");
  const std::string gt_path = flags.Get("gt");
  auto log = GetLogger("metrics");

  ASSIGN_OR_RETURN(SafetensorsFile gt_file, SafetensorsFile::Open(gt_path));
  ASSIGN_OR_RETURN(at::Tensor gt_depth, ReadDepth(gt_file));
  const std::vector<int64_t> pixel_shape = gt_depth.sizes().vec();
  ASSIGN_OR_RETURN(Window gt, ReadWindow(gt_file, gt_depth, "like 'depth'"));
  ASSIGN_OR_RETURN(at::Tensor valid,
                   ReadWindowTensor(gt_file, "valid", std::nullopt, pixel_shape, "like 'depth'"));
  if (valid.scalar_type() != at::kByte && valid.scalar_type() != at::kBool) {
    return InvalidArgumentError(gt_path + ": tensor 'valid' has dtype " +
                                std::string(c10::toString(valid.scalar_type())) +
                                ", expected U8 or BOOL");
  }

  ASSIGN_OR_RETURN(SafetensorsFile pred_file, SafetensorsFile::Open(pred_path));
  const std::string like_gt = "like " + gt_path + " 'depth'";
  ASSIGN_OR_RETURN(at::Tensor pred_raw_depth, ReadTensor(pred_file, "depth", DType::kF64));
  const at::Tensor pred_depth = DropBatch(pred_raw_depth, 3);
  if (pred_depth.sizes() != gt.depth.sizes()) {
    std::vector<int64_t> shown = pixel_shape;
    if (pred_raw_depth.dim() == 4) shown.insert(shown.begin(), 1);
    return InvalidArgumentError(pred_path + ": tensor 'depth' has shape " +
                                Sizes(pred_raw_depth.sizes()) + ", expected " + ShapeString(shown) +
                                " " + like_gt);
  }
  ASSIGN_OR_RETURN(Window pred, ReadWindow(pred_file, pred_depth, like_gt));

  // One ground-truth pixel set for depth and pointmap (a pixel without GT depth has no GT point).
  const at::Tensor valid_pixels = (valid != 0) & at::isfinite(gt.depth) & (gt.depth > 0);
  auto depth = metrics::ComputeDepthMetrics(pred.depth, gt.depth, valid_pixels);
  if (!depth.ok()) return depth.status().WithContext(pred_path + " vs " + gt_path);
  auto pointmap = metrics::ComputePointmapMetrics(pred.world_points, gt.world_points, valid_pixels);
  if (!pointmap.ok()) return pointmap.status().WithContext(pred_path + " vs " + gt_path);
  auto pose = metrics::ComputeRelativePoseError(pred.extrinsics, gt.extrinsics);
  if (!pose.ok()) return pose.status().WithContext(pred_path + " vs " + gt_path);
  log->info("frames={} size={}x{} valid_pixels={} pointmap_pixels={} pairs={}", pixel_shape[0],
            pixel_shape[2], pixel_shape[1], depth->valid_pixels, pointmap->valid_pixels,
            pose->pairs);

  const metrics::MetricValues values =
      metrics::MetricValues::FromGroundTruth(*depth, *pointmap, *pose);
  if (flags.GetSwitch("json")) {
    std::printf("%s\n", metrics::ToJson(values).c_str());
  } else {
    std::printf("%s", metrics::ToMarkdown(values).c_str());
  }
  std::fflush(stdout);
  return OkStatus();
}

}  // namespace

Command MetricsCommand() {
  return {
      "metrics",
      "AbsRel, delta_1, pointmap L2/p95 and RPE of one predicted window against ground truth",
      "colon3r metrics --pred P.safetensors --gt G.safetensors [--json]",
      {
          {"pred", "prediction: depth [S,H,W], world_points [S,H,W,3], extrinsics [S,3,4]", false,
           true, ""},
          {"gt", "ground truth: the same tensors plus valid [S,H,W] (U8 or BOOL)", false, true, ""},
          {"json", "print one JSON object instead of a Markdown table", true, false, ""},
      },
      &RunMetrics};
}

}  // namespace colon3r::cli
