// The teacher side of stage 2 (SERVICES.md §3): the teacher's prediction of a target window, its
// reliability terms (METHOD.md §5, everything but w_seq), and the teacher's weights as a versioned
// state that applies the gate's decisions (Eqs. 3-5). The teacher service runs the first, the
// reliability service the second, the trainer keeps a TeacherState as its shadow of the teacher
// and publishes it; `colon3r adapt` runs all three in one process.
#pragma once

#include <ATen/ATen.h>

#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "colon3r/adaptation/mode.hpp"
#include "colon3r/adaptation/records.hpp"
#include "colon3r/adaptation/run.hpp"
#include "colon3r/core/status.hpp"
#include "colon3r/data/window_tensors.hpp"
#include "colon3r/model/parameter_groups.hpp"
#include "colon3r/model/vggt.hpp"
#include "colon3r/reliability/options.hpp"
#include "colon3r/tensor/torch_compat.hpp"
#include "colon3r/training/gate.hpp"

namespace colon3r::adaptation {

// The teacher's depth, confidence and camera of `window` (no gradient), stamped with the ids.
// Tensors on `device`, contiguous.
Result<TeacherPrediction> PredictTeacher(model::Vggt& teacher, const data::WindowTensors& window,
                                         const at::Device& device, int64_t update,
                                         int64_t window_index, int64_t teacher_version,
                                         int64_t weights_update,
                                         const model::VggtForwardOptions& forward = {});
// The same through `forward` (FrozenForward: eager or a CUDA graph's replay); the prediction's
// tensors are its own copies, valid after the next forward.
Result<TeacherPrediction> PredictTeacher(const ModelForward& forward,
                                         const data::WindowTensors& window,
                                         const at::Device& device, int64_t update,
                                         int64_t window_index, int64_t teacher_version,
                                         int64_t weights_update);

// The teacher-side reliability of `window` from `prediction` (on `device`). The camera is the
// prediction's or, with TargetCamera::kCalibrated, the window's own pinhole calibration. A teacher
// whose depth, camera or focal lengths are not finite and positive gives a map with usable =
// false ("teacher output not finite or not positive"); its student step supervises nothing.
Result<ReliabilityMap> ScoreTeacher(const data::WindowTensors& window,
                                    const TeacherPrediction& prediction, TargetCamera camera,
                                    const reliability::ReliabilityOptions& options,
                                    const at::Device& device);

// Whether run.cuda_graph_training also captures the teacher reliability (TeacherScorer): on
// unless COLON3R_CUDA_GRAPH_RELIABILITY=off / 0.
bool ReliabilityGraphsEnabled();
// Overrides the switch for the process (the GPU test); read by each TeacherScorer it constructs.
void SetReliabilityGraphs(bool enabled);

// ScoreTeacher for one run (its reliability options, target camera and device), with the scoring
// of each window shape captured as one CUDA graph when `graphs` (and the device is CUDA): its
// ~390 eager operators, their launch gaps and 4 device reads become one replay and one read of
// the checks. The maps are those of ScoreTeacher (to float rounding: the same kernels) and own
// their tensors (copies of the graph's outputs, valid after the next Score). A shape whose
// capture fails is logged (warning, logger `log_name`) and scored eagerly from then on. The graph
// keeps the reliability's working set of its shape (the pixel terms of P = S(S-1) pairs).
class TeacherScorer {
 public:
  TeacherScorer(reliability::ReliabilityOptions options, TargetCamera camera, at::Device device,
                bool graphs, std::string log_name);
  // The run's options, camera and device, with graphs under run.cuda_graph_training.
  static TeacherScorer ForRun(const AdaptationRun& run, std::string log_name);
  ~TeacherScorer();
  TeacherScorer(TeacherScorer&&) noexcept;
  TeacherScorer& operator=(TeacherScorer&&) noexcept;

  Result<ReliabilityMap> Score(const data::WindowTensors& window,
                               const TeacherPrediction& prediction);
  // How many window shapes are scored by a captured graph (0: all eager).
  int64_t graphs() const;

