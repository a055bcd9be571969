// The C++ side of the DDS messages of idl/colon3r_messages.idl. Services fill and read these
// structs; Writer<Msg> / Reader<Msg> (topic.hpp) convert them to and from the wire.
//
// Tensors on the wire: {name, dtype, shape, bytes}, dtype as in safetensors ("F32", "F64", "BF16",
// "F16", "I64", "I32", "U8", "BOOL"), bytes row-major in the host's (little-endian) order.
//
// Copies (one on each side):
//  * Writer: the message's sequence<octet> points at the tensor's own memory (no copy) while
//    dds_write serializes it (the one copy). A tensor that is not on the CPU or not contiguous is
//    first made a CPU contiguous tensor (a copy only then). The caller keeps ownership.
//  * Reader: Cyclone deserializes the wire data into a sample it lends to the reader (the one
//    copy); each received tensor is an at::from_blob view of that loaned sample, whose deleter
//    returns the loan (dds_return_loan) when the last tensor of the sample is destroyed. So:
//      - a received tensor may outlive the Take() result, the Reader, the Participant, in any
//        order (it keeps the DDS reader alive through its loan; a reader whose Reader object is
//        gone drops what still arrives), and may be moved to another thread; destroying it from
//        any thread is safe;
//      - it aliases DDS memory: write to it only if no other tensor of that sample is in use,
//        and clone() it to keep a small tensor without pinning the whole sample;
//      - the payload is 16-byte aligned (malloc), so every dtype's view is aligned.
//    Empty tensors (a 0 in the shape) are fresh at::empty tensors, not views.
//  * Doubles and floats travel bit for bit (NaN and infinities included).
#pragma once

#include <ATen/ATen.h>

#include <cstdint>
#include <array>
#include <string>
#include <utility>
#include <vector>

#include "colon3r/core/status.hpp"

