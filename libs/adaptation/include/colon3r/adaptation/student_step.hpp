// The student side of stage 2: one update k of Eq. 2 with the gradient routing of Eq. 4,
//   L_k = (1/M_s) sum_v L_src^(v) + lambda_t(k) (L_cv + lambda_anc L_anc),
// the source terms differentiated w.r.t. {LoRA, cam, depth, point}, the target terms w.r.t.
// {LoRA, depth} only, one AdamW step, then the gate's statistics S_k and the post-update
// Delta_scale. It owns the student, its optimiser and the frozen reference Theta_0 (with a bounded
// cache of reference depths). The teacher's part arrives as a ReliabilityMap (teacher.hpp), so the
// same step runs in `colon3r adapt` and in the student service.
#pragma once

#include <ATen/ATen.h>

#include <cstdint>
#include <functional>
#include <list>
#include <map>
#include <memory>
#include <string>
#include <unordered_map>
#include <utility>
#include <vector>

#include "colon3r/adaptation/checkpointer.hpp"
#include "colon3r/adaptation/records.hpp"
#include "colon3r/adaptation/source_graph.hpp"
#include "colon3r/adaptation/run.hpp"
#include "colon3r/core/status.hpp"
#include "colon3r/data/window_tensors.hpp"
#include "colon3r/model/parameter_groups.hpp"
#include "colon3r/model/vggt.hpp"
#include "colon3r/model/vggt_training_graph.hpp"
#include "colon3r/tensor/deferred_reads.hpp"
#include "colon3r/training/adamw.hpp"

namespace colon3r::adaptation {

class DataParallel;

// Reference (Theta_0) depths of target windows, computed once per window while it stays among the
// `capacity` most recently used. Values do not depend on the capacity (a window that fell out is
// predicted again, deterministically).
class ReferenceCache {
 public:
  ReferenceCache(std::shared_ptr<model::Vggt> reference, at::Device device, int64_t capacity,
                 model::VggtForwardOptions forward = {});
  Result<at::Tensor> Depth(int64_t window_index, const data::WindowTensors& window);
  int64_t size() const { return static_cast<int64_t>(order_.size()); }
  int64_t capacity() const { return capacity_; }
  int64_t misses() const { return misses_; }

 private:
  std::shared_ptr<model::Vggt> reference_;
  at::Device device_;
  model::VggtForwardOptions forward_;
  int64_t capacity_, misses_ = 0;
  std::list<int64_t> order_;  // most recent first
  std::unordered_map<int64_t, std::pair<at::Tensor, std::list<int64_t>::iterator>> depth_;
};

// Windows' tensors on the training device, uploaded once and reused while the host window is the
// same tensors, unchanged (each tensor held and its version counter compared: no stale copy of a
// window that was replaced or edited in place), most recently used first within
// `capacity_bytes`. Every update's M_s + 1 windows otherwise cost a pinned-memory copy on the host
// (~40 MB for `small`) and an upload each. On the CPU, the window itself.
class DeviceWindowCache {
 public:
  static constexpr int64_t kDefaultBytes = int64_t{512} << 20;
  explicit DeviceWindowCache(at::Device device, int64_t capacity_bytes = kDefaultBytes)
      : device_(device), capacity_bytes_(capacity_bytes) {}
  data::WindowTensors On(const data::WindowTensors& window);
  int64_t hits() const { return hits_; }
  int64_t misses() const { return misses_; }
  int64_t bytes() const { return bytes_; }
  int64_t size() const { return static_cast<int64_t>(order_.size()); }

 private:
  struct Entry {
    std::vector<at::Tensor> host;  // held: the key's TensorImpl cannot be freed and reused
    data::WindowTensors device;
    std::vector<int64_t> versions;
    int64_t bytes = 0;
    std::list<const void*>::iterator position;
  };
  at::Device device_;
  int64_t capacity_bytes_, bytes_ = 0, hits_ = 0, misses_ = 0;
  std::list<const void*> order_;  // keys (the host images' TensorImpl), most recent first
  std::unordered_map<const void*, Entry> entries_;
};

// The inputs of update k.
struct StudentInputs {
  int64_t update = 0;
  std::vector<const data::WindowTensors*> source;  // M_s labeled windows
  std::vector<int64_t> source_indices;
  const data::WindowTensors* target = nullptr;  // null in source-only mode
  int64_t target_index = -1;
  const ReliabilityMap* reliability = nullptr;  // the teacher side of `target`
  // Instead of `reliability`: called once, when the target terms need the map, after the source
  // terms are queued (a teacher still running beside them: TeacherWork::Map).
  std::function<Result<const ReliabilityMap*>()> reliability_later;
};

class StudentTrainer {
 public:
  // Theta_0 + the run's fresh LoRA, frozen but for LoRA + heads, in train mode on run.device,
  // AdamW over the trainable tensors, and (with target terms) the reference.
  static Result<std::unique_ptr<StudentTrainer>> Create(const AdaptationRun& run);

  // One update (see the file comment). InvalidArgument when the inputs do not match the mode
  // (target or reliability missing, a map of another window or update). With a data-parallel
  // group of several ranks, this rank computes only its microbatches (data_parallel.hpp) and the
  // gradients are summed over the ranks before the step; a rank other than 0 is given no target
  // (inputs.target null) and its returned statistics are its own partial ones (rank 0's are the
  // update's). Unavailable when a peer rank is lost.
  Result<GateStats> Step(const StudentInputs& inputs);

