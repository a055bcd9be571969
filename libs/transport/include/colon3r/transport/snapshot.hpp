// Teacher-weight snapshots over DDS, in chunks (SERVICES.md §2-3): a lost fragment costs a chunk of
// a few MiB, not the whole 1 GB snapshot.
//
// Protocol (topics of names.hpp, message structs of messages.hpp):
//  1. The publisher packs the snapshot's tensors into one buffer (one copy; each tensor at a
//     64-byte aligned offset), cuts it into chunks of `chunk_bytes`, computes each chunk's XXH3-64
//     and writes the chunks (TeacherWeightsChunk, keyed by index, state QoS), then the manifest
//     (TeacherWeightsManifest, state QoS: tensor names / dtypes / shapes / offsets, the chunk
//     checksums). The manifest is the commit record: it follows its chunks.
//  2. A receiver collects the chunks of the newest manifest, checks every checksum and assembles
//     the snapshot once all are there. A corrupt chunk is never applied: it is logged ("topic
//     colon3r/TeacherWeightsChunk field checksum: ...") and re-requested (TeacherWeightsRequest,
//     control QoS) at once; chunks still missing `missing_timeout` after the last progress are
//     logged (field index) and re-requested, again every `missing_timeout`.
//  3. The publisher answers requests by re-sending the chunks from its pack buffer (ServeRequests).
// Transient-local durability gives a late-joining receiver the last manifest and the last chunk of
// each index; anything else it lacks it requests. A manifest older than the last applied snapshot
// is rejected (logged as a stale version); the same snapshot again is ignored.
#pragma once

#include <chrono>
#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "colon3r/core/status.hpp"
#include "colon3r/transport/messages.hpp"
#include "colon3r/transport/names.hpp"
#include "colon3r/transport/participant.hpp"
#include "colon3r/transport/qos.hpp"
#include "colon3r/transport/topic.hpp"

namespace colon3r::transport {

class WaitSet;

// XXH3-64 of `size` bytes (the chunk checksum).
uint64_t ChunkChecksum(const void* data, size_t size);

struct SnapshotOptions {
  // Bytes per chunk (the last chunk of a snapshot is shorter). A few MiB: big enough that the
  // per-sample overhead vanishes, small enough that a retransmission is cheap.
  int64_t chunk_bytes = 4 << 20;
  // InvalidArgument naming the field: chunk_bytes outside [1 KiB, 1 GiB].
  Status Validate() const;
};

// The DDS-free packing of SnapshotPublisher::Publish: the manifest and its chunks, which are views
// of `buffer` (U8 [total_bytes], tensors at 64-byte aligned offsets, padding zeroed, so the
// checksums are a function of the tensors alone). InvalidArgument naming `topic` and the tensor for
// what the wire cannot carry (dtype, sparse, undefined). chunk_bytes must be > 0.
struct PackedSnapshot {
  WeightsManifestMsg manifest;
  at::Tensor buffer;
  std::vector<WeightsChunkMsg> chunks;
};
Result<PackedSnapshot> PackSnapshot(const WeightsSnapshot& snapshot, int64_t chunk_bytes,
                                    const std::string& topic = kTeacherWeightsManifestTopic);

// Test-only fault injection for SnapshotPublisher::PublishForTest: -1 = none.
struct FaultInjection {
  int64_t drop_chunk = -1;     // this chunk is not written (a lost chunk)
  int64_t corrupt_chunk = -1;  // this chunk is written with its first byte flipped, checksum kept
};

// Writes snapshots and serves re-requests. Not thread-safe (one thread calls Publish and
// ServeRequests); move-only.
class SnapshotPublisher {
 public:
  static Result<SnapshotPublisher> Create(Participant& participant,
                                          const std::string& manifest_topic,
                                          const std::string& chunk_topic,
                                          const std::string& request_topic,
                                          SnapshotOptions options = {});