  // Score in two halves, so that other device work can be queued between them (TeacherWork).
  // Launch queues a graphed shape's scoring on the current stream and returns without waiting
  // for the device; with `copy_checks` its checks are also copied to pinned host memory, which
  // the caller must let finish (ForkedWork::Wait) before Finish. Any other shape it scores in
  // full. Finish builds the map on the current stream, which must by then be ordered after the
  // launch (the same stream, or ForkedWork::Join). Score is Finish(Launch(.., false)).
  struct Graph;
  struct Pending {
    ReliabilityMap map;       // the result, when `graph` is null
    Graph* graph = nullptr;   // the replayed graph, whose outputs Finish copies
    at::Tensor host_checks;   // with copy_checks: the checks' pinned copy (else read in Finish)
    TeacherPrediction prediction;  // its ids stamp the map
  };
  Result<Pending> Launch(const data::WindowTensors& window, const TeacherPrediction& prediction,
                         bool copy_checks);
  Result<ReliabilityMap> Finish(Pending pending);

 private:
  reliability::ReliabilityOptions options_;
  TargetCamera camera_;
  at::Device device_;
  bool graphs_enabled_;
  std::string log_name_;
  std::map<std::vector<int64_t>, std::unique_ptr<Graph>> graphs_;  // null: capture failed
};

// Whether colon3r adapt overlaps the teacher with the student's source terms on a CUDA device
// (TeacherWork): on unless COLON3R_OVERLAP_TEACHER=off / 0.
bool OverlapTeacherEnabled();
// Overrides the switch for the process (the GPU test and the bench's A/B).
void SetOverlapTeacher(bool enabled);

// The teacher's part of update k in one process: PredictTeacher through `forward`, then
// `scorer`'s map of it. With `overlap` on a CUDA device it is queued on the fork stream
// (ForkedWork), after the current stream's work so far (the last update's EMA step, which this
// teacher must see), and Launch returns without waiting for it, so that what the caller queues
// next (the student's source terms, which do not need the map) runs on the device beside it.
// Map() then makes the current stream wait for it, waits on the host for its checks alone and
// builds the map. Lockstep either way: the teacher of update k and the same kernels, so the same
// map as in turn. Without `overlap` Launch does it all on the current stream. `ids` carries the
// prediction's stamps (update, window, teacher version, weights' update; its tensors unread).
// Map() once.
class TeacherWork {
 public:
  static Result<TeacherWork> Launch(const ModelForward& forward, TeacherScorer& scorer,
                                    const data::WindowTensors& window, const at::Device& device,
                                    const TeacherPrediction& ids, bool overlap);
  Result<ReliabilityMap> Map();

 private:
  TeacherScorer* scorer_ = nullptr;
  std::optional<TeacherScorer::Pending> pending_;
  ForkedWork work_;
};

// The teacher's trainable tensors (LoRA + heads) and their version. `tensors` are the tensors the
// state updates in place: a teacher model's own parameters, or a shadow copy.
class TeacherState {
 public:
  TeacherState() = default;
  TeacherState(model::NamedTensors tensors, double ema_momentum)
      : tensors_(std::move(tensors)), ema_momentum_(ema_momentum) {}

  // Applies decision k (which must be last_update() + 1): kSync copies `student`, kAccept takes
  // the EMA step of Eq. 5 with mu, kHold / kReject leave the tensors. The version becomes the
  // decision's teacher_version; weights_update() becomes k where the tensors changed.
  // FailedPrecondition for a decision out of order or whose version is not the expected one.
  Status Apply(const training::GateDecision& decision, const model::NamedTensors& student);
  // A restored teacher (tensors already loaded): last decided update, version, weights' update.
  void Restore(int64_t last_update, int64_t version, int64_t weights_update);

  const model::NamedTensors& tensors() const { return tensors_; }
  int64_t version() const { return version_; }
  int64_t weights_update() const { return weights_update_; }
  int64_t last_update() const { return last_update_; }

 private:
  model::NamedTensors tensors_;
  double ema_momentum_ = 0;
  int64_t version_ = 0, weights_update_ = 0, last_update_ = 0;
};

// The stamps of update k's teacher prediction of target window `window_index` by `state`'s
// teacher (TeacherWork::Launch's `ids`; no tensors).
TeacherPrediction TeacherStamps(int64_t update, int64_t window_index, const TeacherState& state);

// Detached clones of `tensors` (a shadow teacher from the student's initial trainable tensors).
model::NamedTensors CloneTensors(const model::NamedTensors& tensors);

// The single process's teacher: the model of LoadTeacher and the TeacherState over its own
// trainable tensors (mu = the gate's EMA momentum). Without target terms (source-only) a null
// model and an empty state.
struct Teacher {
  std::shared_ptr<model::Vggt> model;
  TeacherState state;
};
Result<Teacher> LoadTeacherWithState(const AdaptationRun& run);

}  // namespace colon3r::adaptation