  // Shares every Step with the ranks of `dp` (not owned; null = alone, the default).
  void SetDataParallel(DataParallel* dp) { dp_ = dp; }

  // "student.<name>" for every parameter and "adam.<...>" for the optimiser state.
  std::vector<std::pair<std::string, at::Tensor>> StateTensors() const;
  // Restores StateTensors() from a state file's tensors.
  Status Restore(const std::map<std::string, at::Tensor>& tensors, const std::string& file);
  // The final weights: LoRA merged into the base (the student is merged in place: call last).
  Status SaveMergedWeights(const std::string& path,
                           const std::map<std::string, std::string>& metadata);

  const model::NamedTensors& trainable() const { return trainable_; }
  model::Vggt& student() { return *student_; }
  const ReferenceCache* reference_cache() const { return reference_.get(); }
  const DeviceWindowCache& window_cache() const { return *windows_; }
  // How many source-term shapes replay as a graph (SourceObjectiveGraph; 0 without
  // run.cuda_graph_training, or where every capture failed and the terms run eager).
  int64_t source_graphs() const;
  // The device window cache's budget (DeviceWindowCache::kDefaultBytes; 0: upload every time,
  // for windows that are new tensors every update). Empties the cache.
  void SetWindowCacheBytes(int64_t bytes) {
    windows_ = std::make_unique<DeviceWindowCache>(run_.device, bytes);
  }

 private:
  explicit StudentTrainer(const AdaptationRun& run) : run_(run) {}
  // The source terms of this rank's windows `owned` (of M_s = ms in all): gradients, s.l_src.
  Status AccumulateSourceTerms(const std::vector<const data::WindowTensors*>& owned, int64_t ms,
                               GateStats& s);
  // The source graph of `pass`'s shape, captured at its first use; null when the source losses
  // stay eager (no graphs, COLON3R_CUDA_GRAPH_SOURCE_LOSSES off, a one-window pass of a run with
  // target terms: see the definition, or a failed capture, logged).
  SourceObjectiveGraph* SourceGraphFor(const std::vector<const data::WindowTensors*>& pass);
  // Data-parallel: the source gradients and s.l_src summed over the ranks.
  Status SumSourceOverRanks(GateStats& s);
  // InvalidArgument unless `in` has a target window and the teacher map of that window and update.
  Status CheckTargetInputs(const StudentInputs& in) const;
  // Step's work: fills `s`, its device-side statistics left in reads_ (Step reads them once).
  Status StepInto(const StudentInputs& in, GateStats& s);
  // The target terms of `in` (checked), the step and the gate's Delta_scale; completes `s`.
  Status TargetTermsAndStep(const StudentInputs& in, GateStats& s);
  // The student's forward of images [B,S,3,H,W]: Vggt::Forward, or with run.cuda_graph_training
  // a replay of the CUDA graphs of that shape (captured at its first use; model::
  // VggtTrainingGraph).
  Result<model::VggtOutput> StudentForward(const at::Tensor& images);
  // Float32 copies of the trainable tensors' gradients, in grouped_ order (undefined where none).
  std::vector<at::Tensor> GradCopies() const;
  // adam_->Step, recording the LoRA parameters' change and LoRA's weight change in s.gradients.
  void StepAndMeasureLora(GateStats& s);
  // Every trainable tensor's gradient (zeros where none), in grouped_ order; and the reverse.
  std::vector<at::Tensor> DefinedGrads() const;
  void SetGrads(const std::vector<at::Tensor>& grads);
  // Data-parallel: the target terms' gradient (of `l_tgt` on the owner, zeros elsewhere) summed
  // over the ranks and added to the source gradient; its norms in target_norms_.
  Result<std::vector<at::Tensor>> ShareTargetGradient(const at::Tensor* l_tgt);

  const AdaptationRun& run_;
  std::shared_ptr<model::Vggt> student_;
  model::NamedTensors trainable_;
  std::vector<at::Tensor> source_branch_, target_branch_;
  // Gradient routing (GateStats::gradients): each trainable tensor's group, the LoRA tensors, and
  // the adapters grouped by shape: (their lora_A's, their lora_B's).
  std::vector<std::pair<model::ParameterGroup, at::Tensor>> grouped_;
  std::vector<at::Tensor> lora_;
  std::vector<std::pair<std::vector<at::Tensor>, std::vector<at::Tensor>>> adapter_groups_;
  DataParallel* dp_ = nullptr;
  GradientNorms target_norms_;
  std::unique_ptr<training::AdamW> adam_;
  std::unique_ptr<ReferenceCache> reference_;
  std::unique_ptr<DeviceWindowCache> windows_;
  ModelForward forward_;  // StudentForward, for Predict / SourceLossesBatched
  std::map<std::vector<int64_t>, std::unique_ptr<model::VggtTrainingGraph>> graphs_;
  // With run.cuda_graph_training the source terms of each batch shape as one graph
  // (SourceObjectiveGraph::KeyOf; null: its capture failed, the shape's terms stay eager).
  std::map<std::vector<int64_t>, std::unique_ptr<SourceObjectiveGraph>> source_graphs_;
  // The update's statistics (losses, gradient norms, S_k, LoRA's change), read to the host in
  // one device read at the end of Step instead of one each along the way.
  DeferredReads reads_;
};

}  // namespace colon3r::adaptation
