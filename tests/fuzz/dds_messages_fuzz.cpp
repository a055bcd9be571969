// Fuzz target: what a service does with a received DDS message. The first byte picks the path:
//   0  a TargetWindow sample (the idlc C struct, as Cyclone hands it over after its own CDR checks)
//      converted by the transport (dtype names, shapes whose byte size overflows or differs from
//      the data, empty tensors), then every tensor read;
//   1  the same for a ReliabilityMap sample (plus its JSON attributes and reason);
//   2  a teacher-weights snapshot: a manifest (entries with offsets and byte counts, dtypes,
//      shapes, chunk size, total size, checksums) and chunks in any order through the
//      SnapshotAssembler, and the assembled tensors read when it completes.
// The rest is a little-endian record (ByteReader below); seeds are encoded from real messages
// (PackSnapshot of a small snapshot, a real window). The C structs come from the transport's
// private wire.hpp: this target is the only code outside libs/transport that sees them.
#include <algorithm>
#include <cstring>
#include <deque>

#include "colon3r/transport/names.hpp"
#include "colon3r/transport/snapshot.hpp"
#include "fuzz_target.hpp"
#include "wire.hpp"

namespace {

using namespace colon3r::transport;  // NOLINT: the target is about this one library

class ByteReader {
 public:
  ByteReader(const uint8_t* data, size_t size) : p_(data), n_(size) {}
  template <typename T>
  T Int() {
    T v{};
    const size_t k = std::min(sizeof(T), n_);
    std::memcpy(&v, p_, k);
    Skip(k);
    return v;
  }
  // Up to `max` bytes, as many as the record says and the input has.
  std::string Bytes(size_t max) {
    const size_t k = std::min<size_t>({Int<uint32_t>(), max, n_});
    std::string s(reinterpret_cast<const char*>(p_), k);
    Skip(k);
    return s;
  }

