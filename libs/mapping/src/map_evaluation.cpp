#include "colon3r/mapping/map_evaluation.hpp"

#include <ATen/ATen.h>
#include <ATen/Parallel.h>
#include <nanoflann.hpp>

#include <algorithm>
#include <cmath>
#include <sstream>
#include <utility>

#include "colon3r/data/window_tensors.hpp"
#include "colon3r/data/windows.hpp"

namespace colon3r::mapping {
namespace {

// ---- Voxel keys: 21 bits per axis (+-2^20 voxels: +-10 m at 1 mm voxels). ----

constexpr int64_t kKeyHalfRange = int64_t{1} << 20;

bool VoxelKey(const Eigen::Vector3d& p, double voxel_cm, uint64_t* key) {
  uint64_t k = 0;
  for (int c = 0; c < 3; ++c) {
    const double cell = std::floor(p[c] / voxel_cm);
    if (!(cell >= -kKeyHalfRange && cell < kKeyHalfRange)) return false;  // also rejects NaN
    k = (k << 21) | static_cast<uint64_t>(static_cast<int64_t>(cell) + kKeyHalfRange);
  }
  *key = k;
  return true;
}

std::string Num(double v) {
  std::ostringstream out;
  out << v;
  return out.str();
}

// ---- Nearest neighbours (exact, nanoflann k-d tree over the columns of a 3xN matrix). ----

struct ColumnsAdaptor {
  const Eigen::Matrix3Xd& points;
  size_t kdtree_get_point_count() const { return static_cast<size_t>(points.cols()); }
  double kdtree_get_pt(size_t i, size_t d) const {
    return points(static_cast<Eigen::Index>(d), static_cast<Eigen::Index>(i));
  }
  template <class BBox>
  bool kdtree_get_bbox(BBox& /*bbox*/) const {
    return false;
  }
};

using KdTree =
    nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<double, ColumnsAdaptor>,
                                        ColumnsAdaptor, 3, uint32_t>;

// Distance (cm) from every column of `queries` to its nearest column of `points` (non-empty).
// Queries are independent, so they run in parallel and the result does not depend on threads.
std::vector<double> NearestDistances(const Eigen::Matrix3Xd& queries,
                                     const Eigen::Matrix3Xd& points) {
  const ColumnsAdaptor adaptor{points};
  const KdTree tree(3, adaptor, nanoflann::KDTreeSingleIndexAdaptorParams(16));
  std::vector<double> distances(static_cast<size_t>(queries.cols()));
  at::parallel_for(0, queries.cols(), 2048, [&](int64_t begin, int64_t end) {
    for (int64_t i = begin; i < end; ++i) {
      const Eigen::Vector3d q = queries.col(i);
      uint32_t index = 0;
      double squared = 0;
      tree.knnSearch(q.data(), 1, &index, &squared);
      distances[static_cast<size_t>(i)] = std::sqrt(squared);
    }
  });
  return distances;
}

double Mean(const std::vector<double>& values) {
  double sum = 0;
  for (double v : values) sum += v;
  return values.empty() ? 0.0 : sum / static_cast<double>(values.size());
}

// ---- Inputs ----

Result<Eigen::Matrix3Xd> CloudPoints(const FusedCloud& cloud) {
  const at::Tensor& p = cloud.points;
  if (!p.defined() || p.dim() != 2 || p.size(1) != 3) {
    return InvalidArgumentError(
        "map cloud points: expected [N,3], got " +
        (p.defined() ? std::to_string(p.dim()) + " dimensions" : std::string("none")));
  }
  if (p.size(0) == 0) return InvalidArgumentError("map cloud points: the map has no points");
  const at::Tensor rows = p.to(at::kCPU, at::kDouble).contiguous();
  // A row-major [N,3] block is the column-major 3xN matrix.
  Eigen::Matrix3Xd points =
      Eigen::Map<const Eigen::Matrix3Xd>(rows.data_ptr<double>(), 3, p.size(0));
  for (Eigen::Index i = 0; i < points.cols(); ++i) {
    if (!points.col(i).allFinite()) {
      return InvalidArgumentError("map cloud point " + std::to_string(i) + " is not finite");
    }
  }
  return points;
}

struct Matches {
  Eigen::Matrix3Xd map_centres, gt_centres;  // [3,K]
};

std::string Range(const std::vector<double>& t) {
  if (t.empty()) return "none";
  const auto [lo, hi] = std::minmax_element(t.begin(), t.end());
  return Num(*lo) + " .. " + Num(*hi) + " s";
}

// Nearest GT timestamp within the tolerance for every trajectory camera.
Result<Matches> Associate(const std::vector<FramePose>& trajectory, const MapGroundTruth& gt,
                          const MapEvalOptions& options) {
  std::vector<size_t> order(gt.timestamps_s.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::sort(order.begin(), order.end(),
            [&](size_t a, size_t b) { return gt.timestamps_s[a] < gt.timestamps_s[b]; });
  std::vector<std::pair<Eigen::Vector3d, Eigen::Vector3d>> pairs;
  std::vector<double> map_times;
  for (const FramePose& pose : trajectory) {
    map_times.push_back(pose.timestamp);
    const auto it = std::lower_bound(order.begin(), order.end(), pose.timestamp,
                                     [&](size_t i, double t) { return gt.timestamps_s[i] < t; });
    double best = options.timestamp_tolerance_s;
    size_t match = order.size();
    for (auto c = (it == order.begin() ? it : it - 1); c != order.end() && c <= it; ++c) {
      const double dt = std::abs(gt.timestamps_s[*c] - pose.timestamp);
      if (dt <= best) {
        best = dt;
        match = *c;
      }
    }
    if (match != order.size()) pairs.emplace_back(pose.map_from_camera.t, gt.camera_centres[match]);
  }
  if (static_cast<int>(pairs.size()) < options.min_matched_frames) {
    return FailedPreconditionError(
        std::to_string(pairs.size()) + " of " + std::to_string(trajectory.size()) +
        " trajectory cameras match a ground-truth frame of '" + gt.sequence + "' within " +
        Num(options.timestamp_tolerance_s) + " s (trajectory " + Range(map_times) +
        ", ground truth " + Range(gt.timestamps_s) + "), expected at least " +
        std::to_string(options.min_matched_frames));
  }
  Matches m{Eigen::Matrix3Xd(3, static_cast<Eigen::Index>(pairs.size())),
            Eigen::Matrix3Xd(3, static_cast<Eigen::Index>(pairs.size()))};
  for (size_t k = 0; k < pairs.size(); ++k) {
    m.map_centres.col(static_cast<Eigen::Index>(k)) = pairs[k].first;
    m.gt_centres.col(static_cast<Eigen::Index>(k)) = pairs[k].second;
  }
  return m;
}

// World-frame points of the valid GT pixels of a chunk, [3,P].
Result<Eigen::Matrix3Xd> ChunkSurfacePoints(const data::Sequence& chunk) {
  auto tensors = data::ToWindowTensors(chunk);
  if (!tensors.ok()) return tensors.status().WithContext("sequence '" + chunk.name + "'");
  if (!tensors->world_points.defined()) {
    return InvalidArgumentError("sequence '" + chunk.name +
                                "': the camera cannot unproject the ground-truth depth (unknown "
                                "calibration)");
  }
  // world_points are in the chunk's first camera frame: X_world = R0^T (X - t0).
  const data::Pose& first = chunk.world_to_camera.front();
  const Eigen::Matrix3d r0t = first.leftCols<3>().transpose();
  const Eigen::Vector3d t0 = first.col(3);
  const at::Tensor rows = tensors->valid.reshape({-1}).nonzero().squeeze(1);
  const at::Tensor points =
      tensors->world_points.reshape({-1, 3}).index_select(0, rows).to(at::kDouble).contiguous();
  Eigen::Matrix3Xd world =
      Eigen::Map<const Eigen::Matrix3Xd>(points.data_ptr<double>(), 3, points.size(0));
  world = (r0t * (world.colwise() - t0)).eval();
  return world;
}

}  // namespace

Status MapEvalOptions::Validate() const {
  if (!(coverage_threshold_cm > 0)) {
    return InvalidArgumentError("coverage_threshold_cm = " + Num(coverage_threshold_cm) +
                                ": must be > 0");
  }
  if (!(gt_sample_voxel_cm > 0)) {
    return InvalidArgumentError("gt_sample_voxel_cm = " + Num(gt_sample_voxel_cm) +
                                ": must be > 0");
  }
  if (!(timestamp_tolerance_s >= 0)) {
    return InvalidArgumentError("timestamp_tolerance_s = " + Num(timestamp_tolerance_s) +
                                ": must be >= 0");
  }
  if (!(gt_frame_period_s > 0)) {
    return InvalidArgumentError("gt_frame_period_s = " + Num(gt_frame_period_s) + ": must be > 0");
  }
  if (min_matched_frames < 3) {
    return InvalidArgumentError("min_matched_frames = " + std::to_string(min_matched_frames) +
                                ": must be >= 3 (a similarity needs 3 non-collinear centres)");
  }
  return OkStatus();
}

MapGroundTruthBuilder::MapGroundTruthBuilder(double voxel_cm, double frame_period_s)
    : voxel_cm_(voxel_cm), frame_period_s_(frame_period_s) {}

Status MapGroundTruthBuilder::Add(const data::Sequence& frames) {
  if (frames.size() == 0) return OkStatus();
  if (!frames.has_depth() || !frames.has_poses()) {
    return FailedPreconditionError("sequence '" + frames.name + "' has no ground-truth " +
                                   (frames.has_depth() ? "poses" : "depth") +
                                   ": map quality needs both");
  }
  ASSIGN_OR_RETURN(const Eigen::Matrix3Xd world, ChunkSurfacePoints(frames));
  for (Eigen::Index i = 0; i < world.cols(); ++i) {
    uint64_t key = 0;
    if (!VoxelKey(world.col(i), voxel_cm_, &key)) continue;
    Voxel& v = voxels_[key];
    v.sum += world.col(i);
    ++v.count;
  }
  for (size_t k = 0; k < frames.size(); ++k) {
    const data::Pose& pose = frames.world_to_camera[k];
    centres_.push_back(-pose.leftCols<3>().transpose() * pose.col(3));
    timestamps_.push_back(frames.timestamps_s.size() == frames.size()
                              ? frames.timestamps_s[k]
                              : static_cast<double>(timestamps_.size()) * frame_period_s_);
  }
  return OkStatus();
}

MapGroundTruth MapGroundTruthBuilder::Build(std::string sequence) const {
  std::vector<std::pair<uint64_t, const Voxel*>> sorted;
  sorted.reserve(voxels_.size());
  for (const auto& [key, voxel] : voxels_) sorted.emplace_back(key, &voxel);
  std::sort(sorted.begin(), sorted.end(),
            [](const auto& a, const auto& b) { return a.first < b.first; });
  MapGroundTruth gt;
  gt.sequence = std::move(sequence);
  gt.timestamps_s = timestamps_;
  gt.camera_centres = centres_;
  gt.surface.resize(3, static_cast<Eigen::Index>(sorted.size()));
  for (size_t i = 0; i < sorted.size(); ++i) {
    gt.surface.col(static_cast<Eigen::Index>(i)) =
        sorted[i].second->sum / static_cast<double>(sorted[i].second->count);
  }
  return gt;
}

Result<MapGroundTruth> BuildMapGroundTruth(const data::Sequence& sequence, double voxel_cm,
                                           double frame_period_s) {
  // Chunks bound the tensors ToWindowTensors makes for full-resolution sequences.
  constexpr int64_t kChunk = 16;
  MapGroundTruthBuilder builder(voxel_cm, frame_period_s);
  const int64_t n = static_cast<int64_t>(sequence.size());
  for (int64_t start = 0; start < n; start += kChunk) {
    ASSIGN_OR_RETURN(const data::Sequence chunk,
                     data::SliceSequence(sequence, start, std::min(kChunk, n - start)));
    RETURN_IF_ERROR(builder.Add(chunk));
  }
  return builder.Build(sequence.name);
}

Result<MapQuality> EvaluateMap(const FusedCloud& cloud, const std::vector<FramePose>& trajectory,
                               const MapGroundTruth& ground_truth, const MapEvalOptions& options) {
  RETURN_IF_ERROR(options.Validate());
  ASSIGN_OR_RETURN(const Eigen::Matrix3Xd map_points, CloudPoints(cloud));
  if (ground_truth.surface.cols() == 0) {
    return FailedPreconditionError("sequence '" + ground_truth.sequence +
                                   "': the ground-truth surface is empty (no valid depth)");
  }
  ASSIGN_OR_RETURN(const Matches matches, Associate(trajectory, ground_truth, options));
  auto alignment = geometry::Umeyama(matches.map_centres, matches.gt_centres, true);
  if (!alignment.ok()) {
    return alignment.status().WithContext("Sim(3) of the map's camera centres onto '" +
                                          ground_truth.sequence + "'");
  }
  MapQuality q;
  q.gt_from_map = *alignment;
  const Eigen::Matrix3Xd residual = q.gt_from_map.Apply(matches.map_centres) - matches.gt_centres;
  const Eigen::VectorXd errors = residual.colwise().norm().transpose();
  q.ate_cm = std::sqrt(errors.squaredNorm() / static_cast<double>(errors.size()));
  q.ate_max_cm = errors.maxCoeff();

  const Eigen::Matrix3Xd aligned = q.gt_from_map.Apply(map_points);
  const std::vector<double> map_to_gt = NearestDistances(aligned, ground_truth.surface);
  const std::vector<double> gt_to_map = NearestDistances(ground_truth.surface, aligned);
  q.accuracy_cm = Mean(map_to_gt);
  q.completeness_cm = Mean(gt_to_map);
  q.chamfer_cm = 0.5 * (q.accuracy_cm + q.completeness_cm);
  const auto covered = std::count_if(gt_to_map.begin(), gt_to_map.end(),
                                     [&](double d) { return d <= options.coverage_threshold_cm; });
  q.coverage = static_cast<double>(covered) / static_cast<double>(gt_to_map.size());
  q.frames_matched = matches.map_centres.cols();
  q.trajectory_frames = static_cast<int64_t>(trajectory.size());
  q.gt_frames = static_cast<int64_t>(ground_truth.timestamps_s.size());
  q.map_points = map_points.cols();
  q.gt_points = ground_truth.surface.cols();
  return q;
}

Result<MapQuality> EvaluateMap(const FusedCloud& cloud, const std::vector<FramePose>& trajectory,
                               const data::Sequence& ground_truth, const MapEvalOptions& options) {
  RETURN_IF_ERROR(options.Validate());
  ASSIGN_OR_RETURN(
      const MapGroundTruth gt,
      BuildMapGroundTruth(ground_truth, options.gt_sample_voxel_cm, options.gt_frame_period_s));
  return EvaluateMap(cloud, trajectory, gt, options);
}

}  // namespace colon3r::mapping
