#include "colon3r/adaptation/teacher.hpp"

#include <c10/core/GradMode.h>

#include <utility>

#include "colon3r/adaptation/run.hpp"
#include "colon3r/core/logging.hpp"
#include "colon3r/core/switches.hpp"
#include "colon3r/reliability/reliability.hpp"
#include "colon3r/tensor/torch_compat.hpp"
#include "colon3r/tensor/upload.hpp"
#include "colon3r/training/ema.hpp"

namespace colon3r::adaptation {

Result<TeacherPrediction> PredictTeacher(model::Vggt& teacher, const data::WindowTensors& window,
                                         const at::Device& device, int64_t update,
                                         int64_t window_index, int64_t teacher_version,
                                         int64_t weights_update,
                                         const model::VggtForwardOptions& forward) {
  return PredictTeacher(
      [&](const at::Tensor& images) { return teacher.Forward(images, forward); }, window, device,
      update, window_index, teacher_version, weights_update);
}

Result<TeacherPrediction> PredictTeacher(const ModelForward& forward,
                                         const data::WindowTensors& window,
                                         const at::Device& device, int64_t update,
                                         int64_t window_index, int64_t teacher_version,
                                         int64_t weights_update) {
  c10::NoGradGuard no_grad;
  ASSIGN_OR_RETURN(Prediction tp, Predict(forward, window, device));
  TeacherPrediction p;
  p.update = update;
  p.window_index = window_index;
  p.teacher_version = teacher_version;
  p.weights_update = weights_update;
  // Copies: a graph's outputs are overwritten by its next replay (four small tensors).
  p.depth = tp.depth.clone(at::MemoryFormat::Contiguous);
  p.depth_conf = tp.out.depth_conf.squeeze(0).clone(at::MemoryFormat::Contiguous);
  p.extrinsics = tp.out.extrinsics.squeeze(0).clone(at::MemoryFormat::Contiguous);
  p.intrinsics = tp.out.intrinsics.squeeze(0).clone(at::MemoryFormat::Contiguous);
  return p;
}

namespace {

// On by default since its GPU test passed on an H100 (StudentStepTest.
// CudaTeacherScorerGraphScoresAsScoreTeacher, 2026-12-24, seventh session): the reliability of
// `small`'s window 5.9 -> 1.6 ms per update. COLON3R_CUDA_GRAPH_RELIABILITY=off turns it off.
ProcessSwitch g_reliability_graphs{"COLON3R_CUDA_GRAPH_RELIABILITY", /*unset=*/true};

// What ScoreTeacher scores: the prediction's geometry and the window's images on the device.
struct WindowGeometryOnDevice {
  reliability::WindowGeometry geometry;
  at::Tensor images;
};

WindowGeometryOnDevice TeacherGeometry(const data::WindowTensors& window,
                                       const TeacherPrediction& prediction, TargetCamera camera,
                                       const at::Device& device) {
  WindowGeometryOnDevice g;
  g.geometry.depth = UploadAsync(prediction.depth, device);
  g.geometry.depth_conf = UploadAsync(prediction.depth_conf, device);
  g.geometry.extrinsics = UploadAsync(prediction.extrinsics, device);
  g.geometry.intrinsics = camera == TargetCamera::kCalibrated
                              ? UploadAsync(window.intrinsics, device)
                              : UploadAsync(prediction.intrinsics, device);
  g.images = UploadAsync(window.images, device);
  return g;
}

// C_geo's first clause (METHOD.md §5): a teacher with non-finite or non-positive outputs (e.g. a
// collapsed field of view early in training) supervises nothing (w = 0): 0-dim bool, unread.
at::Tensor TeacherOutputsFinite(const reliability::WindowGeometry& geometry) {
  const at::Tensor& k = geometry.intrinsics;
  return at::stack({at::isfinite(geometry.depth).all(), (geometry.depth > 0).all(),
                    at::isfinite(geometry.extrinsics).all(), at::isfinite(k).all(),
                    (k.select(-1, 0).select(-1, 0) > 0).all(),
                    (k.select(-1, 1).select(-1, 1) > 0).all()})
      .all();
}

ReliabilityMap UnusableTeacherMap(const at::Tensor& depth) {
  ReliabilityMap map;
  map.frames = depth.size(0);
  map.height = depth.size(1);
  map.width = depth.size(2);
  map.usable = false;
  map.unusable_reason = "teacher output not finite or not positive";
  return map;
}

void StampMap(const TeacherPrediction& prediction, ReliabilityMap* map) {
  map->update = prediction.update;
  map->window_index = prediction.window_index;
  map->teacher_version = prediction.teacher_version;
  map->weights_update = prediction.weights_update;
}

}  // namespace

Result<ReliabilityMap> ScoreTeacher(const data::WindowTensors& window,
                                    const TeacherPrediction& prediction, TargetCamera camera,
                                    const reliability::ReliabilityOptions& options,
                                    const at::Device& device) {
  c10::NoGradGuard no_grad;
  const WindowGeometryOnDevice g = TeacherGeometry(window, prediction, camera, device);
  // One read: whether the teacher's outputs can be scored (TeacherOutputsFinite).
  ReliabilityMap map;
  if (TeacherOutputsFinite(g.geometry).item<bool>()) {
    ASSIGN_OR_RETURN(const reliability::TeacherReliability tr,
                     reliability::ComputeTeacherReliability(g.images, g.geometry, options));
    map = ReliabilityMap::FromTeacher(tr);
  } else {
    map = UnusableTeacherMap(g.geometry.depth);
  }
  StampMap(prediction, &map);
  return map;
}

bool ReliabilityGraphsEnabled() { return g_reliability_graphs.Enabled(); }
void SetReliabilityGraphs(bool enabled) { g_reliability_graphs.Set(enabled); }

namespace {

// The shapes and dtypes a graph of TeacherScorer is captured for.
std::vector<int64_t> ShapeKey(const WindowGeometryOnDevice& g) {
  std::vector<int64_t> key;
  for (const at::Tensor* t : {&g.images, &g.geometry.depth, &g.geometry.depth_conf,
                              &g.geometry.extrinsics, &g.geometry.intrinsics}) {
    key.push_back(t->defined() ? t->dim() : -1);
    if (!t->defined()) continue;
    for (const int64_t d : t->sizes()) key.push_back(d);
    key.push_back(static_cast<int64_t>(t->scalar_type()));
  }
  return key;
}

// `t`'s own copy (a graph output is overwritten by the next replay); undefined stays undefined.
at::Tensor Own(const at::Tensor& t) { return t.defined() ? t.clone() : t; }

}  // namespace

// One window shape's scoring as a CUDA graph: the inputs it reads (copied in before each
// replay), the pairs (made once), and its outputs, overwritten by each replay.
struct TeacherScorer::Graph {
  CudaGraph graph;
  WindowGeometryOnDevice in;
  geometry::PairIndex pairs;
  reliability::TeacherReliability teacher;
  at::Tensor stats;  // float64 [6]: TeacherOutputsFinite, then TeacherReliabilityOnDevice::checks