 private:
  void Skip(size_t k) {
    p_ += k;
    n_ -= k;
  }
  const uint8_t* p_;
  size_t n_;
};

class ByteWriter {
 public:
  template <typename T>
  void Int(T v) {
    out_.append(reinterpret_cast<const char*>(&v), sizeof(T));
  }
  void Bytes(const std::string& s) {
    Int<uint32_t>(static_cast<uint32_t>(s.size()));
    out_ += s;
  }
  std::string out_;
};

constexpr size_t kMaxString = 256, kMaxData = 1 << 16;

// Owns what a C sample points into (deques: pointers stay valid as they grow).
struct SampleStore {
  std::deque<std::string> strings;
  std::deque<std::vector<int64_t>> shapes;
  std::deque<std::string> data;
  std::vector<colon3r_msg_Tensor> tensors;
  char* Keep(std::string s) {
    strings.push_back(std::move(s));
    return strings.back().data();
  }
};

dds_sequence_colon3r_msg_Tensor ReadTensors(ByteReader& r, SampleStore& store) {
  const int n = r.Int<uint8_t>() % 9;
  store.tensors.resize(n);
  for (int i = 0; i < n; ++i) {
    colon3r_msg_Tensor& t = store.tensors[i];
    t.name = store.Keep(r.Bytes(kMaxString));
    t.dtype = store.Keep(r.Bytes(16));
    std::vector<int64_t>& shape = store.shapes.emplace_back(r.Int<uint8_t>() % 9);
    for (int64_t& d : shape) d = r.Int<int64_t>();
    t.shape = {static_cast<uint32_t>(shape.size()), static_cast<uint32_t>(shape.size()),
               shape.data(), false};
    std::string& bytes = store.data.emplace_back(r.Bytes(kMaxData));
    t.data = {static_cast<uint32_t>(bytes.size()), static_cast<uint32_t>(bytes.size()),
              reinterpret_cast<uint8_t*>(bytes.data()), false};
  }
  return {static_cast<uint32_t>(n), static_cast<uint32_t>(n), store.tensors.data(), false};
}

bool ReadAll(const TensorList& tensors) {
  for (const auto& [name, t] : tensors) {
    if (t.numel() > 0) (void)t.to(at::kDouble).sum().item<double>();
  }
  return true;
}

bool FuzzWindow(ByteReader& r) {
  SampleStore store;
  colon3r_msg_Window s{};
  s.run_id = store.Keep(r.Bytes(kMaxString));
  s.update = r.Int<int64_t>();
  s.window_index = r.Int<int64_t>();
  s.tensors = ReadTensors(r, store);
  auto msg = internal::Wire<WindowMsg>::FromSample(s, kTargetWindowTopic, nullptr);
  return msg.ok() && ReadAll(msg->tensors);
}

bool FuzzReliability(ByteReader& r) {
  SampleStore store;
  colon3r_msg_ReliabilityMap s{};
  s.run_id = store.Keep(r.Bytes(kMaxString));
  s.teacher_version = r.Int<int64_t>();
  s.teacher_valid = r.Int<uint8_t>() & 1;
  s.reason = store.Keep(r.Bytes(kMaxString));
  s.attrs_json = store.Keep(r.Bytes(kMaxData));
  s.tensors = ReadTensors(r, store);
  auto msg = internal::Wire<ReliabilityMsg>::FromSample(s, kReliabilityMapTopic, nullptr);
  return msg.ok() && ReadAll(msg->tensors);
}

// Chunk and manifest checksums: computed (mode 0, so the fuzzer gets past them) or as given.
bool FuzzSnapshot(ByteReader& r) {
  WeightsManifestMsg m;
  m.run_id = "run";
  m.id = {r.Int<int64_t>(), r.Int<int64_t>()};
  m.chunk_bytes = r.Int<uint64_t>();
  m.total_bytes = r.Int<uint64_t>();
  for (int i = r.Int<uint8_t>() % 17; i > 0; --i) {
    ManifestEntry& e = m.entries.emplace_back();
    e.name = r.Bytes(kMaxString);
    e.dtype = r.Bytes(16);
    e.shape.resize(r.Int<uint8_t>() % 9);
    for (int64_t& d : e.shape) d = r.Int<int64_t>();
    e.offset = r.Int<uint64_t>();
    e.bytes = r.Int<uint64_t>();
  }
  std::vector<WeightsChunkMsg> chunks;
  for (int i = r.Int<uint8_t>() % 17; i > 0; --i) {
    WeightsChunkMsg& c = chunks.emplace_back();
    c.run_id = m.run_id;
    c.id = m.id;
    c.index = r.Int<uint32_t>();
    const bool computed = r.Int<uint8_t>() == 0;
    const uint64_t given = r.Int<uint64_t>();
    const std::string bytes = r.Bytes(kMaxData);
    c.data = at::empty({static_cast<int64_t>(bytes.size())}, at::kByte);
    if (!bytes.empty()) std::memcpy(c.data.data_ptr(), bytes.data(), bytes.size());
    c.checksum = computed ? ChunkChecksum(bytes.data(), bytes.size()) : given;
  }
  const int given_checksums = r.Int<uint8_t>();
  if (given_checksums == 0) {  // the chunks' own, in index order
    std::vector<const WeightsChunkMsg*> sorted;
    for (const auto& c : chunks) sorted.push_back(&c);
    std::sort(sorted.begin(), sorted.end(), [](auto a, auto b) { return a->index < b->index; });
    for (const auto* c : sorted) m.chunk_checksums.push_back(c->checksum);
  } else {
    for (int i = given_checksums % 17; i > 0; --i) m.chunk_checksums.push_back(r.Int<uint64_t>());
  }
  SnapshotAssembler::Options options;
  options.max_total_bytes = 64 << 20;  // the fuzzer's malloc limit is 1 GiB
  SnapshotAssembler assembler(options);
  const bool manifest_first = r.Int<uint8_t>() & 1;
  bool ok = !manifest_first || assembler.AddManifest(m).ok();
  for (const auto& c : chunks) ok = assembler.AddChunk(c).ok() && ok;
  if (!manifest_first) ok = assembler.AddManifest(m).ok() && ok;
  if (!assembler.complete()) return false;
  auto snapshot = assembler.TakeSnapshot();
  return ok && snapshot.ok() && ReadAll(snapshot->tensors);
}

void EncodeTensors(ByteWriter& w, const TensorList& tensors) {
  w.Int<uint8_t>(static_cast<uint8_t>(tensors.size()));
  for (const auto& [name, t] : tensors) {
    w.Bytes(name);
    w.Bytes(t.scalar_type() == at::kFloat ? "F32" : "U8");
    w.Int<uint8_t>(static_cast<uint8_t>(t.dim()));
    for (int64_t d : t.sizes()) w.Int<int64_t>(d);
    w.Bytes(std::string(static_cast<const char*>(t.data_ptr()), t.nbytes()));
  }
}

}  // namespace

