#include "colon3r/adaptation/student_step.hpp"

#include "colon3r/adaptation/trainer_state.hpp"

#include "colon3r/adaptation/data_parallel.hpp"

#include <ATen/record_function.h>
#include <c10/core/GradMode.h>
#include <c10/util/Exception.h>

#include <array>
#include <cmath>
#include <limits>
#include <map>
#include <memory>
#include <utility>
#include <vector>

#include "colon3r/core/check.hpp"
#include "colon3r/core/logging.hpp"
#include "colon3r/core/safetensors.hpp"  // ShapeString
#include "colon3r/geometry/cross_view.hpp"
#include "colon3r/model/checkpoint.hpp"
#include "colon3r/model/lora.hpp"
#include "colon3r/reliability/reliability.hpp"
#include "colon3r/tensor/upload.hpp"
#include "colon3r/training/target_losses.hpp"

namespace colon3r::adaptation {

ReferenceCache::ReferenceCache(std::shared_ptr<model::Vggt> reference, at::Device device,
                               int64_t capacity, model::VggtForwardOptions forward)
    : reference_(std::move(reference)),
      device_(device),
      forward_(std::move(forward)),
      capacity_(std::max<int64_t>(1, capacity)) {}

Result<at::Tensor> ReferenceCache::Depth(int64_t index, const data::WindowTensors& window) {
  auto it = depth_.find(index);
  if (it != depth_.end()) {
    order_.splice(order_.begin(), order_, it->second.second);
    return it->second.first;
  }
  ++misses_;
  at::Tensor depth;
  {
    c10::NoGradGuard no_grad;
    ASSIGN_OR_RETURN(Prediction rp, Predict(*reference_, window, device_, forward_));
    depth = rp.depth;
  }
  if (static_cast<int64_t>(order_.size()) >= capacity_) {
    depth_.erase(order_.back());
    order_.pop_back();
  }
  order_.push_front(index);
  depth_.emplace(index, std::make_pair(depth, order_.begin()));
  return depth;
}

namespace {

// The tensor fields of a window (one list for the cache's comparison and its upload).
template <typename Window>
auto FieldsOf(Window& w) {
  return std::array{&w.images, &w.depth, &w.valid, &w.extrinsics, &w.world_points, &w.intrinsics};
}

std::vector<at::Tensor> TensorsOf(const data::WindowTensors& w) {
  std::vector<at::Tensor> out;
  for (const at::Tensor* t : FieldsOf(w)) out.push_back(*t);
  return out;
}

std::vector<int64_t> VersionsOf(const std::vector<at::Tensor>& tensors) {
  std::vector<int64_t> out;
  for (const at::Tensor& t : tensors) out.push_back(t.defined() ? t._version() : -1);
  return out;
}

bool SameTensors(const std::vector<at::Tensor>& a, const std::vector<at::Tensor>& b) {
  for (size_t i = 0; i < a.size(); ++i) {
    if (a[i].defined() != b[i].defined() || (a[i].defined() && !a[i].is_same(b[i]))) return false;
  }
  return true;
}

}  // namespace

data::WindowTensors DeviceWindowCache::On(const data::WindowTensors& window) {
  if (!device_.is_cuda() || !window.images.defined() || !window.images.is_cpu()) return window;
  const void* key = window.images.unsafeGetTensorImpl();
  const std::vector<at::Tensor> tensors = TensorsOf(window);
  auto it = entries_.find(key);
  if (it != entries_.end()) {
    if (SameTensors(it->second.host, tensors) &&
        it->second.versions == VersionsOf(tensors)) {
      ++hits_;
      order_.splice(order_.begin(), order_, it->second.position);
      data::WindowTensors out = it->second.device;
      out.sequence = window.sequence;  // the caller's names, not the first caller's
      out.start = window.start;
      return out;
    }
    bytes_ -= it->second.bytes;
    order_.erase(it->second.position);
    entries_.erase(it);
  }
  ++misses_;
  Entry e;
  e.host = tensors;
  e.versions = VersionsOf(tensors);
  e.device = window;
  for (at::Tensor* t : FieldsOf(e.device)) {
    *t = UploadAsync(*t, device_);
    if (t->defined()) e.bytes += static_cast<int64_t>(t->nbytes());
  }
  const data::WindowTensors out = e.device;
  if (e.bytes > capacity_bytes_) return out;  // used once, not kept
  while (bytes_ + e.bytes > capacity_bytes_ && !order_.empty()) {
    auto last = entries_.find(order_.back());
    bytes_ -= last->second.bytes;
    entries_.erase(last);
    order_.pop_back();
  }
  order_.push_front(key);
  e.position = order_.begin();
  bytes_ += e.bytes;
  entries_.emplace(key, std::move(e));
  return out;
}

namespace {

model::NamedTensors AllParameters(const model::Vggt& m) {
  model::NamedTensors out;
  for (const auto& item : m.named_parameters(/*recurse=*/true)) {
    out.emplace_back(item.key(), item.value());
  }
  return out;
}

// The loss weights of the mode's Table II row, from the combined reliability (on the device).
at::Tensor ModeWeights(const ModeTraits& traits, const reliability::TeacherReliability& tr,
                       const reliability::DeviceCombination& combination) {
  c10::NoGradGuard no_grad;
  if (traits.w_pix) return combination.weights;
  at::Tensor w = tr.mask.to(tr.transferred_depth.scalar_type());
  if (traits.w_pair) w = w * tr.w_pair.view({-1, 1, 1});
  if (traits.w_seq) w = w * combination.w_seq;
  return w;
}

// The target's reliability and loss weights from the teacher's map and the student's (detached)
// depth, without a device read: `combined` (C_geo, rho_n, the reasons) is finished from
// `combination.stats` once the step reads them. An unusable map gives the invalid-teacher
// fallback: every weight 0, every pair present, so that the loss stays connected to the graph,
// no combination, and `combined` at once.
struct TargetWeights {
  reliability::TeacherReliability teacher;
  reliability::DeviceCombination combination;  // stats undefined: no map to combine with
  reliability::Reliability combined;
  at::Tensor w;
};

Result<TargetWeights> WeightsOfMap(const ReliabilityMap& map, const at::Tensor& student_depth,
                                   const ModeTraits& traits,
                                   const reliability::ReliabilityOptions& options) {
  TargetWeights out;
  if (map.usable) {
    out.teacher = map.ToTeacher();
    ASSIGN_OR_RETURN(out.combination,
                     reliability::CombineOnDevice(out.teacher, student_depth, options));
    out.w = ModeWeights(traits, out.teacher, out.combination);
    return out;
  }
  const int64_t frames = map.frames;
  const at::TensorOptions opts = student_depth.options().requires_grad(false);
  out.teacher.pairs = geometry::AllDirectedPairs(frames);
  const int64_t pairs = frames * (frames - 1);
  out.teacher.pixels = at::zeros({pairs, map.height, map.width, 2}, opts);
  out.teacher.transferred_depth = at::zeros({pairs, map.height, map.width}, opts);
  out.teacher.mask = at::zeros({pairs, map.height, map.width}, opts.dtype(at::kBool));
  out.w = at::zeros({pairs, map.height, map.width}, opts);
  out.combined.w_seq = false;
  out.combined.rho_n = std::numeric_limits<double>::quiet_NaN();
  out.combined.reason = map.unusable_reason;
  return out;
}

// s.w_seq, s.rho_n and the reason from the combination's statistics at the reads' Read().
void SequenceGateLater(DeferredReads& reads, GateStats* s, const TargetWeights& weights,
                       const reliability::ReliabilityOptions& options) {
  if (!weights.combination.stats.defined()) {
    s->w_seq = weights.combined.w_seq;
    s->rho_n = weights.combined.rho_n;
    s->w_seq_reason = weights.combined.reason;
    return;
  }
  auto stats = std::make_shared<std::vector<double>>(
      static_cast<size_t>(weights.combination.stats.numel()));
  std::vector<double*> dests;
  for (double& v : *stats) dests.push_back(&v);
  reads.Sets(dests, weights.combination.stats);
  reads.Then([s, stats, teacher = weights.teacher, combination = weights.combination, options] {
    Result<reliability::Reliability> r =
        reliability::FinishCombination(teacher, combination, *stats, options);
    COLON3R_CHECK(r.ok()) << r.status().ToString();  // the statistics are the combination's
    s->w_seq = r->w_seq;
    s->rho_n = r->rho_n;
    s->w_seq_reason = r->reason;
  });
}

// The routing record's slot of a group (lora, camera, depth, point), or -1 for a from-scratch
// aggregator (not a group of the record).
int SlotOf(model::ParameterGroup group) {
  switch (group) {
    case model::ParameterGroup::kLora: return 0;
    case model::ParameterGroup::kCameraHead: return 1;
    case model::ParameterGroup::kDepthHead: return 2;
    case model::ParameterGroup::kPointHead: return 3;
    default: return -1;
  }
}

// Each tensor's squared L2 norm, in float64, as one tensor [n]: one multi-tensor norm over the
// list (in the tensors' own precision, the float32 gradients' relative error ~1e-6, far below
// what the record is read for) instead of four operators per tensor.
at::Tensor SquaredNorms(at::TensorList tensors) {
  return at::stack(at::_foreach_norm(tensors)).to(at::kDouble).square();
}

// Sum of squared gradient entries per group, as one tensor [4] (lora, camera, depth, point), so
// that reading it costs one device synchronisation. With `subtract` (float32 copies of earlier
// gradients, in grouped order), of the gradients' change since them. Multi-tensor operators
// throughout: ~10 operators per call instead of ~5 per trainable tensor (~1,400 per update of
// the `small` preset).
at::Tensor GroupSquares(const std::vector<std::pair<model::ParameterGroup, at::Tensor>>& grouped,
                        const std::vector<at::Tensor>* subtract = nullptr) {
  c10::NoGradGuard no_grad;
  std::vector<at::Tensor> grads, earlier, changed;
  std::vector<int64_t> slots, changed_slots;
  for (size_t i = 0; i < grouped.size(); ++i) {
    const at::Tensor& g = grouped[i].second.grad();
    const int slot = SlotOf(grouped[i].first);
    if (!g.defined() || slot < 0) continue;
    if (subtract != nullptr && (*subtract)[i].defined()) {
      changed.push_back(g);
      earlier.push_back((*subtract)[i]);
      changed_slots.push_back(slot);
    } else {
      grads.push_back(g);
      slots.push_back(slot);
    }
  }
  if (!changed.empty()) {
    std::vector<at::Tensor> differences = at::_foreach_sub(changed, earlier);
    differences.insert(differences.end(), grads.begin(), grads.end());
    grads = std::move(differences);
    slots.insert(slots.begin(), changed_slots.begin(), changed_slots.end());
  }
  if (grads.empty()) return at::zeros({4}, at::kDouble);
  const at::Tensor sq = SquaredNorms(grads);
  const at::Tensor index = UploadAsync(at::tensor(slots, at::kLong), sq.device());
  return at::zeros({4}, sq.options()).index_add_(0, index, sq);
}

// Copies of a list in its own dtype (one multi-tensor operator): the gradients or weights to
// compare with after a step. x * 1 is exact, signed zeros included.
std::vector<at::Tensor> CopiesOf(at::TensorList tensors) {
  c10::NoGradGuard no_grad;
  return at::_foreach_mul(tensors, 1.0);
}

GradientNorms NormsOf(const at::Tensor& device_squares) {
  const at::Tensor squares = device_squares.cpu();
  const double* v = squares.data_ptr<double>();
  return {std::sqrt(v[0]), std::sqrt(v[1]), std::sqrt(v[2]), std::sqrt(v[3])};
}

// The norms of GroupSquares' [4] squares into `norms` at the reads' Read().
void NormsLater(DeferredReads& reads, GradientNorms* norms, const at::Tensor& squares) {
  reads.Sqrts({&norms->lora, &norms->camera, &norms->depth, &norms->point}, squares);
}

// *dest = t at Read(); 0 now for an undefined `t` (Item's convention).
void SetLater(DeferredReads& reads, double* dest, const at::Tensor& t) {
  if (t.defined()) {
    reads.Set(dest, t);
  } else {
    *dest = 0;
  }
}

}  // namespace

Result<std::unique_ptr<StudentTrainer>> StudentTrainer::Create(const AdaptationRun& run) {
  std::unique_ptr<StudentTrainer> t(new StudentTrainer(run));
  if (run.forward.autocast_dpt_heads) {
    // Measured, not assumed (GPU test CudaTrainingGraph.Bf16HeadsGradientsStayNear...): the
    // whole gradient passes its bound, four tensors of the coarse fusion blocks do not.
    GetLogger("student")->warn(
        "run.precision bf16-heads: the DPT heads' coarse fusion blocks (scratch.refinenet3 / "
        "refinenet4) get gradients 13-31 % off float32 where VGGT's own bf16 (run.precision "
        "bf16) is 3-5 % off: a speed option, not VGGT's numerics (README, configuration)");
  }
  ASSIGN_OR_RETURN(t->student_, model::LoadVggt(run.init, at::kFloat, run.model_config));
  RETURN_IF_ERROR(model::ApplyLora(*t->student_, run.lora, run.config.seed()));
  RETURN_IF_ERROR(model::FreezeForAdaptation(*t->student_));
  t->student_->to(run.device);
  t->student_->train();
  t->trainable_ = model::NamedTrainableParameters(*t->student_);
  t->source_branch_ = model::TrainableParameters(*t->student_);
  t->target_branch_ = model::TargetBranchParameters(*t->student_);
  t->adam_ = std::make_unique<training::AdamW>(t->trainable_, run.adam);
  std::map<std::string, at::Tensor> lora_a;
  for (const auto& [key, p] : t->trainable_) {
    t->grouped_.emplace_back(model::ParameterGroupOf(key), p);
    const std::string a = ".lora_A";
    if (key.size() > a.size() && key.compare(key.size() - a.size(), a.size(), a) == 0) {
      lora_a[key.substr(0, key.size() - a.size())] = p;
    }
  }
  // The adapters grouped by shape, for ||scale B A|| batched per shape (StepAndMeasureLora).
  std::map<std::vector<int64_t>, size_t> group_of_shape;
  for (const auto& [key, p] : t->trainable_) {
    const std::string b = ".lora_B";
    if (key.size() > b.size() && key.compare(key.size() - b.size(), b.size(), b) == 0) {
      auto it = lora_a.find(key.substr(0, key.size() - b.size()));
      if (it == lora_a.end()) continue;
      std::vector<int64_t> shape = it->second.sizes().vec();
      for (const int64_t d : p.sizes()) shape.push_back(d);
      const auto [g, added] = group_of_shape.emplace(shape, t->adapter_groups_.size());
      if (added) t->adapter_groups_.emplace_back();
      t->adapter_groups_[g->second].first.push_back(it->second);
      t->adapter_groups_[g->second].second.push_back(p);
    }
  }
  for (const auto& [group, p] : t->grouped_) {
    if (group == model::ParameterGroup::kLora) t->lora_.push_back(p);
  }
  StudentTrainer* self = t.get();
  t->forward_ = [self](const at::Tensor& images) { return self->StudentForward(images); };
  t->windows_ = std::make_unique<DeviceWindowCache>(run.device);
  if (run.traits.target) {
    ASSIGN_OR_RETURN(std::shared_ptr<model::Vggt> reference, LoadReference(run));
    t->reference_ = std::make_unique<ReferenceCache>(
        std::move(reference), run.device, run.config.adaptation().reference_cache_windows(),
        run.forward);
  }
  return t;
}

Result<GateStats> StudentTrainer::Step(const StudentInputs& in) {
  GateStats s;
  reads_.Clear();
  const Status done = StepInto(in, s);
  if (!done.ok()) {
    reads_.Clear();
    return done;
  }
  // Named ranges of the step (colon3r::*) for a Kineto trace (tools/gpu/trace_summary.py's idle
  // table); inactive, each costs a branch.
  RECORD_USER_SCOPE("colon3r::step_read");
  reads_.Read();
  s.loss += s.l_src;  // L_src + L_tgt (the target part added into s.loss by the reads)
  return s;
}

Status StudentTrainer::StepInto(const StudentInputs& in, GateStats& s) {
  const int64_t k = in.update;
  const int64_t ms = static_cast<int64_t>(in.source.size());
  if (ms != run_.source_microbatches || in.source_indices.size() != in.source.size()) {
    return InvalidArgumentError("update " + std::to_string(k) + ": " + std::to_string(ms) +
                                " source windows, expected adaptation.source_microbatches = " +
                                std::to_string(run_.source_microbatches));
  }
  s.update = k;
  s.lr = run_.LearningRate(k);
  s.lambda_t = run_.LambdaT(k);
  s.source_windows = in.source_indices;
  adam_->ZeroGrad();
  // Source terms: (1/M_s) sum_v L_src^(v) -> {LoRA, cam, depth, point}.
  const bool shared = dp_ != nullptr && dp_->ranks() > 1;
  std::vector<data::WindowTensors> on_device;  // this rank's windows on the device (cached)
  for (int64_t v = 0; v < ms; ++v) {
    if (!shared || dp_->OwnsSource(v)) on_device.push_back(windows_->On(*in.source[v]));
  }  // else another rank's
  std::vector<const data::WindowTensors*> owned;
  for (const data::WindowTensors& w : on_device) owned.push_back(&w);
  RETURN_IF_ERROR(AccumulateSourceTerms(owned, ms, s));
  if (shared) RETURN_IF_ERROR(SumSourceOverRanks(s));
  s.gradients.measured = true;
  NormsLater(reads_, &s.gradients.source, GroupSquares(grouped_));
  if (run_.traits.target && shared && !dp_->OwnsTarget()) {
    // The target microbatch is rank 0's: take its gradient (this rank adds zeros), then step.
    ASSIGN_OR_RETURN(std::vector<at::Tensor> target, ShareTargetGradient(nullptr));
    (void)target;
  } else if (run_.traits.target) {
    if (in.reliability == nullptr && in.reliability_later) {
      StudentInputs resolved = in;
      ASSIGN_OR_RETURN(resolved.reliability, in.reliability_later());
      RETURN_IF_ERROR(CheckTargetInputs(resolved));
      return TargetTermsAndStep(resolved, s);
    }
    RETURN_IF_ERROR(CheckTargetInputs(in));
    return TargetTermsAndStep(in, s);
  }
  StepAndMeasureLora(s);
  return OkStatus();
}

// The target part of an update: the teacher's map of in.target against the student's depth, the
// cross-view and anchor losses into the target branch's gradients, the step, and the gate's
// Delta_scale on the same window after it.
Status StudentTrainer::TargetTermsAndStep(const StudentInputs& in, GateStats& s) {
  const ReliabilityMap& map = *in.reliability;
  s.target = true;
  s.target_window = in.target_index;
  s.teacher_version_used = map.teacher_version;
  s.weights_update_used = map.weights_update;
  const data::WindowTensors tw = windows_->On(*in.target);
  at::Tensor ref_depth;
  Prediction sp;
  {
    RECORD_USER_SCOPE("colon3r::target_forward");
    ASSIGN_OR_RETURN(ref_depth, reference_->Depth(in.target_index, tw));
    ASSIGN_OR_RETURN(sp, Predict(forward_, tw, run_.device));
  }
  RECORD_USER_SCOPE("colon3r::target_losses");
  ASSIGN_OR_RETURN(const TargetWeights weights,
                   WeightsOfMap(map, sp.depth.detach(), run_.traits, run_.reliability));
  reads_.Set(&s.s_k, weights.w.mean());
  geometry::CrossViewTransfer transfer;
  transfer.pairs = weights.teacher.pairs;
  transfer.pixels = weights.teacher.pixels;
  transfer.depth = weights.teacher.transferred_depth;
  transfer.valid = weights.teacher.mask;
  ASSIGN_OR_RETURN(training::CrossViewLoss cv,
                   training::ComputeCrossViewLoss(sp.depth, transfer, weights.w,
                                                  training::InputChecks::kShapesOnly));
  ASSIGN_OR_RETURN(at::Tensor l_anc, training::ComputeAnchorLoss(sp.depth, ref_depth, {}));
  const at::Tensor l_tgt =
      s.lambda_t * (cv.loss + run_.config.adaptation().lambda_anc() * l_anc);
  if (dp_ != nullptr && dp_->ranks() > 1) {
    // The target gradient alone (the grads cleared first), shared with the other ranks, then
    // added to the source sum: the same float32 addition as the single-rank path below.
    ASSIGN_OR_RETURN(const std::vector<at::Tensor> target, ShareTargetGradient(&l_tgt));
    s.gradients.target = target_norms_;
    (void)target;
  } else {
    // The target part = total - source: the source gradients copied first (one operator).
    const std::vector<at::Tensor> source_grads = GradCopies();
    RECORD_USER_SCOPE("colon3r::target_backward");
    RETURN_IF_ERROR(model::AccumulateGradients(l_tgt, target_branch_));
    NormsLater(reads_, &s.gradients.target, GroupSquares(grouped_, &source_grads));
  }
  reads_.Add(&s.loss, l_tgt);
  {
    RECORD_USER_SCOPE("colon3r::optimizer_step");
    StepAndMeasureLora(s);
  }
  s.delta_scale = std::numeric_limits<double>::quiet_NaN();
  if (s.update > run_.gate.hold_updates) {
    RECORD_USER_SCOPE("colon3r::delta_scale");
    c10::NoGradGuard no_grad;
    ASSIGN_OR_RETURN(Prediction post, Predict(forward_, tw, run_.device));
    ASSIGN_OR_RETURN(const at::Tensor drift,
                     training::ScaleDriftOnDevice(post.depth, ref_depth, {}));
    reads_.Set(&s.delta_scale, drift);
  }
  SetLater(reads_, &s.l_cv, cv.loss);
  SetLater(reads_, &s.l_anc, l_anc);
  SequenceGateLater(reads_, &s, weights, run_.reliability);
  return OkStatus();
}

Status StudentTrainer::CheckTargetInputs(const StudentInputs& in) const {
  const std::string update = "update " + std::to_string(in.update);
  if (in.target == nullptr || in.reliability == nullptr) {
    return InvalidArgumentError(update + " of mode " + run_.name +
                                ": needs a target window and its teacher reliability map");
  }
  const ReliabilityMap& map = *in.reliability;
  if (map.update != in.update || map.window_index != in.target_index) {
    return InvalidArgumentError(update + ": reliability map of update " +
                                std::to_string(map.update) + " window " +
                                std::to_string(map.window_index) + ", expected window " +
                                std::to_string(in.target_index));
  }
  return OkStatus();
}

Status StudentTrainer::SumSourceOverRanks(GateStats& s) {
  // The source gradient and loss of the whole update: the sum of every rank's microbatches.
  reads_.Read();  // this rank's s.l_src
  std::vector<at::Tensor> parts = DefinedGrads();
  parts.push_back(at::full({1}, s.l_src, at::TensorOptions().dtype(at::kDouble)));
  RETURN_IF_ERROR(dp_->AllReduceSum(parts));
  s.l_src = parts.back().item<double>();
  parts.pop_back();
  SetGrads(parts);
  return OkStatus();
}

Result<model::VggtOutput> StudentTrainer::StudentForward(const at::Tensor& images) {
  if (!run_.cuda_graphs) return student_->Forward(images, run_.forward);
  const std::vector<int64_t> shape = images.sizes().vec();
  auto it = graphs_.find(shape);
  if (it == graphs_.end()) {
    ASSIGN_OR_RETURN(std::unique_ptr<model::VggtTrainingGraph> graph,
                     model::VggtTrainingGraph::Capture(student_, shape, run_.forward));
    it = graphs_.emplace(shape, std::move(graph)).first;
  }
  return it->second->Forward(images);
}

std::vector<at::Tensor> StudentTrainer::GradCopies() const {
  std::vector<at::Tensor> out(grouped_.size());
  std::vector<size_t> at_index;
  std::vector<at::Tensor> defined;
  for (size_t i = 0; i < grouped_.size(); ++i) {
    const at::Tensor& g = grouped_[i].second.grad();
    if (g.defined()) {
      at_index.push_back(i);
      defined.push_back(g);
    }
  }
  std::vector<at::Tensor> copies = CopiesOf(defined);
  for (size_t j = 0; j < at_index.size(); ++j) out[at_index[j]] = std::move(copies[j]);
  return out;
}

// One pass per window, or one pass of batch M_s for all of them (run.batch_source_microbatches,
// windows of one shape): (1/M_s) L_src of each into the source branch's gradients and s.l_src.
Status StudentTrainer::AccumulateSourceTerms(const std::vector<const data::WindowTensors*>& owned,
                                             int64_t ms, GateStats& s) {
  std::vector<std::vector<const data::WindowTensors*>> passes;
  if (run_.batch_source && !owned.empty() && SameWindowShapes(owned)) {
    passes.push_back(owned);
  } else {
    for (const data::WindowTensors* w : owned) passes.push_back({w});
  }
  for (const auto& pass : passes) {
    if (SourceObjectiveGraph* graph = SourceGraphFor(pass)) {
      RECORD_USER_SCOPE("colon3r::source_graph");
      ASSIGN_OR_RETURN(const at::Tensor objective,
                       graph->Accumulate(pass, 1.0 / static_cast<double>(ms)));
      reads_.Add(&s.l_src, objective);
      continue;
    }
    at::Tensor objective;
    {
      RECORD_USER_SCOPE("colon3r::source_losses");
      ASSIGN_OR_RETURN(auto losses,
                       SourceLossesBatched(forward_, pass, run_.device,
                                           run_.config.source().normalize_scale()));
      for (const auto& l : losses) {
        const at::Tensor o = l.at("objective") / static_cast<double>(ms);
        objective = objective.defined() ? objective + o : o;
      }
      reads_.Add(&s.l_src, objective);
    }
    RECORD_USER_SCOPE("colon3r::source_backward");
    RETURN_IF_ERROR(model::AccumulateGradients(objective, source_branch_));
  }
  return OkStatus();
}

int64_t StudentTrainer::source_graphs() const {
  int64_t n = 0;
  for (const auto& [key, graph] : source_graphs_) n += graph != nullptr ? 1 : 0;
  return n;
}

SourceObjectiveGraph* StudentTrainer::SourceGraphFor(
    const std::vector<const data::WindowTensors*>& pass) {
  if (!run_.cuda_graphs || !SourceLossGraphsEnabled()) return nullptr;
  // One window with target terms: the pass has the target pass's shape, whose model graph
  // (VggtTrainingGraph, shared by both) the eager losses then use; a source graph would keep a
  // second set of activations in its own pool (twice the graph memory for VGGT-1B, whose runs
  // take the source windows one at a time). Batched passes and source-only runs are graphed.
  if (pass.size() == 1 && run_.traits.target) return nullptr;
  const std::vector<int64_t> key = SourceObjectiveGraph::KeyOf(pass);
  auto it = source_graphs_.find(key);
  if (it != source_graphs_.end()) return it->second.get();
  auto graph = SourceObjectiveGraph::Capture(student_, source_branch_, pass, run_.device,
                                             run_.config.source().normalize_scale(),
                                             run_.forward);
  if (!graph.ok()) {
    // Eager source terms for this shape (their own errors then name the bad input); the
    // forward and backward still replay their graphs.
    GetLogger("student")->warn("source losses stay eager for batch {} x {}: {}", pass.size(),
                               ShapeString(pass.front()->images.sizes().vec()),
                               graph.status().ToString());
    source_graphs_.emplace(key, nullptr);
    return nullptr;
  }
  return source_graphs_.emplace(key, std::move(*graph)).first->second.get();
}

std::vector<at::Tensor> StudentTrainer::DefinedGrads() const {
  std::vector<at::Tensor> out;
  for (const auto& [group, p] : grouped_) {
    const at::Tensor& g = p.grad();
    out.push_back(g.defined() ? g : at::zeros_like(p));
  }
  return out;
}

void StudentTrainer::SetGrads(const std::vector<at::Tensor>& grads) {
  c10::NoGradGuard no_grad;
  for (size_t i = 0; i < grouped_.size(); ++i) {
    grouped_[i].second.mutable_grad() = grads[i].contiguous();
  }
}

Result<std::vector<at::Tensor>> StudentTrainer::ShareTargetGradient(const at::Tensor* l_tgt) {
  std::vector<at::Tensor> totals = DefinedGrads();
  {
    c10::NoGradGuard no_grad;
    for (auto& t : totals) t = t.clone();
    for (auto& [group, p] : grouped_) p.mutable_grad() = at::zeros_like(p);
  }
  if (l_tgt != nullptr) RETURN_IF_ERROR(model::AccumulateGradients(*l_tgt, target_branch_));
  std::vector<at::Tensor> target = DefinedGrads();
  RETURN_IF_ERROR(dp_->AllReduceSum(target));
  SetGrads(target);
  target_norms_ = NormsOf(GroupSquares(grouped_));
  c10::NoGradGuard no_grad;
  for (size_t i = 0; i < totals.size(); ++i) totals[i].add_(target[i]);
  SetGrads(totals);
  return target;
}

void StudentTrainer::StepAndMeasureLora(GateStats& s) {
  const std::vector<at::Tensor> before = CopiesOf(lora_);
  adam_->Step(s.lr);
  c10::NoGradGuard no_grad;
  if (!lora_.empty()) {
    // p_after - p_before in float32 is exact wherever the step is below p (Sterbenz) and where
    // p_before is 0 (lora_B's start); float64 from the norms on.
    reads_.Sqrt(&s.gradients.lora_step, SquaredNorms(at::_foreach_sub(lora_, before)).sum());
  }
  if (adapter_groups_.empty()) return;
  // || scale * B A ||_F^2 = scale^2 * sum((B^T B) o (A A^T)): two rank x rank Gram matrices per
  // adapter instead of the out x in product, batched over the adapters of one shape.
  at::Tensor delta_sq;
  for (const auto& [as, bs] : adapter_groups_) {
    const at::Tensor a = at::stack(as).to(at::kDouble);  // [n, r, in]
    const at::Tensor b = at::stack(bs).to(at::kDouble);  // [n, out, r]
    const at::Tensor sq = at::bmm(b.transpose(1, 2), b).mul_(at::bmm(a, a.transpose(1, 2))).sum();
    delta_sq = delta_sq.defined() ? delta_sq + sq : sq;
  }
  const double scale = run_.lora.alpha / static_cast<double>(run_.lora.rank);
  reads_.Sqrt(&s.gradients.lora_delta, delta_sq, std::abs(scale));
}

std::vector<std::pair<std::string, at::Tensor>> StudentTrainer::StateTensors() const {
  std::vector<std::pair<std::string, at::Tensor>> tensors;
  for (const auto& [k, t] : AllParameters(*student_)) tensors.emplace_back("student." + k, t.detach());
  for (const auto& [k, t] : adam_->StateTensors()) tensors.emplace_back("adam." + k, t);
  return tensors;
}

Status StudentTrainer::Restore(const std::map<std::string, at::Tensor>& tensors,
                               const std::string& file) {
  RETURN_IF_ERROR(RestoreTensors(AllParameters(*student_), tensors, "student.", file));
  return adam_->LoadState(WithPrefix(tensors, "adam."));
}

Status StudentTrainer::SaveMergedWeights(const std::string& path,
                                         const std::map<std::string, std::string>& metadata) {
  model::MergeLora(*student_);
  return model::SaveVggtWeights(path, *student_, at::kFloat, metadata);
}

}  // namespace colon3r::adaptation