  Status Body(const reliability::ReliabilityOptions& options) {
    ASSIGN_OR_RETURN(reliability::TeacherReliabilityOnDevice out,
                     reliability::ComputeTeacherReliabilityOnDevice(in.images, in.geometry, pairs,
                                                                    options));
    teacher = std::move(out.teacher);
    stats = at::cat({TeacherOutputsFinite(in.geometry).to(at::kDouble).view({1}), out.checks});
    return OkStatus();
  }

  // Captured with `g` (the first window of its shape) as the warm-up's input, in its own tensors.
  static Result<std::unique_ptr<Graph>> Capture(const WindowGeometryOnDevice& g,
                                                const reliability::ReliabilityOptions& options,
                                                const at::Device& device) {
    auto graph = std::make_unique<Graph>();
    graph->in.images = Own(g.images);
    graph->in.geometry.depth = Own(g.geometry.depth);
    graph->in.geometry.depth_conf = Own(g.geometry.depth_conf);
    graph->in.geometry.extrinsics = Own(g.geometry.extrinsics);
    graph->in.geometry.intrinsics = Own(g.geometry.intrinsics);
    graph->pairs = geometry::AllDirectedPairs(g.geometry.depth.size(0));
    graph->pairs.src = graph->pairs.src.to(device);
    graph->pairs.dst = graph->pairs.dst.to(device);
    Graph* self = graph.get();
    RETURN_IF_ERROR(graph->graph.Capture([self, &options]() { return self->Body(options); },
                                         /*warmup=*/2));
    return graph;
  }

