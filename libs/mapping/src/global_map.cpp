#include "colon3r/mapping/global_map.hpp"

#include <ATen/ATen.h>

#include <algorithm>
#include <cmath>
#include <utility>

#include "colon3r/core/check.hpp"
#include "colon3r/core/logging.hpp"
#include "colon3r/core/safetensors.hpp"
#include "colon3r/idl/mapping_config.pb.h"
#include "colon3r/mapping/robust_sim3.hpp"
#include "colon3r/mapping/voxel_fusion.hpp"
#include "surface_volume.hpp"

namespace colon3r::mapping {
namespace {

// What chaining needs of the previous window.
struct PreviousWindow {
  std::vector<int64_t> frame_ids;
  at::Tensor points;     // [S,H,W,3] float64, window frame
  at::Tensor confident;  // [S,H,W] bool
  geometry::Sim3 map_from_window;
};

struct Correspondences {
  Eigen::Matrix3Xd src, dst;  // new window's frame, map frame
};

Status CheckShape(const at::Tensor& t, const std::vector<int64_t>& expected, const char* name) {
  if (!t.defined())
    return InvalidArgumentError(std::string("WindowPrediction.") + name + ": missing");
  const std::vector<int64_t> got(t.sizes().begin(), t.sizes().end());
  if (got != expected) {
    return InvalidArgumentError(std::string("WindowPrediction.") + name + ": shape " +
                                ShapeString(got) + ", expected " + ShapeString(expected));
  }
  return OkStatus();
}

Status ValidateWindow(const WindowPrediction& w) {
  if (!w.points.defined() || w.points.dim() != 4 || w.points.size(3) != 3) {
    return InvalidArgumentError("WindowPrediction.points: expected [S,H,W,3]");
  }
  const int64_t s = w.points.size(0), h = w.points.size(1), wd = w.points.size(2);
  RETURN_IF_ERROR(CheckShape(w.confidence, {s, h, wd}, "confidence"));
  RETURN_IF_ERROR(CheckShape(w.colors, {s, h, wd, 3}, "colors"));
  RETURN_IF_ERROR(CheckShape(w.extrinsics, {s, 3, 4}, "extrinsics"));
  RETURN_IF_ERROR(CheckShape(w.intrinsics, {s, 3, 3}, "intrinsics"));
  if (w.depth.defined()) RETURN_IF_ERROR(CheckShape(w.depth, {s, h, wd}, "depth"));
  if (w.colors.scalar_type() != at::kByte) {
    return InvalidArgumentError("WindowPrediction.colors: expected uint8 RGB");
  }
  for (const auto* t : {&w.points, &w.confidence, &w.extrinsics, &w.intrinsics}) {
    if (!at::isFloatingType(t->scalar_type())) {
      return InvalidArgumentError(
          "WindowPrediction: points, confidence, extrinsics and "
          "intrinsics must be floating point");
    }
  }
  if (static_cast<int64_t>(w.frame_ids.size()) != s ||
      static_cast<int64_t>(w.timestamps.size()) != s) {
    return InvalidArgumentError("WindowPrediction: " + std::to_string(s) + " frames but " +
                                std::to_string(w.frame_ids.size()) + " frame_ids and " +
                                std::to_string(w.timestamps.size()) + " timestamps");
  }
  for (int64_t i = 1; i < s; ++i) {
    if (w.frame_ids[i] <= w.frame_ids[i - 1]) {
      return InvalidArgumentError("WindowPrediction.frame_ids[" + std::to_string(i) +
                                  "] = " + std::to_string(w.frame_ids[i]) +
                                  ": must be > frame_ids[" + std::to_string(i - 1) +
                                  "] = " + std::to_string(w.frame_ids[i - 1]));
    }
  }
  return OkStatus();
}

// Pixels whose confidence is at least the window's `quantile` (the value of rank
// floor(quantile * (n - 1)) among the finite confidences) and whose point is finite.
at::Tensor ConfidentMask(const at::Tensor& confidence, const at::Tensor& points, double quantile) {
  const at::Tensor conf = confidence.to(at::kFloat).contiguous();
  const at::Tensor finite = at::isfinite(conf) & at::isfinite(points).all(-1);
  const at::Tensor values = conf.masked_select(finite).contiguous();
  if (values.numel() == 0) return finite;
  std::vector<float> v(values.data_ptr<float>(), values.data_ptr<float>() + values.numel());
  const size_t rank = static_cast<size_t>(std::floor(quantile * static_cast<double>(v.size() - 1)));
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(rank), v.end());
  return finite & (conf >= v[rank]);
}

Eigen::Matrix3Xd ToEigen(const at::Tensor& points) {
  const at::Tensor p = points.to(at::kDouble).contiguous();
  return Eigen::Map<const Eigen::Matrix3Xd>(p.data_ptr<double>(), 3, p.size(0));
}

// Same pixel of every frame both windows hold, where both are confident; at most `max` pairs at a
// constant step through them (deterministic).
Correspondences Gather(const PreviousWindow& prev, const std::vector<int64_t>& frame_ids,
                       const at::Tensor& points, const at::Tensor& confident, int max) {
  std::vector<at::Tensor> src, dst;
  for (size_t j = 0; j < frame_ids.size(); ++j) {
    const auto it = std::find(prev.frame_ids.begin(), prev.frame_ids.end(), frame_ids[j]);
    if (it == prev.frame_ids.end()) continue;
    const int64_t i = it - prev.frame_ids.begin();
    const int64_t jj = static_cast<int64_t>(j);
    const at::Tensor both = (prev.confident[i] & confident[jj]).reshape({-1});
    const at::Tensor pixels = at::nonzero(both).squeeze(1);
    src.push_back(points[jj].reshape({-1, 3}).index_select(0, pixels));
    dst.push_back(prev.points[i].reshape({-1, 3}).index_select(0, pixels));
  }
  Correspondences c;
  if (src.empty()) return c;
  at::Tensor s = at::cat(src), d = at::cat(dst);
  if (s.size(0) > max) {
    const at::Tensor pick =
        at::floor(at::arange(max, at::kDouble) * (static_cast<double>(s.size(0)) / max))
            .to(at::kLong);
    s = s.index_select(0, pick), d = d.index_select(0, pick);
  }
  c.src = ToEigen(s);
  c.dst = prev.map_from_window.Apply(ToEigen(d));
  return c;
}

// Window-to-camera [R|t] of frame j as camera-to-window.
geometry::Sim3 WindowFromCamera(const at::Tensor& extrinsics, int64_t j) {
  const geometry::SE3 e = geometry::SE3FromTensor(extrinsics[j]);
  geometry::Sim3 sim;
  sim.R = e.R.transpose();
  sim.t = -(e.R.transpose() * e.t);
  return sim;
}

// points [N,3] -> s R p + t, float64.
at::Tensor ApplySim3(const geometry::Sim3& sim, const at::Tensor& points) {
  Eigen::Matrix3d m = sim.s * sim.R;
  Eigen::Vector3d shift = sim.t;
  // Eigen is column-major: the row-major view of m's storage is m^T, what p^T m^T needs.
  const at::Tensor m_transposed = at::from_blob(m.data(), {3, 3}, at::kDouble).clone();
  const at::Tensor t = at::from_blob(shift.data(), {3}, at::kDouble).clone();
  return at::matmul(points.to(at::kDouble), m_transposed) + t;
}

}  // namespace

