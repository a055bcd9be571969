// AdamW (Loshchilov & Hutter 2019, decoupled weight decay) over named parameters, with its state
// exposed as named tensors so that a checkpoint (safetensors) can hold it and a resumed run
// continues bit for bit on the CPU. The update of parameter p with gradient g at step t is,
// elementwise and in this order (PyTorch's torch.optim.AdamW, non-amsgrad, foreach=False):
//
//   p   *= 1 - lr * weight_decay
//   m    = beta1 * m + (1 - beta1) * g            (m.mul_(beta1).add_(g, 1 - beta1))
//   v    = beta2 * v + (1 - beta2) * g * g        (v.mul_(beta2).addcmul_(g, g, 1 - beta2))
//   p   -= lr / (1 - beta1^t) * m / (sqrt(v) / sqrt(1 - beta2^t) + eps)
//
// Parameters without a gradient are skipped (their step count does not advance). The update runs
// as multi-tensor (_foreach_) operators over the parameters of one step count: one dispatch per
// operator for all of them, the same values as the per-tensor formula (bit for bit on the CPU).
#pragma once

#include <ATen/ATen.h>

#include <cstdint>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "colon3r/core/status.hpp"

namespace colon3r::training {

using NamedParameters = std::vector<std::pair<std::string, at::Tensor>>;

struct AdamWOptions {
  double beta1 = 0.9;
  double beta2 = 0.999;
  double eps = 1e-8;
  double weight_decay = 0.01;
  // InvalidArgument naming the field (betas in [0,1), eps > 0, weight_decay >= 0).
  Status Validate() const;
};

class AdamW {
 public:
  // The parameters are the model's own tensors (updated in place).
  AdamW(NamedParameters parameters, AdamWOptions options);

  // One update with learning rate `lr` (the schedule is the caller's, schedules.hpp).
  void Step(double lr);
  // Sets every parameter's gradient to undefined.
  void ZeroGrad();

  // State as named tensors: "<key>.exp_avg", "<key>.exp_avg_sq", "<key>.step" (int64 scalar);
  // parameters that never had a gradient have no entries.
  std::vector<std::pair<std::string, at::Tensor>> StateTensors() const;
  // Restores StateTensors() output (copies). InvalidArgument naming the tensor on an unknown key,
  // a missing companion tensor or a shape that differs from the parameter's.
  Status LoadState(const std::map<std::string, at::Tensor>& tensors);

  const NamedParameters& parameters() const { return parameters_; }

 private:
  struct Slot {
    at::Tensor exp_avg, exp_avg_sq;
    int64_t step = 0;
  };
  NamedParameters parameters_;
  AdamWOptions options_;
  std::vector<Slot> slots_;
};

}  // namespace colon3r::training
