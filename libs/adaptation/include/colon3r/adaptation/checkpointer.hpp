// The files a training run or a service keeps under its run directory, written so that a kill at
// any instant loses nothing already written and a restart continues exactly:
//   - a state file (safetensors: named tensors + string metadata, written atomically) that
//     records the update it was written after and the fingerprint of the configuration that
//     wrote it; every service with state (trainer, gate) keeps one through a StateCheckpointer;
//   - a JSON-lines log (one object per update) that a resumed run cuts back to its state file's
//     update before appending;
//   - a progress line with rate and ETA.
// Fingerprints use a stable 64-bit FNV-1a digest (the same value on every machine and build,
// unlike std::hash).
#pragma once

#include <ATen/ATen.h>
#include <nlohmann/json.hpp>

#include <chrono>
#include <cstdint>
#include <fstream>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "colon3r/core/status.hpp"
#include "colon3r/training/gate.hpp"

namespace spdlog {
class logger;
}  // namespace spdlog

namespace colon3r::config {
class Colon3rConfig;
}  // namespace colon3r::config

namespace colon3r::adaptation {

// FNV-1a 64 of `bytes` as 16 lower-case hex digits.
std::string StableDigest(const std::string& bytes);

// "<name>:<digest>" of what must match for a resume to be exact: the configuration without the
// fields that do not change results (logging, run.checkpoint_every, the pipeline placement, the
// map, the study around the run).
std::string ConfigFingerprint(const config::Colon3rConfig& config, const std::string& name);

struct StateFile {
  int64_t update = 0;
  std::map<std::string, at::Tensor> tensors;
  std::map<std::string, std::string> metadata;  // includes "update" and "fingerprint"
};

// The gate's counters as a state file keeps them (metadata "gate", JSON), with the update the
// teacher's tensors date from (trainer) or 0 (gate service).
struct GateMetadata {
  training::GateState gate;
  int64_t teacher_weights_update = 0;
};
std::string GateMetadataJson(const GateMetadata& metadata);
// DataLoss naming `file` and the field for metadata that is missing, not JSON, or of another type
// (each counter a non-negative integer); TeacherGate::Restore checks that the counters are reachable.
Result<GateMetadata> ParseGateMetadata(const StateFile& state, const std::string& file);

class StateCheckpointer {
 public:
  StateCheckpointer() = default;
  StateCheckpointer(std::string path, std::string fingerprint)
      : path_(std::move(path)), fingerprint_(std::move(fingerprint)) {}

  // nullopt when the file does not exist. DataLoss for a file without 'update' metadata;
  // FailedPrecondition naming the file when another configuration wrote it.
  Result<std::optional<StateFile>> Read() const;
  // Atomic: a reader sees the previous file or this one, never a part.
  Status Write(int64_t update, const std::vector<std::pair<std::string, at::Tensor>>& tensors,
               std::map<std::string, std::string> metadata = {}) const;

  const std::string& path() const { return path_; }
  const std::string& fingerprint() const { return fingerprint_; }

 private:
  std::string path_, fingerprint_;
};

// Tensors of `all` whose key starts with `prefix`, with the prefix removed.
std::map<std::string, at::Tensor> WithPrefix(const std::map<std::string, at::Tensor>& all,
                                             const std::string& prefix);

class RunLog {
 public:
  // Keeps the lines of updates <= keep_through (later ones are from after the state file; a
  // line cut by a kill ends the kept part) and opens the file for appending.
  static Result<RunLog> Open(const std::string& path, int64_t keep_through);
  Status Write(const nlohmann::json& line);  // one line, flushed
  const std::string& path() const { return path_; }

 private:
  std::string path_;
  std::unique_ptr<std::ofstream> out_;
};

// A progress line about every 5% (and at the first and last update): rate, ETA and the latest
// values, through the logger named `stage`.
class Progress {
 public:
  Progress(std::string stage, int64_t first, int64_t total);
  void Update(int64_t k, const std::string& values);
  double Elapsed() const;

 private:
  std::shared_ptr<spdlog::logger> log_;
  std::string stage_;
  int64_t first_, total_, every_;
  std::chrono::steady_clock::time_point start_;
};

}  // namespace colon3r::adaptation
