// The VGGT forward at one fixed input shape as a CUDA graph: captured once, then replayed with no
// per-operator host work (the forward of one 518 x 518 frame launches about 2,000 kernels; eager,
// their host-side dispatch, not the GPU, sets the latency). For inference of a model whose
// weights do not change between calls (predict, the live mapper, benchmarks).
//
//   ASSIGN_OR_RETURN(std::unique_ptr<VggtGraph> graph,
//                    VggtGraph::Capture(model, {1, 8, 3, 518, 518}, options));
//   ASSIGN_OR_RETURN(VggtOutput out, graph->Run(images));  // valid until the next Run
//
// The model must stay alive, on its CUDA device, with unchanged weights and dtypes; a change of
// weights in place (copy_) is seen by the next replay, a reallocation (to(), a load that
// replaces tensors) is not: capture again (the teacher's EMA and weight snapshots are copies in
// place). Autocast (kAutocastBf16) is captured for a frozen model, its casts replayed each time;
// a model with parameters that require grad is refused under autocast (kBf16 casts once).
#pragma once

#include <ATen/ATen.h>

#include <cstdint>
#include <memory>
#include <vector>

#include "colon3r/core/status.hpp"
#include "colon3r/model/vggt.hpp"
#include "colon3r/tensor/torch_compat.hpp"

namespace colon3r::model {

class VggtGraph {
 public:
  // shape: [B,S,3,H,W]. FailedPrecondition for a CPU model or autocast of a trainable model;
  // errors of the forward (InvalidArgument for the shape) and of the capture (Internal) as they
  // come.
  static Result<std::unique_ptr<VggtGraph>> Capture(std::shared_ptr<Vggt> model,
                                                    std::vector<int64_t> shape,
                                                    const VggtForwardOptions& options);

  // images: the captured shape, any floating dtype / device (copied into the graph's input).
  // The returned tensors are the graph's own outputs: overwritten by the next Run (clone to
  // keep them).
  Result<VggtOutput> Run(const at::Tensor& images);

  const std::vector<int64_t>& shape() const { return shape_; }

 private:
  VggtGraph() = default;

  std::shared_ptr<Vggt> model_;
  std::vector<int64_t> shape_;
  VggtForwardOptions options_;
  at::Tensor input_;
  VggtOutput output_;
  CudaGraph graph_;
};

}  // namespace colon3r::model
