#include "colon3r/adaptation/student_step.hpp"

#include "colon3r/adaptation/trainer_state.hpp"

#include <c10/core/GradMode.h>
#include <c10/util/Exception.h>

#include <cmath>
#include <limits>

#include "colon3r/geometry/cross_view.hpp"
#include "colon3r/model/checkpoint.hpp"
#include "colon3r/model/lora.hpp"
#include "colon3r/reliability/reliability.hpp"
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

model::NamedTensors AllParameters(const model::Vggt& m) {
  model::NamedTensors out;
  for (const auto& item : m.named_parameters(/*recurse=*/true)) {
    out.emplace_back(item.key(), item.value());
  }
  return out;
}

// The loss weights of the mode's Table II row, from the combined reliability.
at::Tensor ModeWeights(const ModeTraits& traits, const reliability::TeacherReliability& tr,
                       const reliability::Reliability& rel) {
  c10::NoGradGuard no_grad;
  if (traits.w_pix) return rel.weights;
  at::Tensor w = tr.mask.to(tr.transferred_depth.scalar_type());
  if (traits.w_pair) w = w * tr.w_pair.view({-1, 1, 1});
  if (traits.w_seq && !rel.w_seq) w = at::zeros_like(w);
  return w;
}

}  // namespace

Result<std::unique_ptr<StudentTrainer>> StudentTrainer::Create(const AdaptationRun& run) {
  std::unique_ptr<StudentTrainer> t(new StudentTrainer(run));
  ASSIGN_OR_RETURN(t->student_, model::LoadVggt(run.init, at::kFloat, run.model_config));
  RETURN_IF_ERROR(model::ApplyLora(*t->student_, run.lora, run.config.seed()));
  RETURN_IF_ERROR(model::FreezeForAdaptation(*t->student_));
  t->student_->to(run.device);
  t->student_->train();
  t->trainable_ = model::NamedTrainableParameters(*t->student_);
  t->source_branch_ = model::TrainableParameters(*t->student_);
  t->target_branch_ = model::TargetBranchParameters(*t->student_);
  t->adam_ = std::make_unique<training::AdamW>(t->trainable_, run.adam);
  if (run.traits.target) {
    ASSIGN_OR_RETURN(std::shared_ptr<model::Vggt> reference, LoadReference(run));
    t->reference_ = std::make_unique<ReferenceCache>(
        std::move(reference), run.device, run.config.adaptation().reference_cache_windows(),
        run.forward);
  }
  return t;
}

Result<GateStats> StudentTrainer::Step(const StudentInputs& in) {
  const int64_t k = in.update;
  const int64_t ms = static_cast<int64_t>(in.source.size());
  if (ms != run_.source_microbatches || in.source_indices.size() != in.source.size()) {
    return InvalidArgumentError("update " + std::to_string(k) + ": " + std::to_string(ms) +
                                " source windows, expected adaptation.source_microbatches = " +
                                std::to_string(run_.source_microbatches));
  }
  GateStats s;
  s.update = k;
  s.lr = run_.LearningRate(k);
  s.lambda_t = run_.LambdaT(k);
  s.source_windows = in.source_indices;
  adam_->ZeroGrad();
  // Source terms: (1/M_s) sum_v L_src^(v) -> {LoRA, cam, depth, point}.
  for (int64_t v = 0; v < ms; ++v) {
    ASSIGN_OR_RETURN(auto losses, SourceLoss(*student_, *in.source[v], run_.device,
                                             run_.config.source().normalize_scale(), run_.forward));
    const at::Tensor objective = losses.at("objective") / static_cast<double>(ms);
    s.l_src += Item(objective);
    RETURN_IF_ERROR(model::AccumulateGradients(objective, source_branch_));
  }
  s.loss = s.l_src;
  if (!run_.traits.target) {
    adam_->Step(s.lr);
    return s;
  }
  if (in.target == nullptr || in.reliability == nullptr) {
    return InvalidArgumentError("update " + std::to_string(k) + " of mode " + run_.name +
                                ": needs a target window and its teacher reliability map");
  }
  const ReliabilityMap& map = *in.reliability;
  if (map.update != k || map.window_index != in.target_index) {
    return InvalidArgumentError("update " + std::to_string(k) + ": reliability map of update " +
                                std::to_string(map.update) + " window " +
                                std::to_string(map.window_index) + ", expected window " +
                                std::to_string(in.target_index));
  }
  s.target = true;
  s.target_window = in.target_index;
  s.teacher_version_used = map.teacher_version;
  s.weights_update_used = map.weights_update;
  const data::WindowTensors& tw = *in.target;
  ASSIGN_OR_RETURN(const at::Tensor ref_depth, reference_->Depth(in.target_index, tw));
  ASSIGN_OR_RETURN(Prediction sp, Predict(*student_, tw, run_.device, run_.forward));

  reliability::TeacherReliability tr;
  reliability::Reliability rel;
  at::Tensor w;
  if (map.usable) {
    tr = map.ToTeacher();
    ASSIGN_OR_RETURN(rel, reliability::CombineWithStudent(tr, sp.depth.detach(), run_.reliability));
    w = ModeWeights(run_.traits, tr, rel);
  } else {
    // The invalid-teacher fallback: every weight 0, the loss still connected to the graph.
    const int64_t frames = map.frames;
    const at::TensorOptions opts = sp.depth.options().requires_grad(false);
    tr.pairs = geometry::AllDirectedPairs(frames);
    const int64_t pairs = frames * (frames - 1);
    tr.pixels = at::zeros({pairs, map.height, map.width, 2}, opts);
    tr.transferred_depth = at::zeros({pairs, map.height, map.width}, opts);
    tr.mask = at::zeros({pairs, map.height, map.width}, opts.dtype(at::kBool));
    w = at::zeros({pairs, map.height, map.width}, opts);
    rel.w_seq = false;
    rel.rho_n = std::numeric_limits<double>::quiet_NaN();
    rel.reason = map.unusable_reason;
  }
  s.s_k = w.mean().item<double>();
  geometry::CrossViewTransfer transfer;
  transfer.pairs = tr.pairs;
  transfer.pixels = tr.pixels;
  transfer.depth = tr.transferred_depth;
  transfer.valid = tr.mask;
  ASSIGN_OR_RETURN(training::CrossViewLoss cv,
                   training::ComputeCrossViewLoss(sp.depth, transfer, w));
  ASSIGN_OR_RETURN(at::Tensor l_anc, training::ComputeAnchorLoss(sp.depth, ref_depth, {}));
  const at::Tensor l_tgt =
      s.lambda_t * (cv.loss + run_.config.adaptation().lambda_anc() * l_anc);
  RETURN_IF_ERROR(model::AccumulateGradients(l_tgt, target_branch_));
  s.loss += Item(l_tgt);
  adam_->Step(s.lr);
  // The gate's Delta_scale: the post-update student on the same window against the reference.
  s.delta_scale = std::numeric_limits<double>::quiet_NaN();
  if (k > run_.gate.hold_updates) {
    c10::NoGradGuard no_grad;
    ASSIGN_OR_RETURN(Prediction post, Predict(*student_, tw, run_.device, run_.forward));
    ASSIGN_OR_RETURN(s.delta_scale, training::ScaleDrift(post.depth, ref_depth, {}));
  }
  s.l_cv = Item(cv.loss);
  s.l_anc = Item(l_anc);
  s.w_seq = rel.w_seq;
  s.rho_n = rel.rho_n;
  s.w_seq_reason = rel.reason;
  return s;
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
