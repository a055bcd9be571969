#include "wire.hpp"

#include <limits>

#include "colon3r/core/logging.hpp"
#include "colon3r/core/safetensors.hpp"
#include "colon3r/tensor/tensor_io.hpp"

namespace colon3r::transport::internal {
namespace {

// The C samples hold char* / T* members; a sample being written only points at the message, which
// stays const (Cyclone serializes it without writing to it).
char* Str(const std::string& s) { return const_cast<char*>(s.c_str()); }
std::string FromStr(const char* s) { return s != nullptr ? std::string(s) : std::string(); }

template <typename Seq, typename T>
void PointSeq(Seq* seq, const T* data, size_t size) {
  seq->_length = seq->_maximum = static_cast<uint32_t>(size);
  seq->_buffer = size > 0 ? const_cast<T*>(data) : nullptr;
  seq->_release = false;  // Cyclone must not free what it does not own
}

template <typename T, typename Seq>
std::vector<T> FromSeq(const Seq& seq) {
  if (seq._length == 0 || seq._buffer == nullptr) return {};
  return std::vector<T>(seq._buffer, seq._buffer + seq._length);
}

std::string Where(const std::string& topic, const std::string& field) {
  return "topic " + topic + " field " + field;
}

// `tensor` as a CPU contiguous tensor: itself (no copy) when it already is one.
Result<at::Tensor> CpuContiguous(const at::Tensor& tensor, const std::string& where) {
  if (!tensor.defined()) return InvalidArgumentError(where + ": undefined tensor");
  if (tensor.layout() != at::kStrided) {
    return InvalidArgumentError(where + ": only strided (dense) tensors travel");
  }
  at::Tensor t = tensor.detach();
  if (!t.device().is_cpu()) t = t.to(at::kCPU);
  if (!t.is_contiguous()) t = t.contiguous();
  return t;
}

// Points `seq` at the bytes of CPU contiguous `t`.
Status PointBytes(const at::Tensor& t, const std::string& where, dds_sequence_octet* seq) {
  const uint64_t bytes = static_cast<uint64_t>(t.numel()) * t.element_size();
  if (bytes > std::numeric_limits<uint32_t>::max()) {
    return InvalidArgumentError(where + ": " + std::to_string(bytes) +
                                " bytes, a sequence<octet> carries at most 4294967295");
  }
  PointSeq(seq, static_cast<const uint8_t*>(t.data_ptr()), bytes);
  return OkStatus();
}

Status TensorsToWire(const TensorList& tensors, const std::string& topic, WriteScratch* scratch,
                     dds_sequence_colon3r_msg_Tensor* seq) {
  scratch->tensors.clear();
  scratch->tensors.reserve(tensors.size());
  scratch->wire_tensors.assign(tensors.size(), colon3r_msg_Tensor{});
  for (size_t i = 0; i < tensors.size(); ++i) {
    const auto& [name, tensor] = tensors[i];
    const std::string where = Where(topic, "tensors[" + name + "]");
    ASSIGN_OR_RETURN(at::Tensor cpu, CpuContiguous(tensor, where));
    auto dtype = ToDType(cpu.scalar_type());
    if (!dtype.ok()) {
      return InvalidArgumentError(where + ": dtype " + c10::toString(cpu.scalar_type()) +
                                  " not supported (F32, F64, BF16, F16, I64, I32, U8, BOOL)");
    }
    scratch->tensors.push_back(std::move(cpu));
    const at::Tensor& kept = scratch->tensors.back();
    colon3r_msg_Tensor& wire = scratch->wire_tensors[i];
    wire.name = Str(name);
    wire.dtype = const_cast<char*>(DTypeName(*dtype));
    PointSeq(&wire.shape, kept.sizes().data(), kept.sizes().size());
    RETURN_IF_ERROR(PointBytes(kept, where, &wire.data));
  }
  PointSeq(seq, scratch->wire_tensors.data(), scratch->wire_tensors.size());
  return OkStatus();
}

// Number of elements of `shape` and its byte count for `dtype`; DataLoss on a negative extent or
// an overflow.
Result<uint64_t> CheckedBytes(const std::vector<int64_t>& shape, DType dtype,
                              const std::string& where) {
  uint64_t numel = 1;
  for (int64_t d : shape) {
    if (d < 0) return DataLossError(where + ": negative extent in shape " + ShapeString(shape));
    if (d > 0 && numel > std::numeric_limits<uint64_t>::max() / static_cast<uint64_t>(d)) {
      return DataLossError(where + ": shape " + ShapeString(shape) + " overflows");
    }
    numel *= static_cast<uint64_t>(d);
  }
  if (numel > std::numeric_limits<uint64_t>::max() / DTypeSize(dtype)) {
    return DataLossError(where + ": shape " + ShapeString(shape) + " overflows");
  }
  return numel * DTypeSize(dtype);
}

// A tensor viewing `bytes` of the loaned sample; its deleter drops the loan reference.
at::Tensor LoanedView(uint8_t* bytes, const std::vector<int64_t>& shape, at::ScalarType type,
                      const std::shared_ptr<Loan>& loan) {
  return at::from_blob(
      bytes, shape, [keep = loan](void*) mutable { keep.reset(); },
      at::TensorOptions().dtype(type));
}

Result<at::Tensor> TensorFromWire(const colon3r_msg_Tensor& wire, const std::string& where,
                                  const std::shared_ptr<Loan>& loan) {
  const std::string dtype_name = FromStr(wire.dtype);
  auto dtype = ParseDType(dtype_name);
  if (!dtype.ok()) {
    return DataLossError(where + ": dtype '" + dtype_name +
                         "' unknown (F32, F64, BF16, F16, I64, I32, U8, BOOL)");
  }
  ASSIGN_OR_RETURN(at::ScalarType type, ToScalarType(*dtype));
  const std::vector<int64_t> shape = FromSeq<int64_t>(wire.shape);
  ASSIGN_OR_RETURN(uint64_t bytes, CheckedBytes(shape, *dtype, where));
  if (bytes != wire.data._length) {
    return DataLossError(where + ": " + std::to_string(wire.data._length) + " bytes for " +
                         dtype_name + " " + ShapeString(shape) + ", expected " +
                         std::to_string(bytes));
  }
  if (bytes == 0) return at::empty(shape, at::TensorOptions().dtype(type));
  return LoanedView(wire.data._buffer, shape, type, loan);
}

Result<TensorList> TensorsFromWire(const dds_sequence_colon3r_msg_Tensor& seq,
                                   const std::string& topic, const std::shared_ptr<Loan>& loan) {
  TensorList out;
  out.reserve(seq._length);
  for (uint32_t i = 0; i < seq._length; ++i) {
    const colon3r_msg_Tensor& wire = seq._buffer[i];
    std::string name = FromStr(wire.name);
    ASSIGN_OR_RETURN(at::Tensor tensor,
                     TensorFromWire(wire, Where(topic, "tensors[" + name + "]"), loan));
    out.emplace_back(std::move(name), std::move(tensor));
  }
  return out;
}

void IdToWire(const SnapshotId& id, colon3r_msg_SnapshotId* out) {
  out->version = id.version;
  out->as_of_update = id.as_of_update;
}
SnapshotId IdFromWire(const colon3r_msg_SnapshotId& in) { return {in.version, in.as_of_update}; }

}  // namespace

Loan::~Loan() {
  void* buffer[1] = {sample_};
  const dds_return_t rc = dds_return_loan(reader_->handle(), buffer, 1);
  if (rc < 0) {
    GetLogger("transport")
        ->error("dds_return_loan({}): {} (rc {})", reader_->what(), dds_strretcode(rc), rc);
  }
}

// --- Window ---
Status Wire<WindowMsg>::ToSample(const WindowMsg& msg, const std::string& topic,
                                 WriteScratch* scratch, Sample* out) {
  out->run_id = Str(msg.run_id);
  out->update = msg.update;
  out->slot = msg.slot;
  out->window_index = msg.window_index;
  out->sequence = Str(msg.sequence);
  out->start = msg.start;
  return TensorsToWire(msg.tensors, topic, scratch, &out->tensors);
}
Result<WindowMsg> Wire<WindowMsg>::FromSample(const Sample& in, const std::string& topic,
                                              const std::shared_ptr<Loan>& loan) {
  WindowMsg msg;
  msg.run_id = FromStr(in.run_id);
  msg.update = in.update;
  msg.slot = in.slot;
  msg.window_index = in.window_index;
  msg.sequence = FromStr(in.sequence);
  msg.start = in.start;
  ASSIGN_OR_RETURN(msg.tensors, TensorsFromWire(in.tensors, topic, loan));
  return msg;
}

// --- Prediction ---
Status Wire<PredictionMsg>::ToSample(const PredictionMsg& msg, const std::string& topic,
                                     WriteScratch* scratch, Sample* out) {
  out->run_id = Str(msg.run_id);
  out->update = msg.update;
  out->window_index = msg.window_index;
  out->teacher_version = msg.teacher_version;
  out->weights_update = msg.weights_update;
  return TensorsToWire(msg.tensors, topic, scratch, &out->tensors);
}
Result<PredictionMsg> Wire<PredictionMsg>::FromSample(const Sample& in, const std::string& topic,
                                                      const std::shared_ptr<Loan>& loan) {
  PredictionMsg msg;
  msg.run_id = FromStr(in.run_id);
  msg.update = in.update;
  msg.window_index = in.window_index;
  msg.teacher_version = in.teacher_version;
  msg.weights_update = in.weights_update;
  ASSIGN_OR_RETURN(msg.tensors, TensorsFromWire(in.tensors, topic, loan));
  return msg;
}

// --- ReliabilityMap ---
Status Wire<ReliabilityMsg>::ToSample(const ReliabilityMsg& msg, const std::string& topic,
                                      WriteScratch* scratch, Sample* out) {
  out->run_id = Str(msg.run_id);
  out->update = msg.update;
  out->window_index = msg.window_index;
  out->teacher_version = msg.teacher_version;
  out->teacher_valid = msg.teacher_valid;
  out->reason = Str(msg.reason);
  out->attrs_json = Str(msg.attrs_json);
  return TensorsToWire(msg.tensors, topic, scratch, &out->tensors);
}
Result<ReliabilityMsg> Wire<ReliabilityMsg>::FromSample(const Sample& in, const std::string& topic,
                                                        const std::shared_ptr<Loan>& loan) {
  ReliabilityMsg msg;
  msg.run_id = FromStr(in.run_id);
  msg.update = in.update;
  msg.window_index = in.window_index;
  msg.teacher_version = in.teacher_version;
  msg.teacher_valid = in.teacher_valid;
  msg.reason = FromStr(in.reason);
  msg.attrs_json = FromStr(in.attrs_json);
  ASSIGN_OR_RETURN(msg.tensors, TensorsFromWire(in.tensors, topic, loan));
  return msg;
}

// --- GateStats ---
Status Wire<GateStatsMsg>::ToSample(const GateStatsMsg& msg, const std::string&, WriteScratch*,
                                    Sample* out) {
  out->run_id = Str(msg.run_id);
  out->update = msg.update;
  out->s_k = msg.s_k;
  out->delta_scale = msg.delta_scale;
  out->loss = msg.loss;
  out->lambda_t = msg.lambda_t;
  out->lr = msg.lr;
  out->teacher_version_used = msg.teacher_version_used;
  out->attrs_json = Str(msg.attrs_json);
  return OkStatus();
}
Result<GateStatsMsg> Wire<GateStatsMsg>::FromSample(const Sample& in, const std::string&,
                                                    const std::shared_ptr<Loan>&) {
  GateStatsMsg msg;
  msg.run_id = FromStr(in.run_id);
  msg.update = in.update;
  msg.s_k = in.s_k;
  msg.delta_scale = in.delta_scale;
  msg.loss = in.loss;
  msg.lambda_t = in.lambda_t;
  msg.lr = in.lr;
  msg.teacher_version_used = in.teacher_version_used;
  msg.attrs_json = FromStr(in.attrs_json);
  return msg;
}

// --- GateDecision ---
Status Wire<GateDecisionMsg>::ToSample(const GateDecisionMsg& msg, const std::string&,
                                       WriteScratch*, Sample* out) {
  out->run_id = Str(msg.run_id);
  out->update = msg.update;
  out->action = msg.action;
  out->q = msg.q;
  out->s_k = msg.s_k;
  out->delta_scale = msg.delta_scale;
  out->teacher_version = msg.teacher_version;
  out->accepted = msg.accepted;
  out->rejected = msg.rejected;
  out->sup_ok = msg.sup_ok;
  out->scale_ok = msg.scale_ok;
  return OkStatus();
}
Result<GateDecisionMsg> Wire<GateDecisionMsg>::FromSample(const Sample& in, const std::string&,
                                                          const std::shared_ptr<Loan>&) {
  GateDecisionMsg msg;
  msg.run_id = FromStr(in.run_id);
  msg.update = in.update;
  msg.action = in.action;
  msg.q = in.q;
  msg.s_k = in.s_k;
  msg.delta_scale = in.delta_scale;
  msg.teacher_version = in.teacher_version;
  msg.accepted = in.accepted;
  msg.rejected = in.rejected;
  msg.sup_ok = in.sup_ok;
  msg.scale_ok = in.scale_ok;
  return msg;
}

// --- Heartbeat ---
Status Wire<HeartbeatMsg>::ToSample(const HeartbeatMsg& msg, const std::string&, WriteScratch*,
                                    Sample* out) {
  out->run_id = Str(msg.run_id);
  out->service = Str(msg.service);
  out->pid = msg.pid;
  out->state = Str(msg.state);
  out->update = msg.update;
  out->timestamp_ns = msg.timestamp_ns;
  return OkStatus();
}
Result<HeartbeatMsg> Wire<HeartbeatMsg>::FromSample(const Sample& in, const std::string&,
                                                    const std::shared_ptr<Loan>&) {
  HeartbeatMsg msg;
  msg.run_id = FromStr(in.run_id);
  msg.service = FromStr(in.service);
  msg.pid = in.pid;
  msg.state = FromStr(in.state);
  msg.update = in.update;
  msg.timestamp_ns = in.timestamp_ns;
  return msg;
}

// --- MapSummary ---
Status Wire<MapSummaryMsg>::ToSample(const MapSummaryMsg& msg, const std::string&, WriteScratch*,
                                     Sample* out) {
  out->run_id = Str(msg.run_id);
  out->frames = msg.frames;
  out->windows = msg.windows;
  out->points = msg.points;
  out->fragments = msg.fragments;
  for (int i = 0; i < 3; ++i) {
    out->extent_min[i] = msg.extent_min[i];
    out->extent_max[i] = msg.extent_max[i];
  }
  out->drift_cm = msg.drift_cm;
  out->teacher_version = msg.teacher_version;
  out->dropped_frames = msg.dropped_frames;
  out->latency_ms = msg.latency_ms;
  out->timestamp_ns = msg.timestamp_ns;
  out->attrs_json = Str(msg.attrs_json);
  return OkStatus();
}
Result<MapSummaryMsg> Wire<MapSummaryMsg>::FromSample(const Sample& in, const std::string&,
                                                      const std::shared_ptr<Loan>&) {
  MapSummaryMsg msg;
  msg.run_id = FromStr(in.run_id);
  msg.frames = in.frames;
  msg.windows = in.windows;
  msg.points = in.points;
  msg.fragments = in.fragments;
  for (int i = 0; i < 3; ++i) {
    msg.extent_min[i] = in.extent_min[i];
    msg.extent_max[i] = in.extent_max[i];
  }
  msg.drift_cm = in.drift_cm;
  msg.teacher_version = in.teacher_version;
  msg.dropped_frames = in.dropped_frames;
  msg.latency_ms = in.latency_ms;
  msg.timestamp_ns = in.timestamp_ns;
  msg.attrs_json = FromStr(in.attrs_json);
  return msg;
}

// --- Control ---
Status Wire<ControlMsg>::ToSample(const ControlMsg& msg, const std::string&, WriteScratch*,
                                  Sample* out) {
  out->run_id = Str(msg.run_id);
  out->command = Str(msg.command);
  out->update = msg.update;
  out->attrs_json = Str(msg.attrs_json);
  return OkStatus();
}
Result<ControlMsg> Wire<ControlMsg>::FromSample(const Sample& in, const std::string&,
                                                const std::shared_ptr<Loan>&) {
  ControlMsg msg;
  msg.run_id = FromStr(in.run_id);
  msg.command = FromStr(in.command);
  msg.update = in.update;
  msg.attrs_json = FromStr(in.attrs_json);
  return msg;
}

// --- WeightsManifest ---
Status Wire<WeightsManifestMsg>::ToSample(const WeightsManifestMsg& msg, const std::string&,
                                          WriteScratch* scratch, Sample* out) {
  out->run_id = Str(msg.run_id);
  IdToWire(msg.id, &out->id);
  scratch->entries.assign(msg.entries.size(), colon3r_msg_ManifestEntry{});
  for (size_t i = 0; i < msg.entries.size(); ++i) {
    const ManifestEntry& entry = msg.entries[i];
    colon3r_msg_ManifestEntry& wire = scratch->entries[i];
    wire.name = Str(entry.name);
    wire.dtype = Str(entry.dtype);
    PointSeq(&wire.shape, entry.shape.data(), entry.shape.size());
    wire.offset = entry.offset;
    wire.bytes = entry.bytes;
  }
  PointSeq(&out->entries, scratch->entries.data(), scratch->entries.size());
  PointSeq(&out->chunk_checksums, msg.chunk_checksums.data(), msg.chunk_checksums.size());
  out->chunk_bytes = msg.chunk_bytes;
  out->total_bytes = msg.total_bytes;
  return OkStatus();
}
Result<WeightsManifestMsg> Wire<WeightsManifestMsg>::FromSample(const Sample& in,
                                                                const std::string&,
                                                                const std::shared_ptr<Loan>&) {
  WeightsManifestMsg msg;
  msg.run_id = FromStr(in.run_id);
  msg.id = IdFromWire(in.id);
  msg.entries.reserve(in.entries._length);
  for (uint32_t i = 0; i < in.entries._length; ++i) {
    const colon3r_msg_ManifestEntry& wire = in.entries._buffer[i];
    ManifestEntry entry;
    entry.name = FromStr(wire.name);
    entry.dtype = FromStr(wire.dtype);
    entry.shape = FromSeq<int64_t>(wire.shape);
    entry.offset = wire.offset;
    entry.bytes = wire.bytes;
    msg.entries.push_back(std::move(entry));
  }
  msg.chunk_checksums = FromSeq<uint64_t>(in.chunk_checksums);
  msg.chunk_bytes = in.chunk_bytes;
  msg.total_bytes = in.total_bytes;
  return msg;
}

// --- WeightsChunk ---
Status Wire<WeightsChunkMsg>::ToSample(const WeightsChunkMsg& msg, const std::string& topic,
                                       WriteScratch* scratch, Sample* out) {
  out->run_id = Str(msg.run_id);
  IdToWire(msg.id, &out->id);
  out->index = msg.index;
  out->checksum = msg.checksum;
  const std::string where = Where(topic, "data");
  if (!msg.data.defined()) {
    PointSeq(&out->data, static_cast<const uint8_t*>(nullptr), 0);
    return OkStatus();
  }
  if (msg.data.scalar_type() != at::kByte || msg.data.dim() != 1) {
    return InvalidArgumentError(where + ": expected a U8 [n] tensor");
  }
  scratch->tensors.clear();
  ASSIGN_OR_RETURN(at::Tensor cpu, CpuContiguous(msg.data, where));
  scratch->tensors.push_back(std::move(cpu));
  return PointBytes(scratch->tensors.back(), where, &out->data);
}
Result<WeightsChunkMsg> Wire<WeightsChunkMsg>::FromSample(const Sample& in, const std::string&,
                                                          const std::shared_ptr<Loan>& loan) {
  WeightsChunkMsg msg;
  msg.run_id = FromStr(in.run_id);
  msg.id = IdFromWire(in.id);
  msg.index = in.index;
  msg.checksum = in.checksum;
  const int64_t size = in.data._length;
  msg.data =
      size == 0 ? at::empty({0}, at::kByte) : LoanedView(in.data._buffer, {size}, at::kByte, loan);
  return msg;
}

// --- ChunkRequest ---
Status Wire<ChunkRequestMsg>::ToSample(const ChunkRequestMsg& msg, const std::string&,
                                       WriteScratch*, Sample* out) {
  out->run_id = Str(msg.run_id);
  out->requester = Str(msg.requester);
  IdToWire(msg.id, &out->id);
  PointSeq(&out->indices, msg.indices.data(), msg.indices.size());
  return OkStatus();
}
Result<ChunkRequestMsg> Wire<ChunkRequestMsg>::FromSample(const Sample& in, const std::string&,
                                                          const std::shared_ptr<Loan>&) {
  ChunkRequestMsg msg;
  msg.run_id = FromStr(in.run_id);
  msg.requester = FromStr(in.requester);
  msg.id = IdFromWire(in.id);
  msg.indices = FromSeq<uint32_t>(in.indices);
  return msg;
}

}  // namespace colon3r::transport::internal
