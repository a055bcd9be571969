#include "colon3r/model/vggt_graph.hpp"

#include <c10/core/GradMode.h>
#include <c10/util/Exception.h>

#include <string>

#include "colon3r/core/safetensors.hpp"  // ShapeString

namespace colon3r::model {

Result<std::unique_ptr<VggtGraph>> VggtGraph::Capture(std::shared_ptr<Vggt> model,
                                                      std::vector<int64_t> shape,
                                                      const VggtForwardOptions& options) {
  if (model == nullptr) return InvalidArgumentError("VggtGraph: no model");
  const at::Tensor reference = model->aggregator().patch_embed().parameters()[0];
  if (!reference.is_cuda()) {
    return FailedPreconditionError("VggtGraph: CUDA graphs need the model on a CUDA device");
  }
  if (options.autocast_dtype.has_value()) {
    // Autocast caches its casts of leaf parameters that require grad: a cached cast made at
    // capture would be freed when the region ends, and a replay would read freed memory. A
    // frozen model's weights are cast anew inside the forward: captured like any other kernel.
    for (const at::Tensor& p : model->parameters()) {
      if (p.requires_grad()) {
        return FailedPreconditionError(
            "VggtGraph: autocast of a model with trainable parameters is not captured (its cast "
            "cache); freeze the model or cast the weights once (InferencePrecision::kBf16)");
      }
    }
  }
  if (shape.size() != 5) {
    return InvalidArgumentError("VggtGraph: shape must be [B,S,3,H,W], got " + ShapeString(shape));
  }
  std::unique_ptr<VggtGraph> graph(new VggtGraph());
  graph->model_ = std::move(model);
  graph->shape_ = std::move(shape);
  graph->options_ = options;
  try {
    graph->input_ = at::zeros(graph->shape_, reference.options().dtype(at::kFloat));
  } catch (const c10::Error& e) {
    return InternalError(std::string("VggtGraph: input allocation failed: ") +
                         e.what_without_backtrace());
  }
  c10::NoGradGuard no_grad;
  VggtGraph* g = graph.get();
  RETURN_IF_ERROR(graph->graph_.Capture([g]() -> Status {
    ASSIGN_OR_RETURN(g->output_, g->model_->Forward(g->input_, g->options_));
    return OkStatus();
  }));
  return graph;
}

Result<VggtOutput> VggtGraph::Run(const at::Tensor& images) {
  if (!images.defined() || images.sizes() != at::IntArrayRef(shape_)) {
    return InvalidArgumentError(
        "VggtGraph::Run: images of shape " +
        (images.defined() ? ShapeString(images.sizes().vec()) : "undefined") +
        ", the graph was captured for " + ShapeString(shape_));
  }
  if (!at::isFloatingType(images.scalar_type())) {
    return InvalidArgumentError("VggtGraph::Run: images must be floating");
  }
  try {
    input_.copy_(images);
  } catch (const c10::Error& e) {
    return InternalError(std::string("VggtGraph::Run: input copy failed: ") +
                         e.what_without_backtrace());
  }
  RETURN_IF_ERROR(graph_.Replay());
  return output_;
}

}  // namespace colon3r::model
