#include "colon3r/model/vggt_training_graph.hpp"

#include <c10/core/GradMode.h>
#include <c10/util/Exception.h>
#include <torch/csrc/autograd/autograd.h>
#include <torch/csrc/autograd/custom_function.h>

#include <map>
#include <string>
#include <utility>

#include "colon3r/core/safetensors.hpp"  // ShapeString
#include "colon3r/core/switches.hpp"
#include "colon3r/model/parameter_groups.hpp"

namespace colon3r::model {
namespace {

// Every tensor field of `o`, in one fixed order (pose_enc_list element by element).
std::vector<at::Tensor*> FieldsOf(VggtOutput& o) {
  std::vector<at::Tensor*> f = {
      &o.pose_enc,          &o.depth,      &o.depth_conf, &o.world_points,
      &o.world_points_conf, &o.extrinsics, &o.intrinsics, &o.aggregated_tokens_last};
  for (at::Tensor& t : o.pose_enc_list) f.push_back(&t);
  return f;
}

Status StatusOfError(const char* what, const c10::Error& e) {
  std::string message = e.what_without_backtrace();
  // The one cause met so far (H100, LibTorch 2.11), named for whoever meets it next.
  const char* hint =
      message.find("cudaErrorStreamCaptureImplicit") != std::string::npos
          ? " (is an earlier forward's autograd graph still alive? The AccumulateGrad nodes of "
            "its trainable leaves stay on the stream that made them, which the capture may not "
            "wait on: release its outputs before the capture)"
          : "";
  return InternalError(std::string("VggtTrainingGraph: ") + what + ": " + message + hint);
}

ProcessSwitch g_graph_training{"COLON3R_CUDA_GRAPH_TRAINING", /*unset=*/true};

}  // namespace

bool CudaGraphTrainingEnabled() { return g_graph_training.Enabled(); }

// The autograd node of one replay: forward replays the forward graph, backward the backward
// graph. Inputs: the graph (not a variable), the images, the trainable parameters (so that
// autograd routes their gradients); outputs: the forward graph's outputs, detached views.
struct GraphedVggtFunction : public torch::autograd::Function<GraphedVggtFunction> {
  static torch::autograd::variable_list forward(torch::autograd::AutogradContext* ctx,
                                                VggtTrainingGraph* graph, const at::Tensor& images,
                                                at::TensorList trainable) {
    (void)trainable;
    graph->input_.copy_(images);
    const Status replayed = graph->forward_graph_.Replay();
    TORCH_CHECK(replayed.ok(), replayed.message());
    ctx->saved_data["graph"] = static_cast<int64_t>(reinterpret_cast<intptr_t>(graph));
    ctx->saved_data["generation"] = graph->generation_;
    torch::autograd::variable_list out;
    std::vector<at::Tensor> constant;
    for (size_t i = 0; i < graph->outputs_.size(); ++i) {
      out.push_back(graph->outputs_[i].detach());
      if (!graph->differentiable_[i]) constant.push_back(out.back());
    }
    if (!constant.empty()) ctx->mark_non_differentiable(constant);
    return out;
  }

  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grads) {
    auto* graph = reinterpret_cast<VggtTrainingGraph*>(
        static_cast<intptr_t>(ctx->saved_data["graph"].toInt()));
    TORCH_CHECK(ctx->saved_data["generation"].toInt() == graph->generation_,
                "VggtTrainingGraph: backward of replay ", ctx->saved_data["generation"].toInt(),
                ", which replay ", graph->generation_,
                " overwrote: run each Forward's backward before the next Forward");
    c10::NoGradGuard no_grad;
    size_t k = 0;
    for (size_t i = 0; i < graph->outputs_.size(); ++i) {
      if (!graph->differentiable_[i]) continue;
      at::Tensor& in = graph->grad_outputs_[k++];
      if (grads[i].defined()) {
        in.copy_(grads[i]);
      } else {
        in.zero_();
      }
    }
    const Status replayed = graph->backward_graph_.Replay();
    TORCH_CHECK(replayed.ok(), replayed.message());
    torch::autograd::variable_list out = {at::Tensor(), at::Tensor()};  // graph, images
    out.insert(out.end(), graph->grads_.begin(), graph->grads_.end());
    return out;
  }
};

Result<std::unique_ptr<VggtTrainingGraph>> VggtTrainingGraph::Capture(
    std::shared_ptr<Vggt> model, std::vector<int64_t> shape, const VggtForwardOptions& options) {
  if (model == nullptr) return InvalidArgumentError("VggtTrainingGraph: no model");
  const at::Tensor reference = model->aggregator().patch_embed().parameters()[0];
  if (!reference.is_cuda()) {
    return FailedPreconditionError(
        "VggtTrainingGraph: CUDA graphs need the model on a CUDA device");
  }
  if (options.activation_checkpointing) {
    return FailedPreconditionError(
        "VggtTrainingGraph: activation checkpointing is not captured (the graph keeps every "
        "activation): turn run.activation_checkpointing or run.cuda_graph_training off");
  }
  if (shape.size() != 5) {
    return InvalidArgumentError("VggtTrainingGraph: shape must be [B,S,3,H,W], got " +
                                ShapeString(shape));
  }
  std::unique_ptr<VggtTrainingGraph> graph(new VggtTrainingGraph());
  graph->model_ = std::move(model);
  graph->shape_ = std::move(shape);
  graph->options_ = options;
  for (const at::Tensor& p : graph->model_->parameters(/*recurse=*/true)) {
    if (p.requires_grad()) graph->trainable_.push_back(p);
  }
  if (graph->trainable_.empty()) {
    return FailedPreconditionError("VggtTrainingGraph: no parameter of the model requires grad");
  }
  RETURN_IF_ERROR(graph->CaptureGraphs());
  return graph;
}

