#pragma once
// A census of the ATen operators a stretch of code dispatches: how many (top-level: those a
// caller issued, not the ones they call inside), how many waits for the device they cause (a
// value read to the host: item(), a copy into CPU memory; a blocking upload from CPU memory), and
// how many bytes their tensor inputs hold (view and metadata operators left out). It turns
// "launch-bound" into numbers: eager LibTorch pays a host cost per operator whatever its size, so
// ops x the measured cost of one is the floor of the host's time, and bytes / bandwidth the floor
// of the device's.
//
//   OpCensus census;                 // counts this thread's operators (and the autograd
//   RunTheWork();                    // engine's threads that inherit its state) until destroyed
//   const OpCounts counts = census.counts();
//
// The counting costs time itself: take a census in untimed runs. Not reentrant: one at a time.
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

namespace colon3r {

struct OpCounts {
  int64_t top_level = 0;      // operators issued by the caller (nested ones not counted)
  int64_t all = 0;            // every operator dispatched, nested ones included
  int64_t syncs = 0;  // waits for the device, nested or not, each once: item(), .cpu(), a
                      // blocking upload (at::tensor(v).to(cuda)), nonzero / boolean indexing,
                      // unique, equal; non_blocking uploads not
  int64_t input_bytes = 0;    // bytes of the top-level non-view operators' tensor inputs
  int64_t backward_nodes = 0;  // autograd nodes the engine ran
  std::map<std::string, int64_t> by_name;  // top-level operator name -> count
  // Where the syncs happened: "top-level operator" or "top-level > the nested one that waited"
  // (aten::to > aten::copy_, aten::index > aten::nonzero) -> count.
  std::map<std::string, int64_t> syncs_by_name;
  // Top-level operators and autograd nodes by the innermost named range open on their thread
  // (RECORD_USER_SCOPE, e.g. "colon3r::source_losses"; "(no range)" outside any, and for the
  // work of an autograd engine thread, which does not see its caller's ranges).
  std::map<std::string, int64_t> ops_by_range, nodes_by_range;

  // The `n` most frequent top-level operators, "name count" each, most frequent first.
  std::vector<std::pair<std::string, int64_t>> Top(size_t n) const;
  OpCounts operator-(const OpCounts& earlier) const;
};

class OpCensus {
 public:
  OpCensus();
  ~OpCensus();
  OpCensus(const OpCensus&) = delete;
  OpCensus& operator=(const OpCensus&) = delete;

  OpCounts counts() const;

 private:
  uint64_t handle_ = 0;
};

// The host time of one small eager CUDA operator (an add on 256 floats, enqueued without waiting),
// in microseconds: the price each top-level operator pays before the device sees it. A median of
// `rounds` rounds of `ops` ops; negative when no CUDA device is present.
double EagerOpHostMicros(int ops = 2000, int rounds = 5);

}  // namespace colon3r
