#pragma once
// Scalars that a stretch of GPU work reports (losses, norms, means), read to the host together at
// its end: one device read instead of one per value. Each read of device memory waits for every
// kernel queued before it, so a statistic read in the middle of an update stalls the host until
// the GPU has caught up, and the host's next dispatches no longer overlap the GPU's work.
//
//   DeferredReads reads;
//   reads.Set(&stats.loss, loss);                     // 0-dim tensors, on any device
//   reads.Sqrts({&n.a, &n.b}, squares);               // [2]: n.a = sqrt(squares[0]), ...
//   ...                                               // more work, no sync
//   reads.Read();                                     // one copy to the host; writes the values
//
// The destinations must outlive Read(); each value is the tensor's at the time it was added (a
// copy is queued then: a later in-place change is not seen). Not thread-safe.
#include <ATen/ATen.h>

#include <cstddef>
#include <functional>
#include <vector>

namespace colon3r {

class DeferredReads {
 public:
  // *dest = t, *dest += t, *dest = factor * sqrt(t) for a 0-dim (or one-element) `t`; a tensor of
  // another size throws c10::Error (a programming error, as at::Tensor::item's).
  void Set(double* dest, const at::Tensor& t) { Push(Kind::kSet, {dest}, 1.0, t); }
  void Add(double* dest, const at::Tensor& t) { Push(Kind::kAdd, {dest}, 1.0, t); }
  void Sqrt(double* dest, const at::Tensor& t, double factor = 1.0) {
    Push(Kind::kSqrt, {dest}, factor, t);
  }
  // *dests[i] = sqrt(t[i]), *dests[i] = t[i] for `t` of dests.size() elements (one copy for all).
  void Sqrts(const std::vector<double*>& dests, const at::Tensor& t) {
    Push(Kind::kSqrt, dests, 1.0, t);
  }
  void Sets(const std::vector<double*>& dests, const at::Tensor& t) {
    Push(Kind::kSet, dests, 1.0, t);
  }
  // Work on the values once they are read (a record or message built from them): run by Read()
  // after every destination is written, in the order added.
  void Then(std::function<void()> f) { then_.push_back(std::move(f)); }

  // Copies every value to the host at once (float64; one read per device that holds values) and
  // writes the destinations, in the order they were added; then empty. Nothing pending: no
  // device access.
  void Read();
  void Clear() {
    entries_.clear();
    values_.clear();
    then_.clear();
  }
  size_t size() const { return entries_.size(); }

 private:
  enum class Kind { kSet, kAdd, kSqrt };
  struct Entry {
    Kind kind;
    double* dest;
    double factor;
  };
  // One value per destination of `dests`: t's elements in order.
  void Push(Kind kind, const std::vector<double*>& dests, double factor, const at::Tensor& t);
  void RunThen();

  std::vector<Entry> entries_;       // one per destination
  std::vector<at::Tensor> values_;  // flat float64 copies on their tensors' devices; their
                                    // elements, in order, are entries_
  std::vector<std::function<void()>> then_;
};

}  // namespace colon3r