Status VggtTrainingGraph::CaptureGraphs() {
  at::AutoGradMode grad_on(true);
  try {
    input_ = at::zeros(shape_, trainable_.front().options().dtype(at::kFloat));
  } catch (const c10::Error& e) {
    return StatusOfError("input allocation failed", e);
  }
  RETURN_IF_ERROR(RunOnSideStream([this]() { return EagerForwardAndBackward(); }, 3));
  RETURN_IF_ERROR(forward_graph_.Capture(
      [this]() -> Status {
        ASSIGN_OR_RETURN(layout_, model_->Forward(input_, options_));
        return OkStatus();
      },
      /*warmup=*/0));
  ASSIGN_OR_RETURN(const std::vector<at::Tensor> differentiable_outputs, IndexOutputs());
  RETURN_IF_ERROR(backward_graph_.Capture(
      [&]() -> Status {
        try {
          grads_ = Gradients(differentiable_outputs, trainable_, grad_outputs_);
        } catch (const c10::Error& e) {
          return StatusOfError("backward capture failed", e);
        }
        return OkStatus();
      },
      /*warmup=*/0, &forward_graph_));
  // The outputs keep their memory, not the captured autograd graph (freed by the backward).
  for (at::Tensor& o : outputs_) o = o.detach();
  for (at::Tensor* t : FieldsOf(layout_)) *t = at::Tensor();
  return OkStatus();
}

Status VggtTrainingGraph::EagerForwardAndBackward() {
  ASSIGN_OR_RETURN(VggtOutput out, model_->Forward(input_, options_));
  std::vector<at::Tensor> outputs, ones;
  for (at::Tensor* t : FieldsOf(out)) {
    if (t->defined() && t->requires_grad()) {
      outputs.push_back(*t);
      ones.push_back(at::ones_like(*t));
    }
  }
  try {
    (void)Gradients(outputs, trainable_, ones);
  } catch (const c10::Error& e) {
    return StatusOfError("warm-up backward failed", e);
  }
  return OkStatus();
}

Result<std::vector<at::Tensor>> VggtTrainingGraph::IndexOutputs() {
  // The distinct output tensors (a field may alias another, e.g. pose_enc the last iteration).
  std::map<const void*, int64_t> seen;
  for (at::Tensor* t : FieldsOf(layout_)) {
    if (!t->defined()) {
      field_output_.push_back(-1);
      continue;
    }
    auto [it, fresh] =
        seen.emplace(t->unsafeGetTensorImpl(), static_cast<int64_t>(outputs_.size()));
    if (fresh) {
      outputs_.push_back(*t);
      differentiable_.push_back(t->requires_grad());
    }
    field_output_.push_back(it->second);
  }
  std::vector<at::Tensor> differentiable_outputs;
  try {
    for (size_t i = 0; i < outputs_.size(); ++i) {
      if (!differentiable_[i]) continue;
      differentiable_outputs.push_back(outputs_[i]);
      grad_outputs_.push_back(at::zeros_like(outputs_[i]));
    }
  } catch (const c10::Error& e) {
    return StatusOfError("gradient buffer allocation failed", e);
  }
  if (differentiable_outputs.empty()) {
    return FailedPreconditionError("VggtTrainingGraph: no output depends on a trainable parameter");
  }
  return differentiable_outputs;
}

Result<VggtOutput> VggtTrainingGraph::Forward(const at::Tensor& images) {
  if (!images.defined() || images.sizes() != at::IntArrayRef(shape_)) {
    return InvalidArgumentError(
        "VggtTrainingGraph::Forward: images of shape " +
        (images.defined() ? ShapeString(images.sizes().vec()) : "undefined") +
        ", the graph was captured for " + ShapeString(shape_));
  }
  if (!at::isFloatingType(images.scalar_type())) {
    return InvalidArgumentError("VggtTrainingGraph::Forward: images must be floating, got " +
                                std::string(c10::toString(images.scalar_type())));
  }
  ++generation_;
  torch::autograd::variable_list outs;
  try {
    outs = GraphedVggtFunction::apply(this, images, at::TensorList(trainable_));
  } catch (const c10::Error& e) {
    return StatusOfError("replay failed", e);
  }
  VggtOutput out = layout_;
  const std::vector<at::Tensor*> fields = FieldsOf(out);
  for (size_t i = 0; i < fields.size(); ++i) {
    if (field_output_[i] >= 0) *fields[i] = outs[static_cast<size_t>(field_output_[i])];
  }
  return out;
}

}  // namespace colon3r::model