MapOptions MapOptions::FromConfig(const config::MapConfig& config, int window_frames,
                                  uint64_t seed) {
  MapOptions o;
  o.window_frames = window_frames;
  o.stride = config.stride() > 0 ? config.stride() : std::max(1, window_frames / 2);
  o.confidence_quantile = config.confidence_quantile();
  o.voxel_cm = config.voxel_cm();
  o.max_points = config.max_points();
  o.ransac_iterations = config.ransac_iterations();
  o.inlier_fraction = config.inlier_fraction();
  o.min_correspondences = config.min_correspondences();
  o.max_correspondences = config.max_correspondences();
  o.surface = config.surface();
  o.tsdf_voxel_cm = config.tsdf_voxel_cm();
  o.tsdf_truncation_cm = config.tsdf_truncation_cm();
  o.seed = seed;
  return o;
}

int MapOptions::EffectiveStride() const {
  return stride > 0 ? stride : std::max(1, window_frames / 2);
}

Status MapOptions::Validate() const {
  auto fail = [](const std::string& field, const std::string& value, const char* problem) {
    return InvalidArgumentError("MapOptions." + field + " = " + value + ": " + problem);
  };
  if (window_frames < 1)
    return fail("window_frames", std::to_string(window_frames), "must be >= 1");
  if (stride < 0 || (window_frames > 1 && stride >= window_frames)) {
    return fail("stride", std::to_string(stride), "must be in [0, window_frames)");
  }
  if (!(confidence_quantile >= 0 && confidence_quantile < 1)) {
    return fail("confidence_quantile", std::to_string(confidence_quantile), "must be in [0, 1)");
  }
  if (!(voxel_cm > 0)) return fail("voxel_cm", std::to_string(voxel_cm), "must be > 0");
  if (max_points < 1) return fail("max_points", std::to_string(max_points), "must be >= 1");
  if (ransac_iterations < 1) {
    return fail("ransac_iterations", std::to_string(ransac_iterations), "must be >= 1");
  }
  if (!(inlier_fraction > 0)) {
    return fail("inlier_fraction", std::to_string(inlier_fraction), "must be > 0");
  }
  if (min_correspondences < 3) {
    return fail("min_correspondences", std::to_string(min_correspondences), "must be >= 3");
  }
  if (max_correspondences < min_correspondences) {
    return fail("max_correspondences", std::to_string(max_correspondences),
                "must be >= min_correspondences");
  }
  if (!(tsdf_voxel_cm > 0))
    return fail("tsdf_voxel_cm", std::to_string(tsdf_voxel_cm), "must be > 0");
  if (!(tsdf_truncation_cm > tsdf_voxel_cm)) {
    return fail("tsdf_truncation_cm", std::to_string(tsdf_truncation_cm),
                "must be > tsdf_voxel_cm");
  }
  return OkStatus();
}

