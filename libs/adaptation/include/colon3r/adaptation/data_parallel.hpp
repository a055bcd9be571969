// The data-parallel student (issue: several ranks share each update): the ranks of one
// `colon3r adapt` run meet through a TCP store and sum their gradients with LibTorch's c10d over
// Gloo (CPU). The c10d headers stay in data_parallel.cpp; a build whose LibTorch or system lacks
// Gloo (`libgloo-dev`) refuses ranks > 1 with Unimplemented.
//
//   ASSIGN_OR_RETURN(auto dp, DataParallel::Connect({.store = "10.0.0.1:29500", .rank = r,
//                                                    .ranks = 2, .timeout_s = 60}));
//   trainer.SetDataParallel(dp.get());   // StudentTrainer::Step shares its microbatches
//
// Work split of update k with M_s source microbatches: rank 0 takes the target microbatch, rank
// (v + 1) mod ranks source microbatch v. Sums over ranks run in a fixed order, so a run is
// deterministic for a given rank count; against one rank the gradients differ by float32
// rounding (a sum of the same terms in another order), not bit for bit.
#pragma once

#include <ATen/ATen.h>

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "colon3r/core/status.hpp"

namespace colon3r::adaptation {

struct DataParallelOptions {
  std::string store = "127.0.0.1:29500";  // host:port; rank 0 serves it
  int rank = 0;
  int ranks = 1;
  double timeout_s = 60;
};

class DataParallel {
 public:
  // Rendezvous with the other ranks (blocks until all `ranks` have joined or the timeout).
  // InvalidArgument for a rank outside [0, ranks) or a store that is not host:port; Unavailable
  // when the rendezvous times out; Unimplemented without Gloo.
  static Result<std::unique_ptr<DataParallel>> Connect(const DataParallelOptions& options);
  ~DataParallel();

  int rank() const { return options_.rank; }
  int ranks() const { return options_.ranks; }
  // Whether this rank computes source microbatch `v` (rank (v + 1) mod ranks) / the target
  // microbatch (rank 0).
  bool OwnsSource(int64_t v) const { return (v + 1) % options_.ranks == options_.rank; }
  bool OwnsTarget() const { return options_.rank == 0; }

  // Replaces every tensor (float32 or float64, any device the backend takes: CPU for Gloo) by
  // its sum over the ranks; all ranks pass tensors of the same shapes in the same order. One
  // collective for the whole list (flattened per dtype). Unavailable naming this rank when a peer
  // is lost or the collective times out.
  Status AllReduceSum(std::vector<at::Tensor>& tensors);

  // Where this rank's time went so far (tools/bench/dp_scaling.sh): the collectives AllReduceSum
  // ran and the wall time spent in them, which includes waiting for the slowest rank.
  struct Timing {
    int64_t collectives = 0;
    double seconds = 0;
  };
  const Timing& timing() const { return timing_; }

 private:
  struct Impl;
  explicit DataParallel(DataParallelOptions options);
  DataParallelOptions options_;
  std::unique_ptr<Impl> impl_;
  Timing timing_;
};

}  // namespace colon3r::adaptation
