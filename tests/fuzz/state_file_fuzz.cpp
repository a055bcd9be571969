// Fuzz target: a resumable state file (checkpoints/<mode>.state.safetensors of the trainer,
// <mode>.gate.state.safetensors of the gate service) as a restarted process reads it: the
// 'update' and 'fingerprint' metadata (StateCheckpointer::Read), the gate's counters
// (ParseGateMetadata, then TeacherGate::Restore), and the tensors restored into parameters of
// fixed shapes (RestoreTensors). Beyond "no crash", what the reader accepts must mean what it
// says (a violation aborts, which libFuzzer reports as a finding):
//   - an accepted file written back by StateCheckpointer::Write reads again as the same update,
//     metadata and tensors (bit for bit);
//   - accepted gate metadata is non-negative and survives GateMetadataJson -> ParseGateMetadata.
#include <cstdio>
#include <cstdlib>
#include <cstring>

#include <ATen/ATen.h>

#include "colon3r/adaptation/checkpointer.hpp"
#include "colon3r/adaptation/trainer_state.hpp"
#include "colon3r/tensor/tensor_io.hpp"
#include "colon3r/training/gate.hpp"
#include "fuzz_target.hpp"

namespace {

using colon3r::adaptation::GateMetadata;
using colon3r::adaptation::StateCheckpointer;
using colon3r::adaptation::StateFile;

constexpr const char kFingerprint[] = "fuzz:0123456789abcdef";

void Require(bool ok, const char* what) {
  if (ok) return;
  std::fprintf(stderr, "state_file: property violated: %s\n", what);
  std::abort();
}

bool SameBits(const at::Tensor& a, const at::Tensor& b) {
  if (a.scalar_type() != b.scalar_type() || a.sizes() != b.sizes()) return false;
  const at::Tensor x = a.contiguous(), y = b.contiguous();
  return std::memcmp(x.data_ptr(), y.data_ptr(), x.numel() * x.element_size()) == 0;
}

// The parameters a restored student would copy into (shapes fixed; names as the trainer's).
colon3r::model::NamedTensors Params() {
  return {{"lora.A", at::zeros({2, 3})}, {"lora.B", at::zeros({3, 2})}, {"head.bias", at::zeros({4})}};
}

void CheckRoundTrip(const StateFile& s) {
  std::vector<std::pair<std::string, at::Tensor>> tensors(s.tensors.begin(), s.tensors.end());
  auto metadata = s.metadata;
  metadata.erase("update");
  metadata.erase("fingerprint");
  const std::string again = colon3r::fuzz::ScratchFile("", ".again.safetensors");
  const StateCheckpointer writer(again, kFingerprint);
  Require(writer.Write(s.update, tensors, metadata).ok(), "an accepted state can be written back");
  auto reread = writer.Read();
  Require(reread.ok() && reread->has_value(), "a state written back can be read");
  const StateFile& r = **reread;
  Require(r.update == s.update, "the update survives a round trip");
  auto written = r.metadata, read = s.metadata;  // "update" is compared as the number it means
  written.erase("update");
  read.erase("update");
  Require(written == read, "the metadata survive a round trip");
  Require(r.tensors.size() == s.tensors.size(), "every tensor survives a round trip");
  for (const auto& [name, t] : s.tensors) {
    const auto it = r.tensors.find(name);
    Require(it != r.tensors.end() && SameBits(t, it->second), "tensors survive bit for bit");
  }
}

}  // namespace

COLON3R_FUZZ_TARGET(state_file) {
  const std::string path = colon3r::fuzz::ScratchFile(
      std::string_view(reinterpret_cast<const char*>(data), size), ".state.safetensors");
  const StateCheckpointer checkpointer(path, kFingerprint);
  auto state = checkpointer.Read();
  if (!state.ok() || !state->has_value()) return false;
  const StateFile& s = **state;
  Require(s.update >= 0, "an accepted update is non-negative");
  bool ok = true;
  if (s.metadata.count("gate")) {
    auto gate = colon3r::adaptation::ParseGateMetadata(s, path);
    if (gate.ok()) {
      const GateMetadata& g = *gate;
      Require(g.gate.last_update >= 0 && g.gate.teacher_version >= 0 && g.gate.accepted >= 0 &&
                  g.gate.rejected >= 0 && g.teacher_weights_update >= 0,
              "accepted gate counters are non-negative");
      StateFile copy;
      copy.metadata["gate"] = colon3r::adaptation::GateMetadataJson(g);
      auto again = colon3r::adaptation::ParseGateMetadata(copy, path);
      Require(again.ok() && again->gate.last_update == g.gate.last_update &&
                  again->gate.teacher_version == g.gate.teacher_version &&
                  again->gate.accepted == g.gate.accepted &&
                  again->gate.rejected == g.gate.rejected &&
                  again->teacher_weights_update == g.teacher_weights_update,
              "gate metadata survive a round trip");
      colon3r::training::GateOptions options;
      options.hold_updates = 2;
      colon3r::training::TeacherGate restored(options);
      ok = restored.Restore(g.gate).ok();
    } else {
      ok = false;
    }
  }
  if (!colon3r::adaptation::WithPrefix(s.tensors, "student.").empty()) {  // a trainer's state
    ok = colon3r::adaptation::RestoreTensors(Params(), s.tensors, "student.", path).ok() && ok;
  }
  CheckRoundTrip(s);
  return ok;
}

// A trainer's state after update 3 (K_h = 2: one sync, one accepted) and a gate service's.
COLON3R_FUZZ_SEEDS(state_file) {
  std::vector<colon3r::fuzz::Seed> seeds;
  GateMetadata g;
  g.gate = {3, 2, 1, 0};
  g.teacher_weights_update = 3;
  const auto write = [&](const std::string& name,
                         const std::vector<std::pair<std::string, at::Tensor>>& tensors) {
    const std::string path = colon3r::fuzz::ScratchFile("", "." + name);
    if (!StateCheckpointer(path, kFingerprint)
             .Write(3, tensors, {{"gate", colon3r::adaptation::GateMetadataJson(g)}})
             .ok()) {
      return;
    }
    std::FILE* f = std::fopen(path.c_str(), "rb");
    if (!f) return;
    std::string bytes;
    char buffer[4096];
    for (size_t n; (n = std::fread(buffer, 1, sizeof buffer, f)) > 0;) bytes.append(buffer, n);
    std::fclose(f);
    seeds.push_back({name, bytes});
  };
  std::vector<std::pair<std::string, at::Tensor>> tensors;
  for (const auto& [name, t] : Params()) {
    tensors.emplace_back("student." + name, at::arange(t.numel(), at::kFloat).reshape(t.sizes()));
  }
  tensors.emplace_back("adamw.step", at::tensor({int64_t{3}}));
  write("trainer.state.safetensors", tensors);
  write("gate.state.safetensors", {});
  return seeds;
}
