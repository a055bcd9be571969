// What every Colon3R service process shares (SERVICES.md §4): its command line, the configuration
// (the same file `colon3r adapt` reads, with its `pipeline { ... }` block), one named spdlog
// logger, the DDS participant of the pipeline's domain and profile, SIGTERM / SIGINT handling,
// heartbeats, and the run-wide control channel the trainer drives:
//
//   topic colon3r/Control     (state QoS, the trainer writes)  "update" k, "done"
//   topic colon3r/RunManifest (state QoS, ingest writes)       window counts and size
//
// A service's main() is ServiceMain("teacher", argc, argv, &RunTeacher).
#pragma once

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>

#include "colon3r/adaptation/run.hpp"
#include "colon3r/core/status.hpp"
#include "colon3r/idl/colon3r_config.pb.h"
#include "colon3r/transport/messages.hpp"
#include "colon3r/transport/participant.hpp"
#include "colon3r/transport/topic.hpp"
#include "colon3r/transport/waitset.hpp"

namespace spdlog {
class logger;
}  // namespace spdlog

namespace colon3r::service {

inline constexpr const char kRunManifestTopic[] = "colon3r/RunManifest";

// The per-service block of the pipeline configuration (`ingest`, `teacher`, ...).
const config::ServiceConfig& ServiceConfigOf(const config::PipelineConfig& pipeline,
                                             const std::string& service);

// Where colon3r-mapper writes the live map (and the dashboard finds its map.png): map.dir, else
// <run.dir>/maps/live-<adaptation.mode> (one run directory holds the runs of several modes).
std::string LiveMapDir(const config::Colon3rConfig& config);

// The run id of a configuration: pipeline.run_id, else "<mode>@<digest of run.dir>".
std::string DefaultRunId(const config::Colon3rConfig& config);

struct ServiceContext {
  std::string name;
  config::Colon3rConfig config;
  std::string run_id;
  bool pipelined = false;
  std::string device;  // this service's device text (pipeline.<name>.device or run.device)
  adaptation::AdaptationRunOptions run_options;
  std::shared_ptr<spdlog::logger> log;
  std::unique_ptr<transport::ShutdownSignal> shutdown;
  std::optional<transport::Participant> participant;
  std::optional<transport::GuardCondition> stop;  // triggered on SIGTERM / SIGINT

  std::chrono::milliseconds request_timeout() const;
};

// Publishes this service's heartbeat (status QoS, liveliness): at most once a second unless the
// state changes ("starting", "ready", "working", "done", "failed").
class Heartbeat {
 public:
  static Result<Heartbeat> Create(ServiceContext& context);
  Status Beat(const std::string& state, int64_t update = 0);

 private:
  explicit Heartbeat(transport::Writer<transport::HeartbeatMsg> writer, std::string run_id,
                     std::string name)
      : writer_(std::move(writer)), run_id_(std::move(run_id)), name_(std::move(name)) {}
  transport::Writer<transport::HeartbeatMsg> writer_;
  std::string run_id_, name_, state_;
  std::chrono::steady_clock::time_point last_{};
};

// The trainer's latest instruction as the other services read it.
struct ControlState {
  bool done = false;
  int64_t update = 0;           // the update the trainer works on
  int64_t attempt = 0;          // bumped when the trainer asks again (a lost answer)
  int64_t teacher_version = 0;  // lockstep: the version update `update`'s teacher must have
  int64_t incarnation = 0;      // the trainer process (changes when it restarts)
  int64_t prefetch = 0;         // windows ahead the trainer accepts (0 in lockstep)
};

// The trainer's request for update `s.update` (colon3r/Control, command "update"; `done` is not
// part of it) and back. InvalidArgument naming the topic and field for another command or for
// attributes that are not a JSON object of integers; an attribute left out reads as 0.
transport::ControlMsg ToUpdateRequest(const std::string& run_id, const ControlState& s);
Result<ControlState> FromUpdateRequest(const transport::ControlMsg& m);

// What ingest serves (colon3r/RunManifest): the trainer checks it against its own configuration.
struct RunManifest {
  int64_t source_windows = 0, target_windows = 0, frames = 0, height = 0, width = 0;
};
transport::ControlMsg ToRunManifestMsg(const std::string& run_id, const RunManifest& m);
// InvalidArgument naming the topic and field for attributes that are missing or not integers.
Result<RunManifest> FromRunManifestMsg(const transport::ControlMsg& m);

// Reads colon3r/Control; Poll() folds every new sample into state().
class ControlReader {
 public:
  static Result<ControlReader> Create(ServiceContext& context);
  // True when something changed. Malformed attrs are logged (topic, field) and ignored.
  Result<bool> Poll();
  const ControlState& state() const { return state_; }
  transport::Reader<transport::ControlMsg>& reader() { return reader_; }

 private:
  explicit ControlReader(transport::Reader<transport::ControlMsg> reader,
                         std::shared_ptr<spdlog::logger> log)
      : reader_(std::move(reader)), log_(std::move(log)) {}
  transport::Reader<transport::ControlMsg> reader_;
  std::shared_ptr<spdlog::logger> log_;
  ControlState state_;
};

// Parses --config, --run-id, --adapt-mode, --init, --pipeline-mode, initialises logging and DDS
// and runs `run`; logs the error and returns 1 when it fails, 0 on success (or a clean stop).
int ServiceMain(const std::string& name, int argc, char** argv,
                const std::function<Status(ServiceContext&)>& run);

}  // namespace colon3r::service