  // Packs (CPU, contiguous; any device / layout accepted), chunks, writes chunks then manifest.
  // The pack buffer is kept for re-requests until the next Publish. InvalidArgument for a tensor
  // the wire cannot carry; errors of the writes name the topic.
  Status Publish(const WeightsSnapshot& snapshot);
  // Publish with a fault (tests of the receiver's recovery).
  Status PublishForTest(const WeightsSnapshot& snapshot, const FaultInjection& fault);

  // Takes the pending ChunkRequests and re-sends the requested chunks of the current snapshot
  // (requests for another snapshot or run are logged and ignored; an index out of range is
  // logged). Call it whenever the request reader has data (AttachTo) or periodically.
  Status ServeRequests();
  // Attaches the request reader to `waitset`.
  Status AttachTo(WaitSet& waitset) const;

  // The snapshot currently served (version -1 before the first Publish).
  SnapshotId current() const { return current_id_; }
  // Chunks re-sent by ServeRequests so far.
  int64_t resent_chunks() const { return resent_chunks_; }
  // The manifest of the current snapshot (for tests and tools).
  const WeightsManifestMsg& manifest() const { return packed_.manifest; }

 private:
  SnapshotPublisher(SnapshotOptions options, Writer<WeightsManifestMsg> manifests,
                    Writer<WeightsChunkMsg> chunks, Reader<ChunkRequestMsg> requests);
  Status WriteChunk(uint32_t index, bool corrupt);

  SnapshotOptions options_;
  Writer<WeightsManifestMsg> manifest_writer_;
  Writer<WeightsChunkMsg> chunk_writer_;
  Reader<ChunkRequestMsg> request_reader_;
  SnapshotId current_id_{-1, -1};
  PackedSnapshot packed_;  // of the current snapshot, kept for re-requests
  int64_t resent_chunks_ = 0;
};

// The DDS-free core of SnapshotReceiver: feed it manifests and chunks in any order; it verifies
// and assembles. Pure, deterministic, not thread-safe. Errors name the topic and field with
// the snapshot version, e.g.
//   "topic colon3r/TeacherWeightsChunk field checksum: chunk 3 of snapshot version 5 (update 12):
//    XXH3 0x1234 of the data, expected 0xabcd"
// A manifest may announce at most this many bytes (the assembly buffer is allocated when it
// arrives): VGGT-1B in float32 is 4.7 GB; anything beyond 32 GiB is refused before allocating.
inline constexpr uint64_t kMaxSnapshotBytes = uint64_t{32} << 30;

class SnapshotAssembler {
 public:
  struct Options {
    std::string manifest_topic = kTeacherWeightsManifestTopic;  // named in messages only
    std::string chunk_topic = kTeacherWeightsChunkTopic;
    uint64_t max_total_bytes = kMaxSnapshotBytes;  // larger manifests: InvalidArgument
  };
  SnapshotAssembler() : SnapshotAssembler(Options{}) {}
  explicit SnapshotAssembler(Options options) : options_(std::move(options)) {}

  // Starts assembling `manifest` when it is newer than the snapshot being assembled (chunks that
  // arrived before it are checked against its checksums now). OK and ignored: the snapshot being
  // assembled or the last applied one again. FailedPrecondition (stale version) when older than
  // the last applied snapshot; InvalidArgument when inconsistent (entry beyond total_bytes, a
  // byte count that does not match dtype x shape, checksum count != chunk count, ...).
  Status AddManifest(const WeightsManifestMsg& manifest);
  // Stores a chunk. DataLoss when its data does not hash to its checksum (or to the manifest's),
  // or has the wrong length: it is not stored, re-request it. OK and ignored: a chunk of an older
  // snapshot, or a duplicate. OutOfRange: index beyond the manifest's chunk count. Chunks of a
  // snapshot newer than the manifest are kept (views, no copy) until its manifest arrives (only
  // for the newest such snapshot).
  Status AddChunk(const WeightsChunkMsg& chunk);

