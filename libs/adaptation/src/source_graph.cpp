#include "colon3r/adaptation/source_graph.hpp"

#include <c10/core/GradMode.h>
#include <c10/util/Exception.h>
#include <torch/csrc/autograd/autograd.h>

#include <utility>

#include "colon3r/adaptation/run.hpp"
#include "colon3r/core/safetensors.hpp"  // ShapeString
#include "colon3r/core/switches.hpp"
#include "colon3r/model/parameter_groups.hpp"
#include "colon3r/tensor/upload.hpp"
#include "colon3r/training/vggt_losses.hpp"

namespace colon3r::adaptation {
namespace {

// The window fields the source terms read; inputs_[0] is the images (the forward's input).
struct Field {
  at::Tensor data::WindowTensors::*member;
  const char* name;
};
constexpr Field kFields[] = {{&data::WindowTensors::images, "images"},
                             {&data::WindowTensors::depth, "depth"},
                             {&data::WindowTensors::valid, "valid"},
                             {&data::WindowTensors::world_points, "world_points"},
                             {&data::WindowTensors::extrinsics, "extrinsics"},
                             {&data::WindowTensors::intrinsics, "intrinsics"}};

ProcessSwitch g_source_graphs{"COLON3R_CUDA_GRAPH_SOURCE_LOSSES", /*unset=*/true};

std::string FieldWhere(size_t v, const Field& f) {
  return "SourceObjectiveGraph: source window " + std::to_string(v) + " of the batch: " + f.name;
}

// InvalidArgument naming window v's field unless it is defined.
Status CheckDefined(const data::WindowTensors& w, size_t v, const Field& f) {
  if ((w.*f.member).defined()) return OkStatus();
  return InvalidArgumentError(FieldWhere(v, f) + " is undefined (labeled windows only)");
}

// InvalidArgument naming window v's field unless it is defined with these sizes and dtype.
Status CheckField(const data::WindowTensors& w, size_t v, const Field& f, at::IntArrayRef sizes,
                  at::ScalarType dtype) {
  RETURN_IF_ERROR(CheckDefined(w, v, f));
  const at::Tensor& t = w.*f.member;
  if (t.sizes() == sizes && t.scalar_type() == dtype) return OkStatus();
  return InvalidArgumentError(FieldWhere(v, f) + " " + ShapeString(t.sizes().vec()) + " " +
                              std::string(c10::toString(t.scalar_type())) + ", expected " +
                              ShapeString(sizes.vec()) + " " + std::string(c10::toString(dtype)));
}

// What Capture refuses before any work: windows of mixed shapes or without ground truth, windows
// whose per-item losses read the device, a model off CUDA, activation checkpointing.
Status CheckCapturable(const model::Vggt& model,
                       const std::vector<const data::WindowTensors*>& windows,
                       const at::Device& device, const model::VggtForwardOptions& forward) {
  if (windows.empty()) return InvalidArgumentError("SourceObjectiveGraph: no windows");
  for (const Field& f : kFields) {
    RETURN_IF_ERROR(CheckDefined(*windows.front(), 0, f));
    const at::Tensor& first = windows.front()->*f.member;
    for (size_t v = 1; v < windows.size(); ++v) {
      RETURN_IF_ERROR(CheckField(*windows[v], v, f, first.sizes(), first.scalar_type()));
    }
  }
  const at::Tensor& images = windows.front()->images;
  if (images.dim() != 4 ||
      !training::PerItemLossesReadNothing(images.size(0), images.size(2), images.size(3))) {
    return FailedPreconditionError(
        "SourceObjectiveGraph: images " + ShapeString(images.sizes().vec()) +
        ": the per-item losses of windows this large read the device (the official "
        "subsampling, item by item), which a graph cannot capture");
  }
  if (!device.is_cuda() ||
      !model.aggregator().patch_embed().parameters()[0].is_cuda()) {
    return FailedPreconditionError(
        "SourceObjectiveGraph: CUDA graphs need the model on a CUDA device");
  }
  if (forward.activation_checkpointing) {
    return FailedPreconditionError(
        "SourceObjectiveGraph: activation checkpointing is not captured (the graph keeps every "
        "activation): turn run.activation_checkpointing or run.cuda_graph_training off");
  }
  return OkStatus();
}

}  // namespace

bool SourceLossGraphsEnabled() { return g_source_graphs.Enabled(); }

std::vector<int64_t> SourceObjectiveGraph::KeyOf(
    const std::vector<const data::WindowTensors*>& windows) {
  // Every window's fields: a batch whose later window differs gets its own key (and, refused by
  // Capture, stays eager) instead of failing the replay of window 0's graph.
  std::vector<int64_t> key = {static_cast<int64_t>(windows.size())};
  for (const data::WindowTensors* w : windows) {
    for (const Field& f : kFields) {
      const at::Tensor& t = w->*f.member;
      if (!t.defined()) {
        key.push_back(-1);
        continue;
      }
      key.push_back(t.dim());
      for (const int64_t d : t.sizes()) key.push_back(d);
      key.push_back(static_cast<int64_t>(t.scalar_type()));
    }
  }
  return key;
}

Result<std::unique_ptr<SourceObjectiveGraph>> SourceObjectiveGraph::Capture(
    std::shared_ptr<model::Vggt> model, std::vector<at::Tensor> parameters,
    const std::vector<const data::WindowTensors*>& windows, const at::Device& device,
    bool normalize, const model::VggtForwardOptions& forward) {
  if (model == nullptr) return InvalidArgumentError("SourceObjectiveGraph: no model");
  if (parameters.empty()) return FailedPreconditionError("SourceObjectiveGraph: no parameters");
  RETURN_IF_ERROR(CheckCapturable(*model, windows, device, forward));
  std::unique_ptr<SourceObjectiveGraph> g(new SourceObjectiveGraph());
  g->model_ = std::move(model);
  g->parameters_ = std::move(parameters);
  g->device_ = device;
  g->normalize_ = normalize;
  g->forward_ = forward;
  try {
    for (const Field& f : kFields) {
      const at::Tensor& t = windows.front()->*f.member;
      std::vector<int64_t> shape = {static_cast<int64_t>(windows.size())};
      for (const int64_t d : t.sizes()) shape.push_back(d);
      g->inputs_.push_back(at::empty(shape, t.options().device(device)));
    }
  } catch (const c10::Error& e) {
    return InternalError(std::string("SourceObjectiveGraph: input allocation failed: ") +
                         e.what_without_backtrace());
  }
  RETURN_IF_ERROR(g->CopyIn(windows));
  SourceObjectiveGraph* self = g.get();
  // Three eager runs on a side stream first (cuBLAS / cuDNN handles, the autograd engine's device
  // thread, the allocator's working set), as VggtTrainingGraph's warm-up.
  RETURN_IF_ERROR(g->graph_.Capture([self]() { return self->Body(); }, /*warmup=*/3));
  return g;
}

Status SourceObjectiveGraph::Body() {
  try {
    return BodyOrThrow();
  } catch (const c10::Error& e) {
    return InternalError(std::string("SourceObjectiveGraph: ") + e.what_without_backtrace());
  }
}

Status SourceObjectiveGraph::BodyOrThrow() {
  at::AutoGradMode grad_on(true);
  ASSIGN_OR_RETURN(const model::VggtOutput out, model_->Forward(inputs_[0], forward_));
  const int64_t b = inputs_[0].size(0);
  std::vector<data::WindowTensors> views(static_cast<size_t>(b));
  std::vector<const data::WindowTensors*> items;
  for (int64_t v = 0; v < b; ++v) {
    for (size_t f = 0; f < inputs_.size(); ++f) views[v].*kFields[f].member = inputs_[f][v];
    views[v].images = at::Tensor();  // the losses do not read batch.images: no copy of them
    items.push_back(&views[v]);
  }
  ASSIGN_OR_RETURN(const training::VggtBatch batch, SourceTargets(items, device_, normalize_));
  ASSIGN_OR_RETURN(const auto losses,
                   training::ComputeVggtLossesPerItem(PredictionsOf(out), batch));
  at::Tensor objective;
  for (const auto& l : losses) {
    const at::Tensor& o = l.at("objective");
    objective = objective.defined() ? objective + o : o;
  }
  grads_ = model::Gradients({objective.reshape({})}, parameters_);
  objective_ = objective.detach();
  return OkStatus();
}

Status SourceObjectiveGraph::CopyIn(const std::vector<const data::WindowTensors*>& windows) {
  try {
    for (size_t f = 0; f < inputs_.size(); ++f) {
      std::vector<at::Tensor> parts;
      for (const data::WindowTensors* w : windows) {
        parts.push_back(UploadAsync(w->*kFields[f].member, device_));
      }
      at::stack_out(inputs_[f], parts);
    }
  } catch (const c10::Error& e) {
    return InternalError(std::string("SourceObjectiveGraph: input copy failed: ") +
                         e.what_without_backtrace());
  }
  return OkStatus();
}

Result<at::Tensor> SourceObjectiveGraph::Accumulate(
    const std::vector<const data::WindowTensors*>& windows, double scale) {
  const int64_t b = inputs_[0].size(0);
  if (static_cast<int64_t>(windows.size()) != b) {
    return InvalidArgumentError("SourceObjectiveGraph: " + std::to_string(windows.size()) +
                                " windows, the graph was captured for " + std::to_string(b));
  }
  for (size_t v = 0; v < windows.size(); ++v) {
    for (size_t f = 0; f < inputs_.size(); ++f) {
      RETURN_IF_ERROR(CheckField(*windows[v], v, kFields[f], inputs_[f].sizes().slice(1),
                                 inputs_[f].scalar_type()));
    }
  }
  RETURN_IF_ERROR(CopyIn(windows));
  RETURN_IF_ERROR(graph_.Replay());
  RETURN_IF_ERROR(model::AddToGradients(grads_, parameters_, scale));
  try {
    return objective_ * scale;
  } catch (const c10::Error& e) {
    return InternalError(std::string("SourceObjectiveGraph: ") + e.what_without_backtrace());
  }
}

}  // namespace colon3r::adaptation
