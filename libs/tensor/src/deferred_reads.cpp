#include "colon3r/tensor/deferred_reads.hpp"

#include <c10/core/GradMode.h>
#include <c10/util/Exception.h>

#include <cmath>
#include <map>
#include <string>

namespace colon3r {

void DeferredReads::Push(Kind kind, double* dest, double factor, const at::Tensor& t) {
  TORCH_CHECK(t.defined() && t.numel() == 1, "DeferredReads: expected one value, got ",
              t.defined() ? t.numel() : 0);
  c10::NoGradGuard no_grad;
  // A copy queued now (also for a float64 tensor): later in-place changes are not seen.
  at::Tensor v = t.detach().reshape({1}).to(at::kDouble, /*non_blocking=*/false, /*copy=*/true);
  entries_.push_back({kind, dest, factor});
  values_.push_back(v);
}

void DeferredReads::Sqrts(const std::vector<double*>& dests, const at::Tensor& t) {
  TORCH_CHECK(t.defined() && t.numel() == static_cast<int64_t>(dests.size()),
              "DeferredReads: expected ", dests.size(), " values, got ",
              t.defined() ? t.numel() : 0);
  const at::Tensor flat = t.reshape({-1});
  for (size_t i = 0; i < dests.size(); ++i) Sqrt(dests[i], flat[static_cast<int64_t>(i)]);
}

void DeferredReads::Read() {
  if (entries_.empty()) return;
  // One read per device holding values (one in practice; host values cost none).
  std::vector<double> v(entries_.size());
  std::map<std::string, std::vector<size_t>> by_device;
  for (size_t i = 0; i < values_.size(); ++i) by_device[values_[i].device().str()].push_back(i);
  for (const auto& [device, indices] : by_device) {
    std::vector<at::Tensor> parts;
    for (size_t i : indices) parts.push_back(values_[i]);
    const at::Tensor host = at::cat(parts).cpu();
    const double* h = host.data_ptr<double>();
    for (size_t j = 0; j < indices.size(); ++j) v[indices[j]] = h[j];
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
  Clear();
}

}  // namespace colon3r