COLON3R_FUZZ_TARGET(dds_messages) {
  if (size == 0) return false;
  ByteReader r(data + 1, size - 1);
  switch (data[0] % 3) {
    case 0:
      return FuzzWindow(r);
    case 1:
      return FuzzReliability(r);
    default:
      return FuzzSnapshot(r);
  }
}

COLON3R_FUZZ_SEEDS(dds_messages) {
  std::vector<colon3r::fuzz::Seed> seeds;
  const TensorList tensors = {{"images", at::rand({2, 3, 4, 5})},
                              {"valid", at::ones({2, 4, 5}, at::kByte)}};
  ByteWriter window;
  window.Int<uint8_t>(0);
  window.Bytes("run-a");
  window.Int<int64_t>(3);
  window.Int<int64_t>(7);
  EncodeTensors(window, tensors);
  seeds.push_back({"window", window.out_});

  ByteWriter rel;
  rel.Int<uint8_t>(1);
  rel.Bytes("run-a");
  rel.Int<int64_t>(2);
  rel.Int<uint8_t>(1);
  rel.Bytes("");
  rel.Bytes("{\"w_seq\":true,\"s_k\":0.5}");
  EncodeTensors(rel, {{"weights", at::rand({2, 4, 5})}});
  seeds.push_back({"reliability", rel.out_});

  WeightsSnapshot snapshot{"run", 5, 12, {{"a", at::rand({300})}, {"b", at::rand({7, 9})}}};
  auto packed = PackSnapshot(snapshot, 1024);
  if (packed.ok()) {
    const WeightsManifestMsg& m = packed->manifest;
    ByteWriter w;
    w.Int<uint8_t>(2);
    w.Int<int64_t>(m.id.version);
    w.Int<int64_t>(m.id.as_of_update);
    w.Int<uint64_t>(m.chunk_bytes);
    w.Int<uint64_t>(m.total_bytes);
    w.Int<uint8_t>(static_cast<uint8_t>(m.entries.size()));
    for (const ManifestEntry& e : m.entries) {
      w.Bytes(e.name);
      w.Bytes(e.dtype);
      w.Int<uint8_t>(static_cast<uint8_t>(e.shape.size()));
      for (int64_t d : e.shape) w.Int<int64_t>(d);
      w.Int<uint64_t>(e.offset);
      w.Int<uint64_t>(e.bytes);
    }
    w.Int<uint8_t>(static_cast<uint8_t>(packed->chunks.size()));
    for (const WeightsChunkMsg& c : packed->chunks) {
      w.Int<uint32_t>(c.index);
      w.Int<uint8_t>(0);
      w.Int<uint64_t>(0);
      w.Bytes(std::string(static_cast<const char*>(c.data.data_ptr()), c.data.numel()));
    }
    w.Int<uint8_t>(0);  // manifest checksums: the chunks'
    w.Int<uint8_t>(1);  // manifest first
    seeds.push_back({"snapshot", w.out_});
  }
  return seeds;
}