struct GlobalMap::Impl {
  explicit Impl(MapOptions o) : options(std::move(o)), grid(options.voxel_cm, options.max_points) {
    if (options.surface && SurfaceVolume::Available()) {
      surface.emplace(options.tsdf_voxel_cm, options.tsdf_truncation_cm);
    }
  }

  ChainLink Chain(const WindowPrediction& w, const at::Tensor& points, const at::Tensor& confident);
  void AddPoses(const WindowPrediction& w, const ChainLink& link);
  void Fuse(const WindowPrediction& w, const at::Tensor& points, const at::Tensor& confident,
            const ChainLink& link);

  MapOptions options;
  VoxelGrid grid;
  std::optional<SurfaceVolume> surface;
  std::string sequence;
  std::optional<PreviousWindow> previous;
  std::vector<ChainLink> links;
  std::map<int64_t, FramePose> poses;
  int fragment = 0;
  int64_t teacher_version = 0;
  double drift_cm = 0;
  std::pair<Eigen::Vector3d, Eigen::Vector3d> extent{Eigen::Vector3d::Zero(),
                                                     Eigen::Vector3d::Zero()};
};

ChainLink GlobalMap::Impl::Chain(const WindowPrediction& w, const at::Tensor& points,
                                 const at::Tensor& confident) {
  ChainLink link;
  link.window = static_cast<int64_t>(links.size());
  if (!previous) return link;  // the first window defines the map frame
  auto log = GetLogger("mapping");
  const Correspondences c =
      Gather(*previous, w.frame_ids, points, confident, options.max_correspondences);
  link.correspondences = static_cast<int>(c.src.cols());
  if (link.correspondences >= options.min_correspondences) {
    RobustSim3Options robust;
    robust.iterations = options.ransac_iterations;
    robust.inlier_fraction = options.inlier_fraction;
    robust.seed = options.seed + static_cast<uint64_t>(link.window);
    auto fit = EstimateRobustSim3(c.src, c.dst, robust);
    if (fit.ok() && static_cast<int>(fit->inliers.size()) >= options.min_correspondences) {
      link.inliers = static_cast<int>(fit->inliers.size());
      link.residual_cm = fit->rms_residual;
      link.map_from_window = fit->dst_from_src;
      return link;
    }
    if (fit.ok()) link.inliers = static_cast<int>(fit->inliers.size());
  }
  log->warn(
      "map window={} frames={}..{}: {} shared correspondences, {} inliers (min {}): new "
      "fragment at the previous window's pose",
      link.window, w.frame_ids.front(), w.frame_ids.back(), link.correspondences, link.inliers,
      options.min_correspondences);
  link.new_fragment = true;
  link.map_from_window = previous->map_from_window;
  return link;
}

void GlobalMap::Impl::AddPoses(const WindowPrediction& w, const ChainLink& link) {
  for (size_t j = 0; j < w.frame_ids.size(); ++j) {
    if (poses.count(w.frame_ids[j]) > 0) continue;  // the first window that saw it places it
    FramePose pose;
    pose.frame_id = w.frame_ids[j];
    pose.timestamp = w.timestamps[j];
    pose.map_from_camera =
        link.map_from_window * WindowFromCamera(w.extrinsics, static_cast<int64_t>(j));
    pose.fragment = fragment;
    poses.emplace(pose.frame_id, pose);
  }
}

