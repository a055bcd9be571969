// The teacher schedule of stage 2 (METHOD.md §3, Eqs. 3-5): when the teacher is held, synced to
// the student, or moved towards it by an EMA step, and the gate q_k that decides the last.
//
// Updates are counted from 1 (k = 1..6000). With K_h = GateOptions::hold_updates:
//   k <  K_h  kHold    the teacher stays Theta_0 (teacher_version 0), whatever the statistics;
//   k == K_h  kSync    after the student update, teacher := student once (teacher_version 1);
//   k >  K_h  kAccept  when q_k = [S_k >= tau_sup] * [Delta_scale_k <= tau_scale] = 1: after the
//                      student update, teacher := mu * teacher + (1 - mu) * student (EmaUpdate,
//                      ema.hpp); teacher_version + 1;
//             kReject  when q_k = 0: the teacher is unchanged.
// Both thresholds are inclusive (S_k == tau_sup and Delta_scale_k == tau_scale pass); a NaN S_k
// or Delta_scale_k fails its test, so a window without valid statistics never moves the teacher.
// K_h = 0 means no hold: the sync "at update 0" is the initial copy (teacher = student = Theta_0,
// version 0), so every update k >= 1 is gated and kSync never occurs. K_h = 1: no hold either,
// teacher := student after update 1, gated from update 2.
//
// TeacherGate only decides and counts; the caller applies the decision to the tensors (CopyInto
// for kSync, EmaUpdate with GateOptions::ema_momentum for kAccept).
//
// S_k (METHOD.md §3 [choice]) is the mean reliability weight w of the target microbatch, over all
// pairs and pixels; Delta_scale_k is ScaleDrift (target_losses.hpp) of the student evaluated after
// update k on the same target window against the reference Theta_0.
//
// Thread safety: a TeacherGate is not synchronised; one trainer thread owns it.
#pragma once

#include <cstdint>

#include "colon3r/core/status.hpp"

namespace colon3r::config {
class GateConfig;
}  // namespace colon3r::config

namespace colon3r::training {

struct GateOptions {
  int64_t hold_updates = 500;   // K_h (Eq. 3), >= 0
  double tau_sup = 0.05;        // minimum mean reliability S_k, in [0, 1]
  double tau_scale = 0.15;      // maximum scale drift Delta_scale_k, >= 0
  double ema_momentum = 0.996;  // mu (Eq. 5), in [0, 1]
  // false: q_k = 1 for every k > K_h, whatever S_k and Delta_scale_k (the ungated "ema" baseline
  // of AdaptationConfig.mode); sup_ok / scale_ok are still reported. Not part of GateConfig.
  bool apply_gate = true;

  // config::GateConfig (idl/colon3r_config.proto) field by field (apply_gate stays true); not
  // validated.
  static GateOptions FromConfig(const config::GateConfig& config);
  // InvalidArgument naming the field ("gate.tau_sup: expected a finite value in [0, 1], got 2")
  // for hold_updates < 0, tau_sup outside [0, 1], tau_scale < 0, ema_momentum outside [0, 1], or
  // any of them not finite.
  Status Validate() const;
};

enum class GateAction {
  kHold,    // k < K_h: teacher unchanged
  kSync,    // k == K_h: teacher := student
  kAccept,  // k > K_h, q_k = 1: EMA step
  kReject,  // k > K_h, q_k = 0: teacher unchanged
};

// "hold", "sync", "accept", "reject".
const char* GateActionName(GateAction action);

// One update's decision, with the counters after it (for logs and metrics).
struct GateDecision {
  int64_t update = 0;  // k
  GateAction action = GateAction::kHold;
  bool q = false;               // q_k; false for kHold and kSync
                                // (always true for k > K_h when !options.apply_gate)
  double s_k = 0;               // as passed to Decide
  double delta_scale = 0;       // as passed to Decide
  int64_t teacher_version = 0;  // after this decision: 0 = Theta_0, +1 per sync/accept
  int64_t accepted = 0;         // gated updates (k > K_h) accepted so far, this one included
  int64_t rejected = 0;         // gated updates rejected so far, this one included
  bool sup_ok = false;          // S_k >= tau_sup (false for NaN); evaluated for every k
  bool scale_ok = false;        // Delta_scale_k <= tau_scale (false for NaN); every k
};

// The gate's counters, for checkpoints: Restore(State()) continues identically.
struct GateState {
  int64_t last_update = 0;  // the last k decided; 0 before the first update
  int64_t teacher_version = 0;
  int64_t accepted = 0;
  int64_t rejected = 0;
};

class TeacherGate {
 public:
  // COLON3R_CHECK that options.Validate() is OK (validate configs before constructing).
  explicit TeacherGate(GateOptions options);

  // Decides update `update` from its statistics (see the file comment). Updates must come in
  // order: `update` == last_update() + 1, starting at 1; anything else is a programmer error
  // (COLON3R_CHECK, naming the update expected). For k <= K_h the statistics are recorded but
  // ignored, so a caller may pass NaN there.
  GateDecision Decide(int64_t update, double s_k, double delta_scale);

  int64_t last_update() const { return state_.last_update; }
  int64_t teacher_version() const { return state_.teacher_version; }
  int64_t accepted() const { return state_.accepted; }
  int64_t rejected() const { return state_.rejected; }
  const GateOptions& options() const { return options_; }

  GateState State() const { return state_; }
  // Restores counters saved by State(). InvalidArgument (the gate unchanged) when the state is
  // not one this schedule can reach: a negative field, accepted + rejected != the number of gated
  // updates max(0, last_update - K_h), or teacher_version != accepted + (1 if the sync at K_h >= 1
  // has happened) — e.g. a checkpoint written under another hold_updates.
  Status Restore(const GateState& state);

 private:
  GateOptions options_;
  GateState state_;
};

}  // namespace colon3r::training