  // True when the manifest being assembled has all its chunks.
  bool complete() const;
  // The snapshot being assembled (nullopt when none).
  std::optional<SnapshotId> assembling() const;
  // Chunk indices of the snapshot being assembled still missing (ascending).
  std::vector<uint32_t> MissingChunks() const;
  // Precondition complete(): the snapshot (tensors are views of the assembly buffer), recorded as
  // applied; the assembler is then empty. FailedPrecondition when not complete.
  Result<WeightsSnapshot> TakeSnapshot();
  // The last snapshot returned by TakeSnapshot.
  std::optional<SnapshotId> last_applied() const { return last_applied_; }

 private:
  Status CheckManifest(const WeightsManifestMsg& manifest) const;
  Status StoreChunk(const WeightsChunkMsg& chunk);

  Options options_;
  std::optional<SnapshotId> last_applied_;
  std::optional<WeightsManifestMsg> manifest_;
  at::Tensor buffer_;  // U8 [total_bytes]
  std::vector<bool> have_;
  int64_t have_count_ = 0;
  // Verified chunks of the newest snapshot whose manifest has not arrived yet.
  std::optional<SnapshotId> early_id_;
  std::map<uint32_t, WeightsChunkMsg> early_;
};

struct SnapshotReceiverOptions {
  // Re-request chunks still missing this long after the last progress (and again after as long).
  std::chrono::milliseconds missing_timeout{1000};
  // Named as `requester` in ChunkRequests ("" = the participant's service name).
  std::string requester;
  // InvalidArgument naming the field: missing_timeout <= 0.
  Status Validate() const;
};

// Receives snapshots: Poll() returns each complete, verified snapshot once. Not thread-safe;
// move-only.
class SnapshotReceiver {
 public:
  struct Stats {
    int64_t applied = 0;            // snapshots returned by Poll
    int64_t stale_manifests = 0;    // manifests older than the last applied, rejected
    int64_t corrupt_chunks = 0;     // checksum / length mismatches, not applied
    int64_t requested_chunks = 0;   // chunk indices re-requested
    int64_t rejected_messages = 0;  // other run id or malformed (Reader::rejected)
  };

  // `run_id`: manifests, chunks and requests of another run are dropped ("" = accept any).
  static Result<SnapshotReceiver> Create(Participant& participant,
                                         const std::string& manifest_topic,
                                         const std::string& chunk_topic,
                                         const std::string& request_topic, std::string run_id,
                                         SnapshotReceiverOptions options = {});

  // Takes what arrived, verifies, re-requests corrupt and (after missing_timeout) missing chunks,
  // and returns the snapshot when complete (once); nullopt otherwise. Call it when the readers
  // have data (AttachTo) and at least every missing_timeout while a snapshot is incomplete.
  // Errors: DDS calls only (rejected data is logged and counted, not an error).
  Result<std::optional<WeightsSnapshot>> Poll();
  // Attaches the manifest and chunk readers to `waitset`.
  Status AttachTo(WaitSet& waitset) const;

  const Stats& stats() const { return stats_; }
  const SnapshotAssembler& assembler() const { return assembler_; }

 private:
  SnapshotReceiver(std::string run_id, SnapshotReceiverOptions options,
                   Reader<WeightsManifestMsg> manifests, Reader<WeightsChunkMsg> chunks,
                   Writer<ChunkRequestMsg> requests);
  Status Request(const SnapshotId& id, const std::vector<uint32_t>& indices);

  std::string run_id_;
  SnapshotReceiverOptions options_;
  Reader<WeightsManifestMsg> manifest_reader_;
  Reader<WeightsChunkMsg> chunk_reader_;
  Writer<ChunkRequestMsg> request_writer_;
  SnapshotAssembler assembler_;
  std::chrono::steady_clock::time_point last_progress_;
  Stats stats_;
};

}  // namespace colon3r::transport