namespace colon3r::transport {

using NamedTensor = std::pair<std::string, at::Tensor>;
using TensorList = std::vector<NamedTensor>;

// The tensor called `name`, or nullptr when absent (the first one if names repeat).
const at::Tensor* FindTensor(const TensorList& tensors, const std::string& name);

// "F32" etc. for a dtype the wire carries; InvalidArgument naming the ScalarType otherwise.
Result<std::string> WireDtypeName(at::ScalarType type);
// Inverse of WireDtypeName; InvalidArgument listing the accepted names.
Result<at::ScalarType> WireScalarType(const std::string& dtype);

// SourceWindow / TargetWindow: window `window_index` of sequence `sequence`, frames from `start`,
// for slot `slot` of update `update`. Tensors e.g. images [S,3,H,W] F32, intrinsics [S,3,3],
// extrinsics [S,3,4] (world-to-camera, OpenCV axes), labels on the source side only.
struct WindowMsg {
  std::string run_id;
  int64_t update = 0;
  int32_t slot = 0;
  int64_t window_index = 0;
  std::string sequence;
  int64_t start = 0;
  TensorList tensors;
};

// TeacherPrediction for one target window, by the teacher of `teacher_version` whose weights are
// those after update `weights_update`.
struct PredictionMsg {
  std::string run_id;
  int64_t update = 0;
  int64_t window_index = 0;
  int64_t teacher_version = 0;
  int64_t weights_update = 0;
  TensorList tensors;
};

// ReliabilityMap of one target window; `teacher_valid` false with a `reason` when the teacher's
// prediction was unusable. `attrs_json`: free-form JSON object of scalars.
struct ReliabilityMsg {
  std::string run_id;
  int64_t update = 0;
  int64_t window_index = 0;
  int64_t teacher_version = 0;
  bool teacher_valid = false;
  std::string reason;
  TensorList tensors;
  std::string attrs_json;
};

// GateStats of update `update` (S_k, Delta_scale, loss, lambda_t, lr as the trainer measured).
struct GateStatsMsg {
  std::string run_id;
  int64_t update = 0;
  double s_k = 0, delta_scale = 0, loss = 0, lambda_t = 0, lr = 0;
  int64_t teacher_version_used = 0;
  std::string attrs_json;
};

// GateDecision (and GateLog) of update `update`; `action` is the gate's action code.
struct GateDecisionMsg {
  std::string run_id;
  int64_t update = 0;
  int32_t action = 0;
  bool q = false;
  double s_k = 0, delta_scale = 0;
  int64_t teacher_version = 0, accepted = 0, rejected = 0;
  bool sup_ok = false, scale_ok = false;
};

// MapSummary: what the mapper has built so far. `extent_min` / `extent_max`: bounds of the fused
// cloud in the map frame; `drift_cm`: the sum of the chain links' inlier RMS residuals (error
// accumulated along the chain); `latency_ms`: capture -> map update of the latest window;
// `dropped_frames`: frames the live source dropped because its bounded queue was full.
struct MapSummaryMsg {
  std::string run_id;
  int64_t frames = 0, windows = 0, points = 0, fragments = 0;
  std::array<double, 3> extent_min{}, extent_max{};
  double drift_cm = 0;
  int64_t teacher_version = 0, dropped_frames = 0;
  double latency_ms = 0;
  int64_t timestamp_ns = 0;
  std::string attrs_json;
};

// Heartbeat of service `service` (the key: one live instance per service).
struct HeartbeatMsg {
  std::string run_id;
  std::string service;
  int64_t pid = 0;
  std::string state;
  int64_t update = 0;
  int64_t timestamp_ns = 0;
};

struct ControlMsg {
  std::string run_id;
  std::string command;
  int64_t update = 0;
  std::string attrs_json;
};

// A teacher-weight snapshot (trainable tensors only): what SnapshotPublisher sends and
// SnapshotReceiver assembles (snapshot.hpp). Identified by (version, as_of_update).
struct WeightsSnapshot {
  std::string run_id;
  int64_t version = 0;
  int64_t as_of_update = 0;
  TensorList tensors;
};

// --- The pieces a snapshot travels as (snapshot.hpp sends and assembles them; services use
// SnapshotPublisher / SnapshotReceiver rather than these topics directly). ---

// (version, as_of_update), ordered lexicographically: a later snapshot compares greater.
struct SnapshotId {
  int64_t version = 0;
  int64_t as_of_update = 0;
  friend bool operator==(const SnapshotId& a, const SnapshotId& b) {
    return a.version == b.version && a.as_of_update == b.as_of_update;
  }
  friend bool operator!=(const SnapshotId& a, const SnapshotId& b) { return !(a == b); }
  friend bool operator<(const SnapshotId& a, const SnapshotId& b) {
    return a.version != b.version ? a.version < b.version : a.as_of_update < b.as_of_update;
  }
};

// One tensor inside the packed snapshot buffer: bytes [offset, offset + bytes).
struct ManifestEntry {
  std::string name;
  std::string dtype;
  std::vector<int64_t> shape;
  uint64_t offset = 0;
  uint64_t bytes = 0;
};

// TeacherWeightsManifest: the packed buffer of `total_bytes` is cut into chunks of `chunk_bytes`
// (the last one shorter); chunk i's XXH3-64 is chunk_checksums[i].
struct WeightsManifestMsg {
  std::string run_id;
  SnapshotId id;
  std::vector<ManifestEntry> entries;
  std::vector<uint64_t> chunk_checksums;
  uint64_t chunk_bytes = 0;
  uint64_t total_bytes = 0;
};

// TeacherWeightsChunk: bytes [index * chunk_bytes, + data.numel()) of snapshot `id`; `data` is a
// U8 [n] CPU tensor (received: a view of the loaned sample, see above); `checksum` its XXH3-64.
struct WeightsChunkMsg {
  std::string run_id;
  SnapshotId id;
  uint32_t index = 0;
  uint64_t checksum = 0;
  at::Tensor data;
};

// TeacherWeightsRequest: `requester` asks for chunks `indices` of snapshot `id` again.
struct ChunkRequestMsg {
  std::string run_id;
  std::string requester;
  SnapshotId id;
  std::vector<uint32_t> indices;
};

}  // namespace colon3r::transport
