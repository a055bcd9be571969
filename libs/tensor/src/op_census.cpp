#include "colon3r/tensor/op_census.hpp"

#include <ATen/ATen.h>
#include <ATen/record_function.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstring>
#include <mutex>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

#include "colon3r/tensor/torch_compat.hpp"

namespace colon3r {
namespace {

// The one census at a time: its counts, under a mutex (the autograd engine's device threads run
// the callbacks too).
struct CensusState {
  std::mutex mutex;
  OpCounts counts;
};
std::atomic<CensusState*> g_state{nullptr};
thread_local int t_depth = 0;  // operators open on this thread
// The depth of the synchronising operator open on this thread, -1 when none: a sync counts once
// whatever it nests (.cpu() is aten::to > aten::_to_copy > aten::copy_; item() is
// aten::item > aten::_local_scalar_dense).
thread_local int t_sync_depth = -1;
thread_local std::string t_top_name;  // the top-level operator open on this thread
thread_local std::vector<std::string> t_ranges;  // the named ranges open on this thread

const std::string& InnermostRange() {
  static const std::string kNone = "(no range)";
  return t_ranges.empty() ? kNone : t_ranges.back();
}

// Operators that read no tensor memory (views, metadata, allocation).
bool IsViewOrMeta(const char* name) {
  static const std::set<std::string> kViews = {
      "aten::view", "aten::reshape", "aten::_reshape_alias", "aten::select", "aten::narrow",
      "aten::slice", "aten::expand", "aten::expand_as", "aten::unsqueeze", "aten::squeeze",
      "aten::permute", "aten::transpose", "aten::t", "aten::as_strided", "aten::detach",
      "aten::alias", "aten::unbind", "aten::split", "aten::chunk", "aten::view_as",
      "aten::empty", "aten::empty_like", "aten::empty_strided", "aten::resize_",
      "aten::lift_fresh", "aten::set_", "aten::requires_grad_", "aten::_unsafe_view",
      "aten::flatten", "aten::unflatten", "aten::movedim", "aten::diagonal", "aten::split_with_sizes"};
  return kViews.count(name) > 0;
}

int64_t TensorBytes(const c10::IValue& v) {
  if (v.isTensor()) {
    const at::Tensor& t = v.toTensor();
    return t.defined() ? static_cast<int64_t>(t.numel()) * static_cast<int64_t>(t.element_size())
                       : 0;
  }
  if (v.isTensorList()) {
    int64_t sum = 0;
    for (const at::Tensor& t : v.toTensorList().vec()) {
      if (t.defined()) sum += static_cast<int64_t>(t.numel()) * static_cast<int64_t>(t.element_size());
    }
    return sum;
  }
  return 0;
}

// Operators whose output size or value the host learns from the device (their CUDA kernels
// read a count back inside, through no copy_): nonzero (boolean indexing, masked_select), unique,
// equal.
bool ReadsInside(const char* name) {
  static const std::set<std::string> kReads = {
      "aten::_local_scalar_dense", "aten::item", "aten::nonzero", "aten::masked_select",
      "aten::_unique2", "aten::unique_dim", "aten::unique_consecutive", "aten::equal",
      "aten::is_nonzero"};
  return kReads.count(name) > 0;
}

// An operator that makes the host wait for the device: item() (aten::_local_scalar_dense on a
// device tensor), one that reads a size back (nonzero, ...), a copy into CPU memory from a
// device, and a blocking copy from CPU memory to a device (LibTorch synchronises the stream after
// a copy with a CPU side unless it is non_blocking: at::tensor(...).to(cuda) waits for every
// queued kernel like a read does).
bool IsSync(const at::RecordFunction& fn) {
  const char* name = fn.name();
  const auto inputs = fn.inputs();
  if (ReadsInside(name)) {
    return !inputs.empty() && inputs[0].isTensor() && !inputs[0].toTensor().is_cpu();
  }
  if (std::strcmp(name, "aten::copy_") == 0 && inputs.size() >= 2 && inputs[0].isTensor() &&
      inputs[1].isTensor()) {
    const bool to_host = inputs[0].toTensor().is_cpu(), from_host = inputs[1].toTensor().is_cpu();
    if (to_host && !from_host) return true;
    const bool non_blocking = inputs.size() >= 3 && inputs[2].isBool() && inputs[2].toBool();
    return from_host && !to_host && !non_blocking;
  }
  return false;
}

// Depth counts the operators open on this thread; an autograd node does not, so the operators a
// node runs are the backward's top-level ones (what the engine dispatches for it).
// The autograd engine wraps each node it runs in a FUNCTION-scope record of this name: like the
// node itself it is no operator, and the operators inside it are the backward's top-level ones.
bool IsNodeWrapper(const at::RecordFunction& fn) {
  static constexpr char kWrapper[] = "autograd::engine::evaluate_function";
  return std::strncmp(fn.name(), kWrapper, sizeof(kWrapper) - 1) == 0;
}

std::unique_ptr<at::ObserverContext> OnStart(const at::RecordFunction& fn) {
  if (fn.scope() == at::RecordScope::USER_SCOPE) {
    t_ranges.emplace_back(fn.name());
    return nullptr;
  }
  if (fn.scope() == at::RecordScope::FUNCTION && IsNodeWrapper(fn)) return nullptr;
  const bool node = fn.scope() == at::RecordScope::BACKWARD_FUNCTION;
  const int depth = node ? t_depth : t_depth++;
  CensusState* state = g_state.load();
  if (state == nullptr) return nullptr;
  std::lock_guard<std::mutex> lock(state->mutex);
  OpCounts& c = state->counts;
  if (node) {
    ++c.backward_nodes;
    ++c.nodes_by_range[InnermostRange()];
    return nullptr;
  }
  ++c.all;
  if (depth == 0) t_top_name = fn.name();
  if (t_sync_depth < 0 && IsSync(fn)) {
    ++c.syncs;
    ++c.syncs_by_name[depth == 0 ? t_top_name : t_top_name + " > " + fn.name()];
    t_sync_depth = depth;
  }
  if (depth > 0) return nullptr;
  ++c.top_level;
  ++c.by_name[fn.name()];
  ++c.ops_by_range[InnermostRange()];
  if (!IsViewOrMeta(fn.name())) {
    for (const c10::IValue& v : fn.inputs()) c.input_bytes += TensorBytes(v);
  }
  return nullptr;
}

void OnEnd(const at::RecordFunction& fn, at::ObserverContext* /*ctx*/) {
  if (fn.scope() == at::RecordScope::USER_SCOPE) {
    if (!t_ranges.empty()) t_ranges.pop_back();
    return;
  }
  if (fn.scope() == at::RecordScope::BACKWARD_FUNCTION || IsNodeWrapper(fn)) return;
  if (t_depth > 0) --t_depth;
  if (t_depth == t_sync_depth) t_sync_depth = -1;
}

// counts -= earlier, key by key; keys that reach 0 leave.
void SubtractCounts(std::map<std::string, int64_t>& counts,
                    const std::map<std::string, int64_t>& earlier) {
  for (const auto& [name, count] : earlier) {
    auto it = counts.find(name);
    if (it == counts.end()) continue;
    it->second -= count;
    if (it->second == 0) counts.erase(it);
  }
}

}  // namespace

std::vector<std::pair<std::string, int64_t>> OpCounts::Top(size_t n) const {
  std::vector<std::pair<std::string, int64_t>> out(by_name.begin(), by_name.end());
  std::sort(out.begin(), out.end(), [](const auto& a, const auto& b) {
    return a.second != b.second ? a.second > b.second : a.first < b.first;
  });
  if (out.size() > n) out.resize(n);
  return out;
}

OpCounts OpCounts::operator-(const OpCounts& earlier) const {
  OpCounts d = *this;
  d.top_level -= earlier.top_level;
  d.all -= earlier.all;
  d.syncs -= earlier.syncs;
  d.input_bytes -= earlier.input_bytes;
  d.backward_nodes -= earlier.backward_nodes;
  SubtractCounts(d.by_name, earlier.by_name);
  SubtractCounts(d.syncs_by_name, earlier.syncs_by_name);
  SubtractCounts(d.ops_by_range, earlier.ops_by_range);
  SubtractCounts(d.nodes_by_range, earlier.nodes_by_range);
  return d;
}

OpCensus::OpCensus() {
  CensusState* expected = nullptr;
  auto* state = new CensusState();
  if (!g_state.compare_exchange_strong(expected, state)) {
    delete state;
    throw std::logic_error("OpCensus: another census is running (one at a time)");
  }
  // The callbacks of the operators (FUNCTION) and of the autograd nodes (BACKWARD_FUNCTION);
  // thread-local, so other threads' work is not counted, but inherited by the autograd engine's
  // threads that run this thread's backward.
  handle_ = at::addThreadLocalCallback(
      at::RecordFunctionCallback(&OnStart, &OnEnd)
          .needsInputs(true)
          .scopes({at::RecordScope::FUNCTION, at::RecordScope::BACKWARD_FUNCTION,
                   at::RecordScope::USER_SCOPE}));
}

OpCensus::~OpCensus() {
  at::removeCallback(handle_);
  delete g_state.exchange(nullptr);
}

OpCounts OpCensus::counts() const {
  CensusState* state = g_state.load();
  std::lock_guard<std::mutex> lock(state->mutex);
  return state->counts;
}

double EagerOpHostMicros(int ops, int rounds) {
  if (!CudaAvailable()) return -1.0;
  at::Tensor x = at::zeros({256}, at::TensorOptions().device(at::kCUDA));
  std::vector<double> per_op;
  for (int r = 0; r < rounds + 1; ++r) {
    const auto t0 = std::chrono::steady_clock::now();
    for (int i = 0; i < ops; ++i) x = at::add(x, 1.0);
    const auto t1 = std::chrono::steady_clock::now();
    (void)x.sum().item<double>();
    if (r > 0) per_op.push_back(std::chrono::duration<double, std::micro>(t1 - t0).count() / ops);
  }
  std::sort(per_op.begin(), per_op.end());
  return per_op[per_op.size() / 2];
}

}  // namespace colon3r