void GlobalMap::Impl::Fuse(const WindowPrediction& w, const at::Tensor& points,
                           const at::Tensor& confident, const ChainLink& link) {
  const at::Tensor keep = at::nonzero(confident.reshape({-1})).squeeze(1);
  grid.Insert(ApplySim3(link.map_from_window, points.reshape({-1, 3}).index_select(0, keep)),
              w.colors.reshape({-1, 3}).index_select(0, keep),
              w.confidence.reshape({-1}).index_select(0, keep));
  if (!surface || !w.depth.defined()) return;
  const at::Tensor extrinsics = w.extrinsics.to(at::kDouble);
  const at::Tensor intrinsics = w.intrinsics.to(at::kDouble).contiguous();
  for (int64_t j = 0; j < static_cast<int64_t>(w.frame_ids.size()); ++j) {
    const at::Tensor depth = w.depth[j].to(at::kFloat).masked_fill(~confident[j], 0.0);
    Eigen::Matrix3d k;
    for (int r = 0; r < 3; ++r) {
      for (int col = 0; col < 3; ++col) k(r, col) = intrinsics[j][r][col].item<double>();
    }
    surface->Integrate(depth, w.colors[j], k,
                       link.map_from_window * WindowFromCamera(extrinsics, j));
  }
}

GlobalMap::GlobalMap(MapOptions options) {
  const Status valid = options.Validate();
  COLON3R_CHECK(valid.ok()) << valid.message();
  impl_ = std::make_unique<Impl>(std::move(options));
}

GlobalMap::~GlobalMap() = default;
GlobalMap::GlobalMap(GlobalMap&&) noexcept = default;
GlobalMap& GlobalMap::operator=(GlobalMap&&) noexcept = default;

Result<ChainLink> GlobalMap::AddWindow(const WindowPrediction& window) {
  RETURN_IF_ERROR(ValidateWindow(window));
  Impl& m = *impl_;
  if (!m.links.empty() && window.sequence != m.sequence) {
    return InvalidArgumentError("WindowPrediction.sequence = '" + window.sequence +
                                "': this map holds sequence '" + m.sequence + "'");
  }
  const at::Tensor points = window.points.to(at::kCPU, at::kDouble).contiguous();
  const at::Tensor confident =
      ConfidentMask(window.confidence.to(at::kCPU), points, m.options.confidence_quantile);
  ChainLink link = m.Chain(window, points, confident);
  if (link.new_fragment) ++m.fragment;
  m.AddPoses(window, link);
  m.Fuse(window, points, confident, link);
  m.extent = m.grid.Bounds();  // once per window: Summary() is polled often (colon3r-mapper)
  m.drift_cm += link.residual_cm;
  m.teacher_version = window.teacher_version;
  m.sequence = window.sequence;
  m.previous = PreviousWindow{window.frame_ids, points, confident, link.map_from_window};
  m.links.push_back(link);
  return link;
}

const std::vector<ChainLink>& GlobalMap::links() const { return impl_->links; }
const MapOptions& GlobalMap::options() const { return impl_->options; }
FusedCloud GlobalMap::Cloud() const { return impl_->grid.Cloud(); }
bool GlobalMap::SurfaceSupported() { return SurfaceVolume::Available(); }

std::vector<FramePose> GlobalMap::Trajectory() const {
  std::vector<FramePose> out;
  out.reserve(impl_->poses.size());
  for (const auto& [id, pose] : impl_->poses) out.push_back(pose);
  return out;
}

std::optional<GlobalMap::Mesh> GlobalMap::Surface() const {
  if (!impl_->surface) return std::nullopt;
  return impl_->surface->Extract();
}

MapSummary GlobalMap::Summary() const {
  const Impl& m = *impl_;
  MapSummary s;
  s.frames = static_cast<int64_t>(m.poses.size());
  s.windows = static_cast<int64_t>(m.links.size());
  s.points = m.grid.size();
  s.fragments = m.links.empty() ? 0 : m.fragment + 1;
  s.drift_cm = m.drift_cm;
  s.teacher_version = m.teacher_version;
  s.voxel_cm = m.grid.voxel_cm();
  s.extent_min = m.extent.first;
  s.extent_max = m.extent.second;
  return s;
}

}  // namespace colon3r::mapping
