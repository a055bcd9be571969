// The mapper service: the global map of the live stream (SERVICES.md §3, issue 11). It holds the
// teacher (Theta_0 + the run's LoRA, on pipeline.mapper.device) and applies every TeacherWeights
// snapshot the trainer publishes, so the map is predicted by the adapting teacher; it predicts
// each colon3r/LiveWindow, chains and fuses it into the map (colon3r::mapping), publishes
// colon3r/MapSummary (state QoS: late joiners get the latest) and writes the map directory
// (map.dir, default <run.dir>/maps/live-<adaptation mode>) every map.write_every windows and at
// the end: the live stream's end-of-stream marker, the trainer's "done", or a stop. A looping
// source restarts its frame ids: the finished pass is written and a new map begins.
//
// Why the mapper predicts the windows itself instead of consuming TeacherPrediction: the map needs
// every consecutive live window (the teacher predicts the trainer's sampled target windows), and
// a second consumer of the teacher's work queue would either slow lockstep training or break its
// bit-exactness. Following the snapshots gives the same weights without touching the teacher.
//
// Latency, logged per window and carried in MapSummary: capture of the window's last frame (the
// ingest host's CLOCK_REALTIME) -> the map updated with the window (this host's clock; synchronise
// the clocks with NTP / PTP when they run on different machines).
#pragma once

#include "colon3r/core/status.hpp"
#include "colon3r/service/runtime.hpp"

namespace colon3r::service {

Status RunMapper(ServiceContext& context);

}  // namespace colon3r::service
