// DDS topic names of the Colon3R services, in one place (SERVICES.md §2, §3). A topic name, its
// message type (colon3r/transport/messages.hpp, idl/colon3r_messages.idl) and its QoS class
// (colon3r/transport/qos.hpp) go together; writers and readers of one topic must agree on all
// three (Cyclone refuses to match a reader and a writer of different types or of incompatible QoS).
//
//   topic                          message          QoS class  notes
//   colon3r/SourceWindow           WindowMsg        work       images + labels + camera
//   colon3r/TargetWindow           WindowMsg        work       images + camera (labels never sent)
//   colon3r/TeacherPrediction      PredictionMsg    work       stamped with teacher version
//   colon3r/ReliabilityMap         ReliabilityMsg   work
//   colon3r/GateStats              GateStatsMsg     control    S_k, Delta_scale, losses, lr
//   colon3r/GateDecision           GateDecisionMsg  control    the gate is the single writer
//   colon3r/GateLog                GateDecisionMsg  state      the same decisions, for operators
//                                                              (a late monitor sees the last one)
//   colon3r/TeacherWeightsManifest (internal)       state      SnapshotPublisher / Receiver
//   colon3r/TeacherWeightsChunk    (internal)       state      keyed by chunk index
//   colon3r/TeacherWeightsRequest  (internal)       control    re-requests of chunks
//   colon3r/Heartbeat              HeartbeatMsg     status     keyed by service; liveliness 2 s
//   colon3r/Control                ControlMsg       state      the trainer's "update k" requests
//                                                              (a restarted service reads the
//                                                              latest at once)
//   colon3r/LiveWindow             WindowMsg        work       live frames formed into windows;
//                                                              back-pressure reaches the frame
//                                                              queue (drop-oldest), not capture
//   colon3r/MapSummary             MapSummaryMsg    state      the mapper's latest summary
//   colon3r/RunManifest            (services)       state      dataset sizes from ingest
//                                                              (colon3r/service/runtime.hpp)
//
// colon3r/LiveWindow (colon3r-ingest's live path, services/ingest/live_ingest.hpp): a window has
// update = 0, slot = 0, window_index = running number, sequence = source name, start = first frame
// id, tensors images [S,3,H,W] F32, frame_ids [S] I64, timestamps [S] F64 (s), capture_ns [S] I64
// and published_ns [1] I64 (CLOCK_REALTIME). The end-of-stream marker has slot = -1, window_index =
// windows published, update = frames captured, start = frames dropped by the queue, no tensors.
//
// QoS classes (qos.hpp has the exact settings):
//   work     reliable, blocking write (10 s), KEEP_ALL + resource limits, volatile
//   stream   reliable, KEEP_LAST 2 (latest wins), volatile
//   state    reliable, KEEP_LAST 1 per key, transient-local (late joiners get the last one)
//   control  reliable, KEEP_LAST 64, volatile
//   status   reliable, KEEP_LAST 1 per key, volatile, liveliness AUTOMATIC with a 2 s lease
#pragma once

namespace colon3r::transport {

inline constexpr const char kSourceWindowTopic[] = "colon3r/SourceWindow";
inline constexpr const char kTargetWindowTopic[] = "colon3r/TargetWindow";
inline constexpr const char kTeacherPredictionTopic[] = "colon3r/TeacherPrediction";
inline constexpr const char kReliabilityMapTopic[] = "colon3r/ReliabilityMap";
inline constexpr const char kGateStatsTopic[] = "colon3r/GateStats";
inline constexpr const char kGateDecisionTopic[] = "colon3r/GateDecision";
inline constexpr const char kGateLogTopic[] = "colon3r/GateLog";
inline constexpr const char kTeacherWeightsManifestTopic[] = "colon3r/TeacherWeightsManifest";
inline constexpr const char kTeacherWeightsChunkTopic[] = "colon3r/TeacherWeightsChunk";
inline constexpr const char kTeacherWeightsRequestTopic[] = "colon3r/TeacherWeightsRequest";
inline constexpr const char kHeartbeatTopic[] = "colon3r/Heartbeat";
inline constexpr const char kControlTopic[] = "colon3r/Control";
inline constexpr const char kLiveWindowTopic[] = "colon3r/LiveWindow";
inline constexpr const char kMapSummaryTopic[] = "colon3r/MapSummary";

}  // namespace colon3r::transport
