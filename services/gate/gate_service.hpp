// The gate service: subscribes GateStats, decides with training::TeacherGate, persists the
// decision (log line, then the atomic state file) before publishing GateDecision (for the trainer
// and the teacher) and GateLog (for operators). A GateStats of an update already decided (the
// trainer restarted from an older state file, or a lost decision) is answered with the stored
// decision; one beyond the next update is rejected and logged.
//
// It also serves the operators' dashboard (dashboard.hpp: /metrics, /api/state, a live page) on
// pipeline.dashboard.bind:port, localhost by default.
//
// Files: <run>/logs/<mode>.gate.jsonl (one decision per line),
//        <run>/checkpoints/<mode>.gate.state.safetensors (counters, no tensors) and
//        <run>/dashboard.url (the dashboard's URL, once it listens).
#pragma once

#include "colon3r/core/status.hpp"
#include "colon3r/service/runtime.hpp"

namespace colon3r::service {

Status RunGate(ServiceContext& context);

}  // namespace colon3r::service
