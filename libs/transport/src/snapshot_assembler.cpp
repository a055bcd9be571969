#include <algorithm>
#include <cinttypes>
#include <cstdio>
#include <cstring>
#include <limits>

#include "colon3r/core/logging.hpp"
#include "colon3r/core/safetensors.hpp"
#include "colon3r/tensor/tensor_io.hpp"
#include "colon3r/transport/snapshot.hpp"
#include "colon3r/transport/validate.hpp"

#define XXH_INLINE_ALL
#include <xxhash.h>

namespace colon3r::transport {
namespace {

std::string Hex(uint64_t value) {
  char buffer[19];
  std::snprintf(buffer, sizeof(buffer), "0x%016" PRIx64, value);
  return buffer;
}

std::string SnapshotName(const SnapshotId& id) {
  return "snapshot version " + std::to_string(id.version) + " (update " +
         std::to_string(id.as_of_update) + ")";
}

// Tensors start at multiples of this in the pack buffer, so that received views are aligned for
// any dtype and vector load.
constexpr uint64_t kPackAlignment = 64;

uint64_t ChunkCount(uint64_t total_bytes, uint64_t chunk_bytes) {
  return chunk_bytes == 0 ? 0 : (total_bytes + chunk_bytes - 1) / chunk_bytes;
}

}  // namespace

uint64_t ChunkChecksum(const void* data, size_t size) { return XXH3_64bits(data, size); }

Result<PackedSnapshot> PackSnapshot(const WeightsSnapshot& snapshot, int64_t chunk_bytes,
                                    const std::string& topic) {
  if (chunk_bytes <= 0) {
    return InvalidArgumentError("PackSnapshot: chunk_bytes " + std::to_string(chunk_bytes) +
                                ", expected > 0");
  }
  PackedSnapshot packed;
  WeightsManifestMsg& manifest = packed.manifest;
  manifest.run_id = snapshot.run_id;
  manifest.id = {snapshot.version, snapshot.as_of_update};
  manifest.chunk_bytes = static_cast<uint64_t>(chunk_bytes);
  std::vector<at::Tensor> sources;
  sources.reserve(snapshot.tensors.size());
  uint64_t total = 0;
  for (const auto& [name, tensor] : snapshot.tensors) {
    const std::string where = "topic " + topic + " field tensors[" + name + "]";
    if (!tensor.defined() || tensor.layout() != at::kStrided) {
      return InvalidArgumentError(where + ": undefined or not a dense tensor");
    }
    auto dtype = ToDType(tensor.scalar_type());
    if (!dtype.ok()) {
      return InvalidArgumentError(where + ": dtype " + c10::toString(tensor.scalar_type()) +
                                  " not supported (F32, F64, BF16, F16, I64, I32, U8, BOOL)");
    }
    at::Tensor cpu = tensor.detach();
    if (!cpu.device().is_cpu()) cpu = cpu.to(at::kCPU);
    if (!cpu.is_contiguous()) cpu = cpu.contiguous();
    ManifestEntry entry;
    entry.name = name;
    entry.dtype = DTypeName(*dtype);
    entry.shape = cpu.sizes().vec();
    entry.offset = (total + kPackAlignment - 1) / kPackAlignment * kPackAlignment;
    entry.bytes = static_cast<uint64_t>(cpu.numel()) * cpu.element_size();
    total = entry.offset + entry.bytes;
    manifest.entries.push_back(std::move(entry));
    sources.push_back(std::move(cpu));
  }
  manifest.total_bytes = total;

  // The one copy of the sending side (Cyclone's serialization aside).
  packed.buffer = at::empty({static_cast<int64_t>(total)}, at::kByte);
  uint8_t* base = total > 0 ? packed.buffer.data_ptr<uint8_t>() : nullptr;
  uint64_t cursor = 0;
  for (size_t i = 0; i < sources.size(); ++i) {
    const ManifestEntry& entry = manifest.entries[i];
    if (entry.offset > cursor) std::memset(base + cursor, 0, entry.offset - cursor);
    if (entry.bytes > 0) std::memcpy(base + entry.offset, sources[i].data_ptr(), entry.bytes);
    cursor = entry.offset + entry.bytes;
  }
  const uint64_t chunks = ChunkCount(total, manifest.chunk_bytes);
  manifest.chunk_checksums.resize(chunks);
  packed.chunks.resize(chunks);
  for (uint64_t i = 0; i < chunks; ++i) {
    const uint64_t begin = i * manifest.chunk_bytes;
    const uint64_t size = std::min(manifest.chunk_bytes, total - begin);
    manifest.chunk_checksums[i] = ChunkChecksum(base + begin, size);
    WeightsChunkMsg& chunk = packed.chunks[i];
    chunk.run_id = snapshot.run_id;
    chunk.id = manifest.id;
    chunk.index = static_cast<uint32_t>(i);
    chunk.checksum = manifest.chunk_checksums[i];
    chunk.data = packed.buffer.narrow(0, static_cast<int64_t>(begin), static_cast<int64_t>(size));
  }
  return packed;
}

Status SnapshotAssembler::CheckManifest(const WeightsManifestMsg& m) const {
  const std::string where = "topic " + options_.manifest_topic + " field ";
  const std::string of = " of " + SnapshotName(m.id);
  if (m.total_bytes > options_.max_total_bytes) {
    return InvalidArgumentError(where + "total_bytes: " + std::to_string(m.total_bytes) + of +
                                ", more than the limit of " +
                                std::to_string(options_.max_total_bytes));
  }
  if (m.total_bytes > 0 && m.chunk_bytes == 0) {
    return InvalidArgumentError(where + "chunk_bytes: 0" + of + " with total_bytes " +
                                std::to_string(m.total_bytes));
  }
  const uint64_t chunks = ChunkCount(m.total_bytes, m.chunk_bytes);
  if (m.chunk_checksums.size() != chunks) {
    return InvalidArgumentError(
        where + "chunk_checksums: " + std::to_string(m.chunk_checksums.size()) + " checksums" + of +
        ", expected " + std::to_string(chunks) + " (" + std::to_string(m.total_bytes) +
        " bytes in chunks of " + std::to_string(m.chunk_bytes) + ")");
  }
  for (const ManifestEntry& e : m.entries) {
    const std::string field = where + "entries[" + e.name + "]: ";
    auto dtype = ParseDType(e.dtype);
    if (!dtype.ok()) return InvalidArgumentError(field + "dtype '" + e.dtype + "' unknown" + of);
    uint64_t numel = 1;
    for (int64_t d : e.shape) {
      if (d < 0 || (d > 0 && numel > std::numeric_limits<uint64_t>::max() / 16 / d)) {
        return InvalidArgumentError(field + "shape " + ShapeString(e.shape) + " invalid" + of);
      }
      numel *= static_cast<uint64_t>(d);
    }
    if (numel * DTypeSize(*dtype) != e.bytes) {
      return InvalidArgumentError(field + std::to_string(e.bytes) + " bytes for " + e.dtype + " " +
                                  ShapeString(e.shape) + of + ", expected " +
                                  std::to_string(numel * DTypeSize(*dtype)));
    }
    if (e.offset > m.total_bytes || e.bytes > m.total_bytes - e.offset) {
      return InvalidArgumentError(field + "bytes [" + std::to_string(e.offset) + ", +" +
                                  std::to_string(e.bytes) + ") beyond total_bytes " +
                                  std::to_string(m.total_bytes) + of);
    }
    if (e.offset % DTypeSize(*dtype) != 0) {
      return InvalidArgumentError(field + "offset " + std::to_string(e.offset) +
                                  " not a multiple of the " + e.dtype + " element size" + of);
    }
  }
  return OkStatus();
}

Status SnapshotAssembler::AddManifest(const WeightsManifestMsg& manifest) {
  const std::string& topic = options_.manifest_topic;
  // The newest snapshot this assembler knows of: older ones are stale.
  std::optional<SnapshotId> newest = last_applied_;
  if (manifest_.has_value() && (!newest || *newest < manifest_->id)) newest = manifest_->id;
  if (newest && manifest.id == *newest) return OkStatus();  // the same snapshot again
  if (newest && manifest.id < *newest) {
    if (manifest.id.version < newest->version) {
      return RequireVersion(topic, "version", manifest.id.version, newest->version);
    }
    return RequireVersion(topic, "as_of_update", manifest.id.as_of_update, newest->as_of_update)
        .WithContext(SnapshotName(manifest.id));
  }
  RETURN_IF_ERROR(CheckManifest(manifest));

  manifest_ = manifest;
  buffer_ = at::empty({static_cast<int64_t>(manifest.total_bytes)}, at::kByte);
  have_.assign(manifest.chunk_checksums.size(), false);
  have_count_ = 0;
  if (early_id_ && *early_id_ == manifest.id) {
    for (const auto& [index, chunk] : early_) {
      Status stored = StoreChunk(chunk);
      if (!stored.ok()) {
        GetLogger("transport")
            ->warn("{} (arrived before its manifest; will be re-requested)", stored.message());
      }
    }
  }
  if (!early_id_ || !(manifest.id < *early_id_)) {
    early_.clear();
    early_id_.reset();
  }
  return OkStatus();
}

Status SnapshotAssembler::AddChunk(const WeightsChunkMsg& chunk) {
  const std::string where = "topic " + options_.chunk_topic + " field ";
  const std::string of = "chunk " + std::to_string(chunk.index) + " of " + SnapshotName(chunk.id);
  int64_t size = 0;
  if (chunk.data.defined()) {
    if (chunk.data.scalar_type() != at::kByte || chunk.data.dim() != 1 ||
        !chunk.data.device().is_cpu() || !chunk.data.is_contiguous()) {
      return InvalidArgumentError(where + "data: " + of + " is not a CPU contiguous U8 [n] tensor");
    }
    size = chunk.data.numel();
  }
  const uint64_t computed = ChunkChecksum(size > 0 ? chunk.data.data_ptr() : nullptr, size);
  if (computed != chunk.checksum) {
    return DataLossError(where + "checksum: " + of + ": XXH3 " + Hex(computed) +
                         " of the data, expected " + Hex(chunk.checksum));
  }
  if (last_applied_ && !(*last_applied_ < chunk.id)) return OkStatus();  // already applied
  if (manifest_.has_value()) {
    if (chunk.id == manifest_->id) return StoreChunk(chunk);
    if (chunk.id < manifest_->id) return OkStatus();  // superseded
  }
  // A snapshot whose manifest has not arrived yet (the publisher writes it last).
  if (early_id_ && chunk.id < *early_id_) return OkStatus();
  if (!early_id_ || *early_id_ < chunk.id) {
    early_.clear();
    early_id_ = chunk.id;
  }
  early_[chunk.index] = chunk;
  return OkStatus();
}

Status SnapshotAssembler::StoreChunk(const WeightsChunkMsg& chunk) {
  const WeightsManifestMsg& m = *manifest_;
  const std::string where = "topic " + options_.chunk_topic + " field ";
  const std::string of = "chunk " + std::to_string(chunk.index) + " of " + SnapshotName(chunk.id);
  if (chunk.index >= have_.size()) {
    return OutOfRangeError(where + "index: " + of + ", the manifest has " +
                           std::to_string(have_.size()) + " chunks");
  }
  const uint64_t begin = static_cast<uint64_t>(chunk.index) * m.chunk_bytes;
  const uint64_t expected_size = std::min<uint64_t>(m.chunk_bytes, m.total_bytes - begin);
  const uint64_t size = chunk.data.defined() ? chunk.data.numel() : 0;
  if (size != expected_size) {
    return DataLossError(where + "data: " + of + " has " + std::to_string(size) +
                         " bytes, expected " + std::to_string(expected_size));
  }
  // chunk.checksum is the data's XXH3 (checked in AddChunk); the manifest must agree.
  if (chunk.checksum != m.chunk_checksums[chunk.index]) {
    return DataLossError(where + "checksum: " + of + ": XXH3 " + Hex(chunk.checksum) +
                         " of the data, expected " + Hex(m.chunk_checksums[chunk.index]) +
                         " (manifest)");
  }
  if (have_[chunk.index]) return OkStatus();  // duplicate (a re-request crossed the original)
  if (size > 0) {
    std::memcpy(buffer_.data_ptr<uint8_t>() + begin, chunk.data.data_ptr(), size);
  }
  have_[chunk.index] = true;
  ++have_count_;
  return OkStatus();
}

bool SnapshotAssembler::complete() const {
  return manifest_.has_value() && have_count_ == static_cast<int64_t>(have_.size());
}

std::optional<SnapshotId> SnapshotAssembler::assembling() const {
  if (!manifest_.has_value()) return std::nullopt;
  return manifest_->id;
}

std::vector<uint32_t> SnapshotAssembler::MissingChunks() const {
  std::vector<uint32_t> missing;
  for (size_t i = 0; i < have_.size(); ++i) {
    if (!have_[i]) missing.push_back(static_cast<uint32_t>(i));
  }
  return missing;
}

Result<WeightsSnapshot> SnapshotAssembler::TakeSnapshot() {
  if (!complete()) {
    return FailedPreconditionError(
        manifest_.has_value() ? SnapshotName(manifest_->id) + ": " +
                                    std::to_string(MissingChunks().size()) + " chunk(s) missing"
                              : std::string("no snapshot being assembled"));
  }
  const WeightsManifestMsg& m = *manifest_;
  WeightsSnapshot snapshot;
  snapshot.run_id = m.run_id;
  snapshot.version = m.id.version;
  snapshot.as_of_update = m.id.as_of_update;
  snapshot.tensors.reserve(m.entries.size());
  for (const ManifestEntry& e : m.entries) {
    ASSIGN_OR_RETURN(DType dtype, ParseDType(e.dtype));  // checked by CheckManifest
    ASSIGN_OR_RETURN(at::ScalarType type, ToScalarType(dtype));
    at::Tensor tensor;
    if (e.bytes == 0) {
      tensor = at::empty(e.shape, at::TensorOptions().dtype(type));
    } else {
      // A view of the assembly buffer (aligned: entry offsets are multiples of the element size
      // and the buffer is 64-byte aligned), which the tensors keep alive together.
      tensor = buffer_.narrow(0, static_cast<int64_t>(e.offset), static_cast<int64_t>(e.bytes))
                   .view(type)
                   .view(e.shape);
    }
    snapshot.tensors.emplace_back(e.name, std::move(tensor));
  }
  last_applied_ = m.id;
  manifest_.reset();
  buffer_ = at::Tensor();
  have_.clear();
  have_count_ = 0;
  return snapshot;
}

}  // namespace colon3r::transport
