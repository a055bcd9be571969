#include "colon3r/tensor/deferred_reads.hpp"

#include <c10/core/GradMode.h>
#include <c10/util/Exception.h>

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <map>
#include <string>

namespace colon3r {

void DeferredReads::Push(Kind kind, const std::vector<double*>& dests, double factor,
                         const at::Tensor& t) {
  TORCH_CHECK(t.defined() && t.numel() == static_cast<int64_t>(dests.size()),
              "DeferredReads: expected ", dests.size(), " value(s), got ",
              t.defined() ? t.numel() : 0);
  c10::NoGradGuard no_grad;
  // A copy queued now (also for a float64 tensor): later in-place changes are not seen.
  values_.push_back(
      t.detach().reshape({-1}).to(at::kDouble, /*non_blocking=*/false, /*copy=*/true));
  for (double* dest : dests) entries_.push_back({kind, dest, factor});
}

void DeferredReads::Read() {
  if (entries_.empty()) {
    RunThen();
    return;
  }
  // One read per device holding values (one in practice; host values cost none). Value j holds
  // the entries [first[j], first[j] + its numel).
  std::vector<double> v(entries_.size());
  std::vector<size_t> first(values_.size());
  std::map<std::string, std::vector<size_t>> by_device;
  for (size_t j = 0, next = 0; j < values_.size(); ++j) {
    first[j] = next;
    next += static_cast<size_t>(values_[j].numel());
    by_device[values_[j].device().str()].push_back(j);
  }
  for (const auto& [device, indices] : by_device) {
    std::vector<at::Tensor> parts;
    for (size_t j : indices) parts.push_back(values_[j]);
    const at::Tensor host = at::cat(parts).cpu();
    const double* h = host.data_ptr<double>();
    for (size_t j : indices) {
      const auto n = static_cast<size_t>(values_[j].numel());
      std::copy(h, h + n, v.begin() + static_cast<std::ptrdiff_t>(first[j]));
      h += n;
    }
  }
  for (size_t i = 0; i < entries_.size(); ++i) {
    const Entry& e = entries_[i];
    switch (e.kind) {
      case Kind::kSet:
        *e.dest = v[i];
        break;
      case Kind::kAdd:
        *e.dest += v[i];
        break;
      case Kind::kSqrt:
        *e.dest = e.factor * std::sqrt(v[i]);
        break;
    }
  }
  RunThen();
}

void DeferredReads::RunThen() {
  // Cleared first: a callback may queue the next stretch's values.
  std::vector<std::function<void()>> then = std::move(then_);
  Clear();
  for (const auto& f : then) f();
}

}  // namespace colon3r
