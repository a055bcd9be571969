#include "colon3r/training/adamw.hpp"

#include <ATen/ATen.h>
#include <c10/core/GradMode.h>

#include <cmath>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "colon3r/tensor/torch_compat.hpp"
#include "colon3r/testing/status_matchers.hpp"

namespace colon3r::training {
namespace {

// The header's per-tensor formula, one parameter at a time: the reference of the multi-tensor
// step.
struct Reference {
  at::Tensor p, m, v;
  int64_t step = 0;
  void Step(const at::Tensor& g, double lr, const AdamWOptions& o) {
    if (!m.defined()) {
      m = at::zeros_like(p);
      v = at::zeros_like(p);
    }
    step += 1;
    p.mul_(1 - lr * o.weight_decay);
    m.mul_(o.beta1).add_(g, 1 - o.beta1);
    v.mul_(o.beta2).addcmul_(g, g, 1 - o.beta2);
    const double bias1 = 1 - std::pow(o.beta1, static_cast<double>(step));
    const double bias2 = 1 - std::pow(o.beta2, static_cast<double>(step));
    const at::Tensor denom = (v.sqrt() / std::sqrt(bias2)).add_(o.eps);
    p.addcdiv_(m, denom, -lr / bias1);
  }
};

// Parameters of two dtypes and several shapes; one of them misses its gradient on every second
// update, so that its step count falls behind (two groups).
TEST(AdamW, MultiTensorStepEqualsThePerTensorFormulaBitForBit) {
  ManualSeedCpu(11);
  const std::vector<std::pair<std::string, at::Tensor>> start = {
      {"a", at::randn({3, 4})},
      {"b", at::randn({7})},
      {"c", at::randn({2, 2, 3}, at::kDouble)},
      {"d", at::randn({5, 1})}};
  NamedParameters parameters;
  std::vector<Reference> reference;
  for (const auto& [name, t] : start) {
    parameters.emplace_back(name, t.clone());
    reference.push_back({t.clone(), {}, {}, 0});
  }
  AdamWOptions options;
  options.weight_decay = 0.05;
  AdamW adam(parameters, options);
  for (int update = 0; update < 6; ++update) {
    SCOPED_TRACE(update);
    const double lr = 1e-2 * (update + 1);
    adam.ZeroGrad();
    for (size_t i = 0; i < parameters.size(); ++i) {
      if (i == 3 && update % 2 == 1) continue;  // "d" misses this update's gradient
      const at::Tensor g = at::randn_like(parameters[i].second);
      parameters[i].second.mutable_grad() = g;
      reference[i].Step(g, lr, options);
    }
    adam.Step(lr);
    for (size_t i = 0; i < parameters.size(); ++i) {
      EXPECT_TRUE(at::equal(parameters[i].second, reference[i].p)) << parameters[i].first;
    }
  }
  // The state says so: "d" took 3 steps, the others 6, and the moments are the reference's.
  std::map<std::string, at::Tensor> state;
  for (const auto& [key, t] : adam.StateTensors()) state[key] = t;
  EXPECT_EQ(state.at("d.step").item<int64_t>(), 3);
  EXPECT_EQ(state.at("a.step").item<int64_t>(), 6);
  EXPECT_TRUE(at::equal(state.at("c.exp_avg_sq"), reference[2].v));
  EXPECT_TRUE(at::equal(state.at("b.exp_avg"), reference[1].m));
}

TEST(AdamW, RestoredStateContinuesLikeTheOriginal) {
  ManualSeedCpu(12);
  NamedParameters first = {{"w", at::randn({4, 3})}, {"b", at::randn({3})}};
  NamedParameters second = {{"w", first[0].second.clone()}, {"b", first[1].second.clone()}};
  AdamW a(first, {});
  const auto step = [](NamedParameters& ps, AdamW& adam, const std::vector<at::Tensor>& grads) {
    for (size_t i = 0; i < ps.size(); ++i) ps[i].second.mutable_grad() = grads[i];
    adam.Step(1e-3);
  };
  std::vector<std::vector<at::Tensor>> grads;
  for (int k = 0; k < 4; ++k) grads.push_back({at::randn({4, 3}), at::randn({3})});
  step(first, a, grads[0]);
  step(first, a, grads[1]);
  for (size_t i = 0; i < first.size(); ++i) second[i].second.copy_(first[i].second);
  AdamW b(second, {});
  std::map<std::string, at::Tensor> state;
  for (const auto& [key, t] : a.StateTensors()) state[key] = t;
  ASSERT_OK(b.LoadState(state));
  for (int k = 2; k < 4; ++k) {
    step(first, a, grads[k]);
    step(second, b, grads[k]);
  }
  for (size_t i = 0; i < first.size(); ++i) {
    EXPECT_TRUE(at::equal(first[i].second, second[i].second)) << first[i].first;
  }
}

}  // namespace
}  // namespace colon3r::training
