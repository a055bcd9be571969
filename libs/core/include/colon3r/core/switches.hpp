// Process-wide on / off switches of the fast paths (the fused kernels, the concurrent heads),
// read from the environment so that every process of a run (the services inherit it) can be
// switched without a rebuild, and an A/B benchmark or a failed GPU test can turn one path off.
#pragma once

#include <atomic>

namespace colon3r {

// The start value of a switch from environment variable `name`: `unset` when unset or empty,
// true for "on" / "1", false for "off" / "0"; any other value is refused at once
// (COLON3R_CHECK naming the variable and the values it takes).
bool OnOffFromEnvironment(const char* name, bool unset);

// One such switch: its start value is read from `variable` on first use (not at static
// initialisation, where a refusal could not be reported), then Set() overrides it. Constant-
// initialised, so it can be a namespace-scope object; thread-safe.
class ProcessSwitch {
 public:
  constexpr ProcessSwitch(const char* variable, bool unset) : variable_(variable), unset_(unset) {}
  bool Enabled() const;
  void Set(bool enabled) { state_.store(enabled ? 1 : 0, std::memory_order_relaxed); }

 private:
  const char* variable_;
  bool unset_;
  mutable std::atomic<int> state_{-1};  // -1: not read yet
};

}  // namespace colon3r
