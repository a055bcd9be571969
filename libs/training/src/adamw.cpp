#include "colon3r/training/adamw.hpp"

#include <c10/core/GradMode.h>

#include <cmath>
#include <map>
#include <vector>

#include "colon3r/tensor/layout.hpp"

namespace colon3r::training {

Status AdamWOptions::Validate() const {
  auto bad = [](const std::string& field, double value, const std::string& rule) {
    return InvalidArgumentError("AdamWOptions." + field + " = " + std::to_string(value) + ": " +
                                rule);
  };
  if (!(beta1 >= 0 && beta1 < 1)) return bad("beta1", beta1, "must be in [0, 1)");
  if (!(beta2 >= 0 && beta2 < 1)) return bad("beta2", beta2, "must be in [0, 1)");
  if (!(eps > 0)) return bad("eps", eps, "must be > 0");
  if (!(weight_decay >= 0) || !std::isfinite(weight_decay)) {
    return bad("weight_decay", weight_decay, "must be finite and >= 0");
  }
  return OkStatus();
}

AdamW::AdamW(NamedParameters parameters, AdamWOptions options)
    : parameters_(std::move(parameters)), options_(options), slots_(parameters_.size()) {}

void AdamW::ZeroGrad() {
  for (auto& [name, p] : parameters_) {
    if (p.grad().defined()) p.mutable_grad() = at::Tensor();
  }
}

void AdamW::Step(double lr) {
  c10::NoGradGuard no_grad;
  // The parameters with a gradient, grouped by their step count (equal for all but parameters
  // that missed a gradient on some update): each group is updated by nine multi-tensor
  // (_foreach_) operators, instead of nine operators per parameter: ~1,600 fewer host dispatches
  // per update of the `small` preset's ~180 trainable tensors. Element by element the same
  // arithmetic in the same order as the per-tensor formula of the header.
  struct Group {
    std::vector<at::Tensor> p, g, m, v;
  };
  std::map<int64_t, Group> groups;
  for (size_t i = 0; i < parameters_.size(); ++i) {
    at::Tensor& p = parameters_[i].second;
    if (!p.grad().defined()) continue;
    const at::Tensor g = InLayoutOf(p.grad(), p);  // the multi-tensor fast path (layout.hpp)
    Slot& s = slots_[i];
    if (!s.exp_avg.defined()) {
      s.exp_avg = at::zeros_like(p);
      s.exp_avg_sq = at::zeros_like(p);
    }
    s.step += 1;
    Group& group = groups[s.step];
    group.p.push_back(p);
    group.g.push_back(g);
    group.m.push_back(s.exp_avg);
    group.v.push_back(s.exp_avg_sq);
  }
  for (auto& [step, group] : groups) {
    const double bias1 = 1 - std::pow(options_.beta1, static_cast<double>(step));
    const double bias2 = 1 - std::pow(options_.beta2, static_cast<double>(step));
    at::_foreach_mul_(group.p, 1 - lr * options_.weight_decay);
    at::_foreach_mul_(group.m, options_.beta1);
    at::_foreach_add_(group.m, group.g, 1 - options_.beta1);
    at::_foreach_mul_(group.v, options_.beta2);
    at::_foreach_addcmul_(group.v, group.g, group.g, 1 - options_.beta2);
    std::vector<at::Tensor> denom = at::_foreach_sqrt(group.v);
    at::_foreach_div_(denom, std::sqrt(bias2));
    at::_foreach_add_(denom, options_.eps);
    at::_foreach_addcdiv_(group.p, group.m, denom, -lr / bias1);
  }
}

std::vector<std::pair<std::string, at::Tensor>> AdamW::StateTensors() const {
  std::vector<std::pair<std::string, at::Tensor>> out;
  for (size_t i = 0; i < parameters_.size(); ++i) {
    const Slot& s = slots_[i];
    if (!s.exp_avg.defined()) continue;
    const std::string& key = parameters_[i].first;
    out.emplace_back(key + ".exp_avg", s.exp_avg);
    out.emplace_back(key + ".exp_avg_sq", s.exp_avg_sq);
    out.emplace_back(key + ".step", at::scalar_tensor(s.step, at::kLong));
  }
  return out;
}

Status AdamW::LoadState(const std::map<std::string, at::Tensor>& tensors) {
  std::map<std::string, size_t> index;
  for (size_t i = 0; i < parameters_.size(); ++i) index[parameters_[i].first] = i;
  std::vector<Slot> slots(parameters_.size());
  size_t used = 0;
  for (size_t i = 0; i < parameters_.size(); ++i) {
    const std::string& key = parameters_[i].first;
    auto m = tensors.find(key + ".exp_avg");
    auto v = tensors.find(key + ".exp_avg_sq");
    auto t = tensors.find(key + ".step");
    const int present = (m != tensors.end()) + (v != tensors.end()) + (t != tensors.end());
    if (present == 0) continue;
    if (present != 3) {
      return InvalidArgumentError("optimizer state of '" + key +
                                  "' is incomplete: expected exp_avg, exp_avg_sq and step");
    }
    const at::Tensor& p = parameters_[i].second;
    for (const auto* it : {&m, &v}) {
      if ((*it)->second.sizes() != p.sizes()) {
        return InvalidArgumentError("optimizer state '" + (*it)->first + "' has shape " +
                                    c10::str((*it)->second.sizes()) + ", the parameter has " +
                                    c10::str(p.sizes()));
      }
    }
    // In the parameter's layout (InLayoutOf): the multi-tensor fast path after a resume too.
    slots[i].exp_avg = InLayoutOf(m->second.to(p.options()), p).clone();
    slots[i].exp_avg_sq = InLayoutOf(v->second.to(p.options()), p).clone();
    slots[i].step = t->second.item<int64_t>();
    used += 3;
  }
  if (used != tensors.size()) {
    for (const auto& [name, tensor] : tensors) {
      const auto dot = name.rfind('.');
      if (dot == std::string::npos || index.count(name.substr(0, dot)) == 0) {
        return InvalidArgumentError("optimizer state '" + name +
                                    "' belongs to no parameter of this model");
      }
    }
  }
  slots_ = std::move(slots);
  return OkStatus();
}

}  // namespace colon3r::training