  // `g`'s values into the captured inputs.
  Status CopyIn(const WindowGeometryOnDevice& g) {
    try {
      for (auto [into, from] : {std::pair{&in.images, &g.images},
                                {&in.geometry.depth, &g.geometry.depth},
                                {&in.geometry.depth_conf, &g.geometry.depth_conf},
                                {&in.geometry.extrinsics, &g.geometry.extrinsics},
                                {&in.geometry.intrinsics, &g.geometry.intrinsics}}) {
        if (into->defined()) into->copy_(*from);
      }
    } catch (const c10::Error& e) {
      return InternalError(std::string("TeacherScorer: input copy failed: ") +
                           e.what_without_backtrace());
    }
    return OkStatus();
  }
};

TeacherScorer::TeacherScorer(reliability::ReliabilityOptions options, TargetCamera camera,
                             at::Device device, bool graphs, std::string log_name)
    : options_(std::move(options)),
      camera_(camera),
      device_(device),
      graphs_enabled_(graphs && device.is_cuda() && ReliabilityGraphsEnabled()),
      log_name_(std::move(log_name)) {}
TeacherScorer TeacherScorer::ForRun(const AdaptationRun& run, std::string log_name) {
  return TeacherScorer(run.reliability, run.target_camera, run.device, run.cuda_graphs,
                       std::move(log_name));
}
TeacherScorer::~TeacherScorer() = default;
TeacherScorer::TeacherScorer(TeacherScorer&&) noexcept = default;
TeacherScorer& TeacherScorer::operator=(TeacherScorer&&) noexcept = default;

int64_t TeacherScorer::graphs() const {
  int64_t n = 0;
  for (const auto& [key, graph] : graphs_) n += graph != nullptr ? 1 : 0;
  return n;
}

Result<ReliabilityMap> TeacherScorer::Score(const data::WindowTensors& window,
                                            const TeacherPrediction& prediction) {
  ASSIGN_OR_RETURN(Pending pending, Launch(window, prediction, /*copy_checks=*/false));
  return Finish(std::move(pending));
}

Result<TeacherScorer::Pending> TeacherScorer::Launch(const data::WindowTensors& window,
                                                     const TeacherPrediction& prediction,
                                                     bool copy_checks) {
  Pending pending;
  pending.prediction = prediction;
  const auto eager = [&]() -> Result<Pending> {
    ASSIGN_OR_RETURN(pending.map, ScoreTeacher(window, prediction, camera_, options_, device_));
    return std::move(pending);
  };
  if (!graphs_enabled_) return eager();
  c10::NoGradGuard no_grad;
  WindowGeometryOnDevice g = TeacherGeometry(window, prediction, camera_, device_);
  const at::Tensor& depth = g.geometry.depth;
  if (!depth.defined() || depth.dim() != 3 || depth.size(0) < 2) return eager();  // its error
  const std::vector<int64_t> key = ShapeKey(g);
  auto found = graphs_.find(key);
  if (found == graphs_.end()) {
    auto captured = Graph::Capture(g, options_, device_);
    if (!captured.ok()) {
      GetLogger(log_name_)->warn(
          "teacher reliability of {} frames of {}x{}: no CUDA graph ({}); scored eagerly",
          depth.size(0), depth.size(2), depth.size(1), captured.status().message());
    }
    found = graphs_.emplace(key, captured.ok() ? std::move(captured).value() : nullptr).first;
  }
  pending.graph = found->second.get();
  if (pending.graph == nullptr) return eager();
  RETURN_IF_ERROR(pending.graph->CopyIn(g));
  RETURN_IF_ERROR(pending.graph->graph.Replay());
  if (copy_checks) {
    try {
      const at::Tensor& stats = pending.graph->stats;
      pending.host_checks =
          at::empty(stats.sizes(), stats.options().device(at::kCPU).pinned_memory(true));
      pending.host_checks.copy_(stats, /*non_blocking=*/true);
    } catch (const c10::Error& e) {
      return InternalError(std::string("TeacherScorer: checks' copy failed: ") +
                           e.what_without_backtrace());
    }
  }
  return pending;
}

Result<ReliabilityMap> TeacherScorer::Finish(Pending pending) {
  Graph* graph = pending.graph;
  if (graph == nullptr) return std::move(pending.map);
  c10::NoGradGuard no_grad;
  // The one read (or its copy, already waited for).
  const at::Tensor stats =
      pending.host_checks.defined() ? pending.host_checks : graph->stats.cpu();
  const double* v = stats.data_ptr<double>();
  ReliabilityMap map;
  if (v[0] == 0) {
    map = UnusableTeacherMap(graph->in.geometry.depth);
  } else {
    reliability::TeacherReliability t = graph->teacher;
    for (at::Tensor* owned : {&t.pixels, &t.transferred_depth, &t.mask, &t.w_pix, &t.w_pair,
                              &t.h_pair, &t.c_img, &t.exposed_fraction, &t.laplacian_variance}) {
      *owned = Own(*owned);
    }
    RETURN_IF_ERROR(
        reliability::FinishTeacherReliability(std::vector<double>(v + 1, v + 6), &t));
    map = ReliabilityMap::FromTeacher(t);
  }
  StampMap(pending.prediction, &map);
  return map;
}

namespace {
// On by default since measured with its GPU test passing (PERF.md, 2026-12-24, seventh session,
// H100): small, bf16-heads, graphs: 50.3 -> 47.5 ms per update (19.88 -> 21.06 updates/s).
ProcessSwitch g_overlap_teacher{"COLON3R_OVERLAP_TEACHER", /*unset=*/true};
}  // namespace

bool OverlapTeacherEnabled() { return g_overlap_teacher.Enabled(); }
void SetOverlapTeacher(bool enabled) { g_overlap_teacher.Set(enabled); }

Result<TeacherWork> TeacherWork::Launch(const ModelForward& forward, TeacherScorer& scorer,
                                        const data::WindowTensors& window,
                                        const at::Device& device, const TeacherPrediction& ids,
                                        bool overlap) {
  TeacherWork work;
  work.scorer_ = &scorer;
  const bool fork = overlap && device.is_cuda();
  const auto launch = [&]() -> Status {
    ASSIGN_OR_RETURN(const TeacherPrediction prediction,
                     PredictTeacher(forward, window, device, ids.update, ids.window_index,
                                    ids.teacher_version, ids.weights_update));
    ASSIGN_OR_RETURN(TeacherScorer::Pending pending,
                     scorer.Launch(window, prediction, /*copy_checks=*/fork));
    work.pending_.emplace(std::move(pending));
    return OkStatus();
  };
  if (!fork) {
    RETURN_IF_ERROR(launch());
    return work;
  }
  ASSIGN_OR_RETURN(work.work_, ForkedWork::Launch(device, launch));
  return work;
}

Result<ReliabilityMap> TeacherWork::Map() {
  if (!pending_.has_value()) return FailedPreconditionError("TeacherWork::Map: called twice");
  RETURN_IF_ERROR(work_.Join());
  RETURN_IF_ERROR(work_.Wait());
  TeacherScorer::Pending pending = std::move(*pending_);
  pending_.reset();
  return scorer_->Finish(std::move(pending));
}

Status TeacherState::Apply(const training::GateDecision& d, const model::NamedTensors& student) {
  if (d.update != last_update_ + 1) {
    return FailedPreconditionError("teacher decision for update " + std::to_string(d.update) +
                                   ", expected update " + std::to_string(last_update_ + 1));
  }
  const bool moves =
      d.action == training::GateAction::kSync || d.action == training::GateAction::kAccept;
  if (d.teacher_version != version_ + (moves ? 1 : 0)) {
    return FailedPreconditionError("teacher decision for update " + std::to_string(d.update) +
                                   " has teacher_version " + std::to_string(d.teacher_version) +
                                   ", expected " + std::to_string(version_ + (moves ? 1 : 0)));
  }
  if (d.action == training::GateAction::kSync) {
    RETURN_IF_ERROR(training::CopyInto(tensors_, student));
  } else if (d.action == training::GateAction::kAccept) {
    RETURN_IF_ERROR(training::EmaUpdate(tensors_, student, ema_momentum_));
  }
  last_update_ = d.update;
  version_ = d.teacher_version;
  if (moves) weights_update_ = d.update;
  return OkStatus();
}

void TeacherState::Restore(int64_t last_update, int64_t version, int64_t weights_update) {
  last_update_ = last_update;
  version_ = version;
  weights_update_ = weights_update;
}

TeacherPrediction TeacherStamps(int64_t update, int64_t window_index, const TeacherState& state) {
  TeacherPrediction ids;
  ids.update = update;
  ids.window_index = window_index;
  ids.teacher_version = state.version();
  ids.weights_update = state.weights_update();
  return ids;
}

model::NamedTensors CloneTensors(const model::NamedTensors& tensors) {
  model::NamedTensors out;
  out.reserve(tensors.size());
  for (const auto& [k, t] : tensors) out.emplace_back(k, t.detach().clone());
  return out;
}

Result<Teacher> LoadTeacherWithState(const AdaptationRun& run) {
  Teacher teacher;
  if (!run.traits.target) return teacher;
  ASSIGN_OR_RETURN(teacher.model, LoadTeacher(run));
  teacher.state = TeacherState(model::NamedTrainableParameters(*teacher.model), run.gate.ema_momentum);
  return teacher;
}

}  // namespace colon3r::adaptation
