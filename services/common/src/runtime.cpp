#include "colon3r/service/runtime.hpp"

#include <spdlog/spdlog.h>
#include <unistd.h>

#include <exception>
#include <filesystem>
#include <functional>

#include <nlohmann/json.hpp>

#include "colon3r/adaptation/checkpointer.hpp"
#include "colon3r/core/cpu_kernels.hpp"
#include "colon3r/core/config.hpp"
#include "colon3r/core/file_util.hpp"
#include "colon3r/core/flags.hpp"
#include "colon3r/core/json_fields.hpp"
#include "colon3r/core/logging.hpp"
#include "colon3r/service/supervisor.hpp"
#include "colon3r/transport/names.hpp"
#include "colon3r/transport/qos.hpp"

namespace colon3r::service {

const config::ServiceConfig& ServiceConfigOf(const config::PipelineConfig& p,
                                             const std::string& service) {
  if (service == "ingest") return p.ingest();
  if (service == "teacher") return p.teacher();
  if (service == "reliability") return p.reliability();
  if (service == "student") return p.student();
  if (service == "gate") return p.gate();
  if (service == "mapper") return p.mapper();
  return config::ServiceConfig::default_instance();
}

std::string LiveMapDir(const config::Colon3rConfig& config) {
  if (!config.map().dir().empty()) return config.map().dir();
  const std::filesystem::path run_dir = config.run().dir();
  return (run_dir / "maps" / ("live-" + config.adaptation().mode())).string();
}

std::string DefaultRunId(const config::Colon3rConfig& config) {
  if (!config.pipeline().run_id().empty()) return config.pipeline().run_id();
  return config.adaptation().mode() + "@" + adaptation::StableDigest(config.run().dir());
}

std::chrono::milliseconds ServiceContext::request_timeout() const {
  return std::chrono::milliseconds(
      static_cast<int64_t>(config.pipeline().request_timeout_s() * 1000.0));
}

Result<Heartbeat> Heartbeat::Create(ServiceContext& c) {
  ASSIGN_OR_RETURN(auto writer, transport::Writer<transport::HeartbeatMsg>::Create(
                                    *c.participant, transport::kHeartbeatTopic,
                                    transport::QosClass::kStatus));
  return Heartbeat(std::move(writer), c.run_id, c.name);
}

Status Heartbeat::Beat(const std::string& state, int64_t update) {
  const auto now = std::chrono::steady_clock::now();
  if (state == state_ && now - last_ < std::chrono::seconds(1)) return OkStatus();
  transport::HeartbeatMsg m;
  m.run_id = run_id_;
  m.service = name_;
  m.pid = getpid();
  m.state = state;
  m.update = update;
  m.timestamp_ns = std::chrono::duration_cast<std::chrono::nanoseconds>(
                       std::chrono::system_clock::now().time_since_epoch())
                       .count();
  state_ = state;
  last_ = now;
  return writer_.Write(m);
}

Result<ControlReader> ControlReader::Create(ServiceContext& c) {
  ASSIGN_OR_RETURN(auto reader, transport::Reader<transport::ControlMsg>::Create(
                                    *c.participant, transport::kControlTopic,
                                    transport::QosClass::kState, c.run_id));
  return ControlReader(std::move(reader), c.log);
}

transport::ControlMsg ToUpdateRequest(const std::string& run_id, const ControlState& s) {
  transport::ControlMsg m;
  m.run_id = run_id;
  m.command = "update";
  m.update = s.update;
  m.attrs_json = nlohmann::json{{"attempt", s.attempt},
                                {"teacher_version", s.teacher_version},
                                {"incarnation", s.incarnation},
                                {"prefetch", s.prefetch}}
                     .dump();
  return m;
}

Result<ControlState> FromUpdateRequest(const transport::ControlMsg& m) {
  const std::string topic = "topic " + std::string(transport::kControlTopic);
  if (m.command != "update") {
    return InvalidArgumentError(topic + " field command: \"" + m.command + "\", expected update");
  }
  ASSIGN_OR_RETURN(const JsonFields a, JsonFields::Parse(m.attrs_json, topic + " field attrs_json",
                                                         StatusCode::kInvalidArgument));
  ControlState s;
  s.update = m.update;
  ASSIGN_OR_RETURN(s.attempt, a.Int("attempt", 0));
  ASSIGN_OR_RETURN(s.teacher_version, a.Int("teacher_version", 0));
  ASSIGN_OR_RETURN(s.incarnation, a.Int("incarnation", 0));
  ASSIGN_OR_RETURN(s.prefetch, a.Int("prefetch", 0));
  return s;
}

transport::ControlMsg ToRunManifestMsg(const std::string& run_id, const RunManifest& r) {
  transport::ControlMsg m;
  m.run_id = run_id;
  m.command = "manifest";
  m.attrs_json = nlohmann::json{{"source_windows", r.source_windows},
                                {"target_windows", r.target_windows},
                                {"frames", r.frames},
                                {"height", r.height},
                                {"width", r.width}}
                     .dump();
  return m;
}

Result<RunManifest> FromRunManifestMsg(const transport::ControlMsg& m) {
  ASSIGN_OR_RETURN(const JsonFields a,
                   JsonFields::Parse(m.attrs_json, "topic " + std::string(kRunManifestTopic) +
                                                       " field attrs_json",
                                     StatusCode::kInvalidArgument));
  RunManifest r;
  ASSIGN_OR_RETURN(r.source_windows, a.Int("source_windows"));
  ASSIGN_OR_RETURN(r.target_windows, a.Int("target_windows"));
  ASSIGN_OR_RETURN(r.frames, a.Int("frames"));
  ASSIGN_OR_RETURN(r.height, a.Int("height"));
  ASSIGN_OR_RETURN(r.width, a.Int("width"));
  return r;
}

Result<bool> ControlReader::Poll() {
  ASSIGN_OR_RETURN(auto samples, reader_.Take());
  bool changed = false;
  for (const transport::ControlMsg& m : samples) {
    if (m.command == "done") {
      changed = changed || !state_.done;
      state_.done = true;
      continue;
    }
    if (m.command != "update") {
      log_->warn("topic {} field command: \"{}\" ignored, expected update or done",
                 transport::kControlTopic, m.command);
      continue;
    }
    Result<ControlState> s = FromUpdateRequest(m);
    if (!s.ok()) {
      log_->warn("{}; sample ignored", s.status().message());
      continue;
    }
    changed = true;
    state_ = *s;
  }
  return changed;
}

int ServiceMain(const std::string& name, int argc, char** argv,
                const std::function<Status(ServiceContext&)>& run) {
  const std::vector<FlagSpec> specs = {
      {"config", "Colon3R configuration (the same file colon3r adapt reads)", false, true, ""},
      {"run-id", "run id on the wire (default: pipeline.run_id or derived from run.dir)", false,
       false, ""},
      {"adapt-mode", "override adaptation.mode", false, false, ""},
      {"pipeline-mode", "override pipeline.mode: lockstep | pipelined", false, false, ""},
      {"init", "Theta_0 weights (default <run>/checkpoints/theta0.safetensors)", false, false,
       ""}};
  auto flags = Flags::Parse(argc, argv, 1, specs);
  if (!flags.ok()) {
    std::fprintf(stderr, "colon3r-%s: %s\nflags:\n%s", name.c_str(),
                 flags.status().ToString().c_str(), Flags::Usage(specs).c_str());
    return 2;
  }
  const std::string kernels = PinCpuKernels();  // before any tensor (core/cpu_kernels.hpp)
  if (Status mask = ApplyFileCreationMask(); !mask.ok()) {
    std::fprintf(stderr, "colon3r-%s: %s\n", name.c_str(), mask.ToString().c_str());
    return 2;
  }
  ServiceContext c;
  c.name = name;
  // Nothing may throw through the service's main: an exception (LibTorch's c10::Error, bad_alloc,
  // ...) becomes an Internal status, logged and reported like any other failure.
  auto guarded = [&](const std::function<Status()>& body) -> Status {
    try {
      return body();
    } catch (const std::exception& e) {
      return InternalError(std::string("uncaught exception: ") + e.what());
    } catch (...) {
      return InternalError("uncaught exception of an unknown type");
    }
  };
  Status status = guarded([&]() -> Status {
    RETURN_IF_ERROR(LoadConfig(flags->Get("config"), &c.config));
    if (flags->Has("adapt-mode")) c.config.mutable_adaptation()->set_mode(flags->Get("adapt-mode"));
    if (flags->Has("pipeline-mode")) {
      const std::string m = flags->Get("pipeline-mode");
      if (m != "lockstep" && m != "pipelined") {
        return InvalidArgumentError("--pipeline-mode " + m + ": expected lockstep or pipelined");
      }
      c.config.mutable_pipeline()->set_mode(m);
    }
    RETURN_IF_ERROR(InitLogging(c.config.logging().level()));
    c.log = GetLogger(name);
    c.run_id = flags->Has("run-id") ? flags->Get("run-id") : DefaultRunId(c.config);
    c.pipelined = c.config.pipeline().mode() == "pipelined";
    const config::ServiceConfig& sc = ServiceConfigOf(c.config.pipeline(), name);
    c.device = sc.device();
    if (sc.threads() > 0) c.config.mutable_run()->set_threads(sc.threads());
    c.run_options.device = c.device;
    c.run_options.init_weights = flags->Get("init");
    ASSIGN_OR_RETURN(c.shutdown, transport::ShutdownSignal::Install());
    transport::ParticipantOptions po;
    po.domain_id = c.config.pipeline().domain_id();
    po.profile_xml_path = c.config.pipeline().profile();
    po.run_id = c.run_id;
    po.service_name = "colon3r-" + name;
    ASSIGN_OR_RETURN(transport::Participant participant, transport::Participant::Create(po));
    c.participant.emplace(std::move(participant));
    ASSIGN_OR_RETURN(transport::GuardCondition stop,
                     transport::GuardCondition::Create(*c.participant));
    c.stop.emplace(std::move(stop));
    RETURN_IF_ERROR(c.shutdown->Register(*c.stop));
    c.log->debug("service={} cpu_kernels={}", name, kernels);
    c.log->info("service={} run_id={} mode={} adapt_mode={} domain={} profile={} device={} pid={}",
                name, c.run_id, c.config.pipeline().mode(), c.config.adaptation().mode(),
                po.domain_id, po.profile_xml_path, c.device.empty() ? c.config.run().device() : c.device,
                getpid());
    return run(c);
  });
  if (!status.ok()) {
    // A configuration or input error: restarting cannot help (the supervisor gives up at once).
    const StatusCode code = status.code();
    const bool permanent = code == StatusCode::kInvalidArgument ||
                           code == StatusCode::kNotFound ||
                           code == StatusCode::kFailedPrecondition;
    if (c.log) {
      c.log->error("service={} failed: {}", name, status.ToString());
    } else {
      std::fprintf(stderr, "colon3r-%s: %s\n", name.c_str(), status.ToString().c_str());
    }
    return permanent ? kPermanentFailureExit : 1;
  }
  if (c.log) {
    c.log->info("service={} stopped{}", name,
                c.shutdown && c.shutdown->requested() ? " (signal)" : "");
  }
  return 0;
}

}  // namespace colon3r::service
