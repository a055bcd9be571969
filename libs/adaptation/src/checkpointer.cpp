#include "colon3r/adaptation/checkpointer.hpp"

#include <charconv>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "colon3r/core/file_util.hpp"
#include "colon3r/core/json_fields.hpp"
#include "colon3r/core/logging.hpp"
#include "colon3r/core/safetensors.hpp"
#include "colon3r/idl/colon3r_config.pb.h"
#include "colon3r/tensor/tensor_io.hpp"

namespace colon3r::adaptation {
namespace fs = std::filesystem;

namespace {

std::string Seconds(double s) {
  if (!std::isfinite(s) || s < 0) return "?";
  const int64_t t = static_cast<int64_t>(std::llround(s));
  std::ostringstream o;
  if (t >= 3600) o << t / 3600 << "h";
  if (t >= 60) o << (t / 60) % 60 << "m";
  o << t % 60 << "s";
  return o.str();
}

}  // namespace

std::string StableDigest(const std::string& bytes) {
  uint64_t h = 0xcbf29ce484222325ULL;
  for (unsigned char c : bytes) {
    h ^= c;
    h *= 0x100000001b3ULL;
  }
  char out[17];
  std::snprintf(out, sizeof(out), "%016llx", static_cast<unsigned long long>(h));
  return out;
}

std::string ConfigFingerprint(const config::Colon3rConfig& config, const std::string& name) {
  config::Colon3rConfig c = config;
  c.clear_logging();
  c.mutable_run()->clear_checkpoint_every();
  c.clear_pipeline();
  c.clear_map();
  c.clear_study();  // which seeds, modes and held-out sets a study has does not change a run
  std::string text;
  c.SerializeToString(&text);
  return name + ":" + StableDigest(text);
}

Result<std::optional<StateFile>> StateCheckpointer::Read() const {
  std::error_code ec;
  if (!fs::exists(path_, ec)) return std::optional<StateFile>();
  ASSIGN_OR_RETURN(SafetensorsFile file, SafetensorsFile::Open(path_));
  StateFile s;
  s.metadata = file.metadata();
  auto it = s.metadata.find("update");
  if (it == s.metadata.end()) return DataLossError(path_ + ": state file has no 'update' metadata");
  // Digits only (strtoll would take " +3" and saturate 20 digits to INT64_MAX).
  const std::string& text = it->second;
  const auto [end, error] = std::from_chars(text.data(), text.data() + text.size(), s.update);
  if (text.empty() || text[0] == '-' || error != std::errc() || end != text.data() + text.size()) {
    return DataLossError(path_ + ": metadata 'update' = \"" + it->second +
                         "\": expected a non-negative integer");
  }
  auto fp = s.metadata.find("fingerprint");
  if (fp == s.metadata.end() || fp->second != fingerprint_) {
    return FailedPreconditionError(
        path_ + ": the state file was written by a run with another configuration (model, data "
                "or schedule); delete it or use another run.dir");
  }
  ASSIGN_OR_RETURN(s.tensors, ReadSafetensorsFile(path_));
  return std::optional<StateFile>(std::move(s));
}

Status StateCheckpointer::Write(int64_t update,
                                const std::vector<std::pair<std::string, at::Tensor>>& tensors,
                                std::map<std::string, std::string> metadata) const {
  metadata["update"] = std::to_string(update);
  metadata["fingerprint"] = fingerprint_;
  return WriteSafetensorsFile(path_, tensors, metadata);
}

std::string GateMetadataJson(const GateMetadata& m) {
  return nlohmann::json{{"last_update", m.gate.last_update},
                        {"teacher_version", m.gate.teacher_version},
                        {"accepted", m.gate.accepted},
                        {"rejected", m.gate.rejected},
                        {"teacher_weights_update", m.teacher_weights_update}}
      .dump();
}

Result<GateMetadata> ParseGateMetadata(const StateFile& state, const std::string& file) {
  const auto it = state.metadata.find("gate");
  if (it == state.metadata.end()) return DataLossError(file + ": state file has no 'gate' metadata");
  ASSIGN_OR_RETURN(const JsonFields f,
                   JsonFields::Parse(it->second, file + ": metadata 'gate'", StatusCode::kDataLoss));
  GateMetadata m;
  ASSIGN_OR_RETURN(m.gate.last_update, f.Int("last_update"));
  ASSIGN_OR_RETURN(m.gate.teacher_version, f.Int("teacher_version"));
  ASSIGN_OR_RETURN(m.gate.accepted, f.Int("accepted"));
  ASSIGN_OR_RETURN(m.gate.rejected, f.Int("rejected"));
  ASSIGN_OR_RETURN(m.teacher_weights_update, f.Int("teacher_weights_update", 0));
  for (const auto& [name, v] : {std::pair{"last_update", m.gate.last_update},
                                {"teacher_version", m.gate.teacher_version},
                                {"accepted", m.gate.accepted},
                                {"rejected", m.gate.rejected},
                                {"teacher_weights_update", m.teacher_weights_update}}) {
    if (v < 0) {
      return DataLossError(file + ": metadata 'gate' field '" + name + "' = " +
                           std::to_string(v) + ": expected >= 0");
    }
  }
  return m;
}

std::map<std::string, at::Tensor> WithPrefix(const std::map<std::string, at::Tensor>& all,
                                             const std::string& prefix) {
  std::map<std::string, at::Tensor> out;
  for (const auto& [k, t] : all) {
    if (k.rfind(prefix, 0) == 0) out.emplace(k.substr(prefix.size()), t);
  }
  return out;
}

Result<RunLog> RunLog::Open(const std::string& path, int64_t keep_through) {
  std::string kept;
  std::ifstream in(path);
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty()) continue;
    nlohmann::json j = nlohmann::json::parse(line, nullptr, /*allow_exceptions=*/false);
    if (j.is_discarded() || !j.contains("update") || !j["update"].is_number_integer()) break;
    if (j["update"].get<int64_t>() > keep_through) break;
    kept += line + "\n";
  }
  in.close();
  RETURN_IF_ERROR(WriteFileAtomically(path, kept));
  RunLog log;
  log.path_ = path;
  log.out_ = std::make_unique<std::ofstream>(path, std::ios::app);
  if (!*log.out_) return IoError("cannot append to '" + path + "'");
  return log;
}

Status RunLog::Write(const nlohmann::json& j) {
  *out_ << j.dump() << "\n";
  out_->flush();
  if (!*out_) return IoError("cannot write to '" + path_ + "'");
  return OkStatus();
}

Progress::Progress(std::string stage, int64_t first, int64_t total)
    : log_(GetLogger(stage)),
      stage_(std::move(stage)),
      first_(first),
      total_(total),
      start_(std::chrono::steady_clock::now()) {
  every_ = std::max<int64_t>(1, total / 20);
}

void Progress::Update(int64_t k, const std::string& values) {
  if (k % every_ != 0 && k != total_ && k != first_ + 1) return;
  const double elapsed = Elapsed();
  const double rate = (k - first_) / std::max(elapsed, 1e-9);
  log_->info("{} {}/{} ({:.0f}%) {:.2f} upd/s ETA {} {}", stage_, k, total_, 100.0 * k / total_,
             rate, Seconds((total_ - k) / rate), values);
}

double Progress::Elapsed() const {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
}

}  // namespace colon3r::adaptation
