#include "colon3r/training/gate.hpp"

#include <cmath>
#include <sstream>
#include <string>

#include "colon3r/core/check.hpp"
#include "colon3r/idl/colon3r_config.pb.h"

namespace colon3r::training {
namespace {

std::string Num(double v) {
  std::ostringstream os;
  os << v;
  return os.str();
}

Status CheckUnit(double value, const char* field) {
  if (!(std::isfinite(value) && value >= 0.0 && value <= 1.0)) {
    return InvalidArgumentError(std::string(field) + ": expected a finite value in [0, 1], got " +
                                Num(value));
  }
  return OkStatus();
}

}  // namespace

GateOptions GateOptions::FromConfig(const config::GateConfig& config) {
  GateOptions options;
  options.hold_updates = config.hold_updates();
  options.tau_sup = config.tau_sup();
  options.tau_scale = config.tau_scale();
  options.ema_momentum = config.ema_momentum();
  return options;
}

Status GateOptions::Validate() const {
  if (hold_updates < 0) {
    return InvalidArgumentError("gate.hold_updates: expected >= 0, got " +
                                std::to_string(hold_updates));
  }
  RETURN_IF_ERROR(CheckUnit(tau_sup, "gate.tau_sup"));
  if (!(std::isfinite(tau_scale) && tau_scale >= 0.0)) {
    return InvalidArgumentError("gate.tau_scale: expected a finite value >= 0, got " +
                                Num(tau_scale));
  }
  RETURN_IF_ERROR(CheckUnit(ema_momentum, "gate.ema_momentum"));
  return OkStatus();
}

const char* GateActionName(GateAction action) {
  switch (action) {
    case GateAction::kHold:
      return "hold";
    case GateAction::kSync:
      return "sync";
    case GateAction::kAccept:
      return "accept";
    case GateAction::kReject:
      return "reject";
  }
  return "unknown";
}

TeacherGate::TeacherGate(GateOptions options) : options_(options) {
  const Status status = options_.Validate();
  COLON3R_CHECK(status.ok()) << status.ToString();
}

GateDecision TeacherGate::Decide(int64_t update, double s_k, double delta_scale) {
  COLON3R_CHECK(update == state_.last_update + 1)
      << "TeacherGate::Decide: expected update " << state_.last_update + 1 << ", got " << update;
  GateDecision d;
  d.update = update;
  d.s_k = s_k;
  d.delta_scale = delta_scale;
  // Comparisons with NaN are false, so NaN fails both tests.
  d.sup_ok = s_k >= options_.tau_sup;
  d.scale_ok = delta_scale <= options_.tau_scale;
  const int64_t hold = options_.hold_updates;
  if (update < hold) {
    d.action = GateAction::kHold;
  } else if (update == hold) {
    d.action = GateAction::kSync;
    state_.teacher_version += 1;
  } else {
    d.q = !options_.apply_gate || (d.sup_ok && d.scale_ok);
    if (d.q) {
      d.action = GateAction::kAccept;
      state_.teacher_version += 1;
      state_.accepted += 1;
    } else {
      d.action = GateAction::kReject;
      state_.rejected += 1;
    }
  }
  state_.last_update = update;
  d.teacher_version = state_.teacher_version;
  d.accepted = state_.accepted;
  d.rejected = state_.rejected;
  return d;
}

Status TeacherGate::Restore(const GateState& state) {
  const std::string seen = "GateState{last_update=" + std::to_string(state.last_update) +
                           ", teacher_version=" + std::to_string(state.teacher_version) +
                           ", accepted=" + std::to_string(state.accepted) +
                           ", rejected=" + std::to_string(state.rejected) + "}";
  if (state.last_update < 0 || state.teacher_version < 0 || state.accepted < 0 ||
      state.rejected < 0) {
    return InvalidArgumentError(seen + ": expected every field >= 0");
  }
  const int64_t hold = options_.hold_updates;
  const int64_t gated = state.last_update > hold ? state.last_update - hold : 0;
  if (state.accepted + state.rejected != gated) {
    return InvalidArgumentError(seen + ": expected accepted + rejected = " + std::to_string(gated) +
                                " gated updates after K_h = " + std::to_string(hold));
  }
  const int64_t synced = (hold >= 1 && state.last_update >= hold) ? 1 : 0;
  if (state.teacher_version != state.accepted + synced) {
    return InvalidArgumentError(seen + ": expected teacher_version = accepted + " +
                                std::to_string(synced) + " (sync at K_h = " + std::to_string(hold) +
                                ")");
  }
  state_ = state;
  return OkStatus();
}

}  // namespace colon3r::training
