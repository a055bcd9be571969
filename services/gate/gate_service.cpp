#include "gate_service.hpp"

#include <spdlog/spdlog.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>

#include "colon3r/adaptation/checkpointer.hpp"
#include "colon3r/adaptation/mode.hpp"
#include "colon3r/service/wire.hpp"
#include "colon3r/training/gate.hpp"
#include "colon3r/transport/names.hpp"
#include "colon3r/transport/qos.hpp"
#include "dashboard.hpp"

namespace colon3r::service {
namespace fs = std::filesystem;

Status RunGate(ServiceContext& c) {
  ASSIGN_OR_RETURN(const adaptation::AdaptationMode mode,
                   adaptation::ParseAdaptationMode(c.config.adaptation().mode()));
  const std::string name = adaptation::AdaptationModeName(mode);
  training::GateOptions options = training::GateOptions::FromConfig(c.config.adaptation().gate());
  options.apply_gate = adaptation::TraitsOf(mode).gate;
  RETURN_IF_ERROR(options.Validate());
  training::TeacherGate gate(options);

  const fs::path run_dir = c.config.run().dir();
  std::error_code ec;
  fs::create_directories(run_dir / "checkpoints", ec);
  fs::create_directories(run_dir / "logs", ec);
  const adaptation::StateCheckpointer checkpointer(
      (run_dir / "checkpoints" / (name + ".gate.state.safetensors")).string(),
      adaptation::ConfigFingerprint(c.config, name + ".gate"));
  const std::string log_path = (run_dir / "logs" / (name + ".gate.jsonl")).string();

  // Restore: counters from the state file, decisions (to answer again) from the log.
  std::map<int64_t, training::GateDecision> decided;
  ASSIGN_OR_RETURN(std::optional<adaptation::StateFile> state, checkpointer.Read());
  if (state) {
    ASSIGN_OR_RETURN(const adaptation::GateMetadata g,
                     adaptation::ParseGateMetadata(*state, checkpointer.path()));
    RETURN_IF_ERROR(gate.Restore(g.gate).WithContext(checkpointer.path()));
    std::ifstream in(log_path);
    int64_t line_number = 0;
    for (std::string line; std::getline(in, line);) {
      ++line_number;
      auto j = nlohmann::json::parse(line, nullptr, false);
      if (j.is_discarded()) break;  // a line cut by a kill ends the log
      ASSIGN_OR_RETURN(training::GateDecision d,
                       ParseGateDecisionLine(JsonFields(
                           std::move(j), log_path + ":" + std::to_string(line_number),
                           StatusCode::kDataLoss)));
      if (d.update > gate.last_update()) break;
      decided[d.update] = d;
    }
    c.log->info("restored gate update={} teacher_version={} accepted={} rejected={} decisions={}",
                gate.last_update(), gate.teacher_version(), gate.accepted(), gate.rejected(),
                decided.size());
  }
  ASSIGN_OR_RETURN(adaptation::RunLog log, adaptation::RunLog::Open(log_path, gate.last_update()));

  ASSIGN_OR_RETURN(auto stats_reader, transport::Reader<transport::GateStatsMsg>::Create(
                                          *c.participant, transport::kGateStatsTopic,
                                          transport::QosClass::kControl, c.run_id));
  ASSIGN_OR_RETURN(auto decision_writer, transport::Writer<transport::GateDecisionMsg>::Create(
                                             *c.participant, transport::kGateDecisionTopic,
                                             transport::QosClass::kControl));
  ASSIGN_OR_RETURN(auto gate_log_writer, transport::Writer<transport::GateDecisionMsg>::Create(
                                             *c.participant, transport::kGateLogTopic,
                                             transport::QosClass::kState));
  ASSIGN_OR_RETURN(ControlReader control, ControlReader::Create(c));
  ASSIGN_OR_RETURN(Heartbeat heartbeat, Heartbeat::Create(c));
  ASSIGN_OR_RETURN(transport::WaitSet waitset, transport::WaitSet::Create(*c.participant));
  RETURN_IF_ERROR(waitset.Attach(stats_reader));
  RETURN_IF_ERROR(waitset.Attach(control.reader()));
  RETURN_IF_ERROR(waitset.AttachGuard(*c.stop));
  // Heartbeats and map summaries reach the dashboard through Poll() at least every 500 ms.
  ASSIGN_OR_RETURN(Dashboard dashboard, Dashboard::Start(c, options));
  for (const auto& [k, d] : decided) dashboard.state().OnDecision(d, DashboardClock::now());

  while (!c.shutdown->requested()) {
    RETURN_IF_ERROR(heartbeat.Beat("ready", gate.last_update()));
    ASSIGN_OR_RETURN(const bool woke, waitset.Wait(std::chrono::milliseconds(500)));
    RETURN_IF_ERROR(dashboard.Poll());
    if (!woke) continue;
    RETURN_IF_ERROR(control.Poll().status());
    if (control.state().done) break;
    ASSIGN_OR_RETURN(auto samples, stats_reader.Take());
    for (const transport::GateStatsMsg& s : samples) {
      dashboard.state().OnStats(s, DashboardClock::now());
      if (s.update == gate.last_update() + 1) {
        const training::GateDecision d = gate.Decide(s.update, s.s_k, s.delta_scale);
        RETURN_IF_ERROR(log.Write(GateDecisionLine(d)));
        RETURN_IF_ERROR(checkpointer.Write(
            d.update, {}, {{"gate", adaptation::GateMetadataJson({gate.State(), 0})}}));
        decided[d.update] = d;
        dashboard.state().OnDecision(d, DashboardClock::now());
        c.log->info("decision update={} action={} q={} s_k={:.4f} delta_scale={:.4f} "
                    "teacher_version={} accepted={} rejected={}",
                    d.update, training::GateActionName(d.action), d.q, d.s_k, d.delta_scale,
                    d.teacher_version, d.accepted, d.rejected);
        RETURN_IF_ERROR(decision_writer.Write(ToGateDecisionMsg(c.run_id, d)));
        RETURN_IF_ERROR(gate_log_writer.Write(ToGateDecisionMsg(c.run_id, d)));
      } else if (s.update >= 1 && s.update <= gate.last_update()) {
        auto it = decided.find(s.update);
        if (it == decided.end()) {
          c.log->warn("topic {} field update: {} was decided before this gate's log starts",
                      transport::kGateStatsTopic, s.update);
          continue;
        }
        if (DoubleBits(it->second.s_k) != DoubleBits(s.s_k) ||
            DoubleBits(it->second.delta_scale) != DoubleBits(s.delta_scale)) {
          c.log->error("topic {} field s_k/delta_scale: update {} sent again with S_k {} "
                       "Delta_scale {}, decided with {} {}; the stored decision stands",
                       transport::kGateStatsTopic, s.update, s.s_k, s.delta_scale,
                       it->second.s_k, it->second.delta_scale);
        }
        RETURN_IF_ERROR(decision_writer.Write(ToGateDecisionMsg(c.run_id, it->second)));
      } else {
        c.log->warn("topic {} field update: {} rejected, expected at most {}",
                    transport::kGateStatsTopic, s.update, gate.last_update() + 1);
      }
    }
  }
  RETURN_IF_ERROR(heartbeat.Beat("done", gate.last_update()));
  return OkStatus();
}

}  // namespace colon3r::service
