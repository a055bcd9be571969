#include "student_service.hpp"

#include <spdlog/spdlog.h>

#include <chrono>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <thread>

#include "colon3r/adaptation/checkpointer.hpp"
#include "colon3r/adaptation/data_parallel.hpp"
#include "colon3r/adaptation/run.hpp"
#include "colon3r/adaptation/sampler.hpp"
#include "colon3r/adaptation/student_step.hpp"
#include "colon3r/adaptation/teacher.hpp"
#include "colon3r/adaptation/trainer_state.hpp"
#include "colon3r/adaptation/update_log.hpp"
#include "colon3r/service/wire.hpp"
#include "colon3r/transport/names.hpp"
#include "colon3r/transport/qos.hpp"
#include "colon3r/transport/snapshot.hpp"

namespace colon3r::service {
namespace {

using Clock = std::chrono::steady_clock;

// The inputs of one update as they arrive.
struct UpdateInputs {
  std::map<int64_t, data::WindowTensors> source;  // by slot
  std::optional<data::WindowTensors> target;
  std::optional<adaptation::ReliabilityMap> map;
  std::vector<transport::ReliabilityMsg> early_maps;  // arrived before their target window
};

class Trainer {
 public:
  explicit Trainer(ServiceContext& c) : c_(c) {}
  Status Run();

 private:
  Status CreateEndpoints();
  // pipeline.data_parallel.ranks > 1: waits for the other ranks and shares the student's steps.
  Status ConnectDataParallel(adaptation::StudentTrainer& student);
  Result<RunManifest> AwaitManifest();
  Status AwaitServices();
  Status Request(int64_t k);
  Status Collect(int64_t k);
  Status AcceptWindow(const transport::WindowMsg& m, bool is_source, int64_t k);
  Status AcceptMap(const transport::ReliabilityMsg& m, int64_t k);
  bool Complete(int64_t k) const;
  Result<training::GateDecision> AwaitDecision(const adaptation::GateStats& stats);
  Status PublishTeacher(int64_t as_of);
  Status Serve();  // snapshot re-requests + heartbeat
  bool Stopping() const { return c_.shutdown->requested(); }

  ServiceContext& c_;
  std::optional<adaptation::AdaptationRun> run_;
  std::optional<adaptation::WindowSampler> sampler_;
  RunManifest manifest_;
  std::optional<transport::Writer<transport::ControlMsg>> control_;
  std::optional<transport::Writer<transport::GateStatsMsg>> stats_writer_;
  std::optional<transport::Reader<transport::WindowMsg>> source_reader_, target_reader_;
  std::optional<transport::Reader<transport::ReliabilityMsg>> map_reader_;
  std::optional<transport::Reader<transport::GateDecisionMsg>> decision_reader_;
  std::optional<transport::Reader<transport::ControlMsg>> manifest_reader_;
  std::optional<transport::Reader<transport::HeartbeatMsg>> heartbeat_reader_;
  std::optional<transport::SnapshotPublisher> snapshots_;
  std::optional<transport::WaitSet> waitset_;
  std::optional<Heartbeat> heartbeat_;
  std::map<int64_t, UpdateInputs> inputs_;  // by update (pipelined: up to prefetch ahead)
  adaptation::TeacherState teacher_;
  // pipeline.data_parallel with ranks > 1: this service is rank 0 (it talks to the other
  // services, writes the log, state and weights); ranks 1.. are `colon3r adapt --rank R` processes
  // that only add their source microbatches' gradients (colon3r launch starts them).
  std::unique_ptr<adaptation::DataParallel> dp_;
  int64_t incarnation_ = 0, attempt_ = 0, current_ = 0;
};

Status Trainer::CreateEndpoints() {
  auto& p = *c_.participant;
  using transport::QosClass;
  ASSIGN_OR_RETURN(auto control, transport::Writer<transport::ControlMsg>::Create(
                                     p, transport::kControlTopic, QosClass::kState));
  control_.emplace(std::move(control));
  ASSIGN_OR_RETURN(auto stats, transport::Writer<transport::GateStatsMsg>::Create(
                                   p, transport::kGateStatsTopic, QosClass::kControl));
  stats_writer_.emplace(std::move(stats));
  ASSIGN_OR_RETURN(auto src, transport::Reader<transport::WindowMsg>::Create(
                                 p, transport::kSourceWindowTopic, QosClass::kWork, c_.run_id));
  source_reader_.emplace(std::move(src));
  ASSIGN_OR_RETURN(auto tgt, transport::Reader<transport::WindowMsg>::Create(
                                 p, transport::kTargetWindowTopic, QosClass::kWork, c_.run_id));
  target_reader_.emplace(std::move(tgt));
  ASSIGN_OR_RETURN(auto maps, transport::Reader<transport::ReliabilityMsg>::Create(
                                  p, transport::kReliabilityMapTopic, QosClass::kWork, c_.run_id));
  map_reader_.emplace(std::move(maps));
  ASSIGN_OR_RETURN(auto decisions,
                   transport::Reader<transport::GateDecisionMsg>::Create(
                       p, transport::kGateDecisionTopic, QosClass::kControl, c_.run_id));
  decision_reader_.emplace(std::move(decisions));
  ASSIGN_OR_RETURN(auto manifest, transport::Reader<transport::ControlMsg>::Create(
                                      p, kRunManifestTopic, QosClass::kState, c_.run_id));
  manifest_reader_.emplace(std::move(manifest));
  ASSIGN_OR_RETURN(auto beats, transport::Reader<transport::HeartbeatMsg>::Create(
                                   p, transport::kHeartbeatTopic, QosClass::kStatus, c_.run_id));
  heartbeat_reader_.emplace(std::move(beats));
  ASSIGN_OR_RETURN(auto snapshots, transport::SnapshotPublisher::Create(
                                       p, transport::kTeacherWeightsManifestTopic,
                                       transport::kTeacherWeightsChunkTopic,
                                       transport::kTeacherWeightsRequestTopic, {}));
  snapshots_.emplace(std::move(snapshots));
  ASSIGN_OR_RETURN(auto waitset, transport::WaitSet::Create(p));
  waitset_.emplace(std::move(waitset));
  RETURN_IF_ERROR(waitset_->Attach(*source_reader_));
  RETURN_IF_ERROR(waitset_->Attach(*target_reader_));
  RETURN_IF_ERROR(waitset_->Attach(*map_reader_));
  RETURN_IF_ERROR(waitset_->Attach(*decision_reader_));
  RETURN_IF_ERROR(waitset_->Attach(*manifest_reader_));
  RETURN_IF_ERROR(snapshots_->AttachTo(*waitset_));
  RETURN_IF_ERROR(waitset_->AttachGuard(*c_.stop));
  ASSIGN_OR_RETURN(auto heartbeat, Heartbeat::Create(c_));
  heartbeat_.emplace(std::move(heartbeat));
  return OkStatus();
}

Status Trainer::Serve() {
  RETURN_IF_ERROR(heartbeat_->Beat("working", current_));
  return snapshots_->ServeRequests();
}

Result<RunManifest> Trainer::AwaitManifest() {
  const auto deadline = Clock::now() + std::chrono::milliseconds(static_cast<int64_t>(
                                           c_.config.pipeline().startup_timeout_s() * 1000));
  while (!Stopping()) {
    ASSIGN_OR_RETURN(auto samples, manifest_reader_->Take());
    for (const transport::ControlMsg& m : samples) {
      Result<RunManifest> parsed = FromRunManifestMsg(m);
      if (!parsed.ok()) {
        c_.log->warn("{}; sample ignored", parsed.status().message());
        continue;
      }
      const RunManifest& mf = *parsed;
      if (mf.source_windows < 1 || (run_->traits.target && mf.target_windows < 1) ||
          mf.frames != c_.config.window().frames() || mf.width != run_->image_size) {
        return InvalidArgumentError(
            "topic " + std::string(kRunManifestTopic) + " field attrs_json: " + m.attrs_json +
            ", expected >= 1 source (and target) windows of " +
            std::to_string(c_.config.window().frames()) + " frames, width " +
            std::to_string(run_->image_size));
      }
      return mf;
    }
    if (Clock::now() > deadline) {
      return UnavailableError("topic " + std::string(kRunManifestTopic) +
                              ": no manifest from colon3r-ingest within pipeline.startup_timeout_s");
    }
    RETURN_IF_ERROR(Serve());
    RETURN_IF_ERROR(waitset_->Wait(std::chrono::milliseconds(200)).status());
  }
  return RunManifest{};
}

Status Trainer::AwaitServices() {
  std::set<std::string> needed = {"ingest"};
  if (run_->traits.target) needed.insert({"teacher", "reliability", "gate"});
  std::set<std::string> ready;
  const auto deadline = Clock::now() + std::chrono::milliseconds(static_cast<int64_t>(
                                           c_.config.pipeline().startup_timeout_s() * 1000));
  while (!Stopping()) {
    ASSIGN_OR_RETURN(auto beats, heartbeat_reader_->Take());
    for (const transport::HeartbeatMsg& b : beats) {
      if (b.state == "ready" || b.state == "working") ready.insert(b.service);
    }
    bool all = true;
    for (const std::string& s : needed) all = all && ready.count(s);
    if (all) return OkStatus();
    if (Clock::now() > deadline) {
      std::string missing;
      for (const std::string& s : needed) {
        if (!ready.count(s)) missing += (missing.empty() ? "" : ", ") + std::string("colon3r-") + s;
      }
      return UnavailableError("not ready within pipeline.startup_timeout_s: " + missing);
    }
    RETURN_IF_ERROR(Serve());
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  return OkStatus();
}

Status Trainer::Request(int64_t k) {
  ControlState request;
  request.update = k;
  request.attempt = attempt_;
  request.teacher_version = teacher_.version();
  request.incarnation = incarnation_;
  request.prefetch = c_.pipelined ? c_.config.pipeline().prefetch() : 0;
  const transport::ControlMsg m = ToUpdateRequest(c_.run_id, request);
  return control_->Write(m);
}

Status Trainer::AcceptWindow(const transport::WindowMsg& m, bool is_source, int64_t k) {
  const char* topic = is_source ? transport::kSourceWindowTopic : transport::kTargetWindowTopic;
  const int64_t ahead = c_.pipelined ? c_.config.pipeline().prefetch() : 0;
  if (m.update < k || m.update > k + ahead) return OkStatus();  // an old or unrequested update
  const int64_t expected = is_source ? sampler_->Source(m.update, m.slot) : sampler_->Target(m.update);
  if ((is_source && (m.slot < 0 || m.slot >= run_->source_microbatches)) ||
      m.window_index != expected) {
    c_.log->warn("topic {} field window_index: update {} slot {} window {}, the sampler draws {}; "
                 "rejected",
                 topic, m.update, m.slot, m.window_index, expected);
    return OkStatus();
  }
  auto w = FromWindowMsg(topic, m, manifest_.frames, manifest_.width, is_source);
  if (!w.ok()) {
    c_.log->warn("{} (update {}): rejected", w.status().message(), m.update);
    return OkStatus();
  }
  UpdateInputs& in = inputs_[m.update];
  if (is_source) {
    in.source.emplace(m.slot, std::move(*w));
  } else if (!in.target) {
    in.target = std::move(*w);
    std::vector<transport::ReliabilityMsg> early = std::move(in.early_maps);
    in.early_maps.clear();
    for (const auto& map : early) RETURN_IF_ERROR(AcceptMap(map, k));
  }
  return OkStatus();
}

Status Trainer::AcceptMap(const transport::ReliabilityMsg& m, int64_t k) {
  const char* topic = transport::kReliabilityMapTopic;
  const int64_t ahead = c_.pipelined ? c_.config.pipeline().prefetch() : 0;
  if (m.update < k || m.update > k + ahead) return OkStatus();
  auto it = inputs_.find(m.update);
  if (m.window_index != sampler_->Target(m.update)) {
    c_.log->warn("topic {} field window_index: update {} window {}, the sampler draws {}; "
                 "rejected", topic, m.update, m.window_index, sampler_->Target(m.update));
    return OkStatus();
  }
  if (it == inputs_.end() || !it->second.target) {
    // The window itself has not arrived yet (it comes on another topic): keep the map.
    inputs_[m.update].early_maps.push_back(m);
    return OkStatus();
  }
  if (it->second.map) return OkStatus();  // a duplicate
  if (!c_.pipelined && m.teacher_version != teacher_.version()) {
    c_.log->warn("topic {} field teacher_version: {} for update {}, expected {} (stale); rejected",
                 topic, m.teacher_version, m.update, teacher_.version());
    return OkStatus();
  }
  const data::WindowTensors& tw = *it->second.target;
  auto map = FromReliabilityMsg(topic, m, tw.frames(), tw.height(), tw.width());
  if (!map.ok()) {
    c_.log->warn("{} (update {}): rejected", map.status().message(), m.update);
    return OkStatus();
  }
  const int64_t staleness = (m.update - 1) - map->weights_update;
  if (staleness < 0 || staleness > c_.config.pipeline().max_staleness() ||
      (!c_.pipelined && staleness != 0)) {
    c_.log->warn("topic {} field weights_update: {} for update {} (staleness {}, at most {}); "
                 "rejected",
                 topic, map->weights_update, m.update, staleness,
                 c_.pipelined ? c_.config.pipeline().max_staleness() : 0);
    return OkStatus();
  }
  it->second.map = std::move(*map);
  return OkStatus();
}

bool Trainer::Complete(int64_t k) const {
  auto it = inputs_.find(k);
  if (it == inputs_.end()) return false;
  const UpdateInputs& in = it->second;
  if (static_cast<int64_t>(in.source.size()) != run_->source_microbatches) return false;
  return !run_->traits.target || (in.target && in.map);
}

Status Trainer::Collect(int64_t k) {
  attempt_ = 0;
  RETURN_IF_ERROR(Request(k));
  auto last_progress = Clock::now();
  while (!Stopping() && !Complete(k)) {
    ASSIGN_OR_RETURN(const bool woke, waitset_->Wait(std::chrono::milliseconds(200)));
    RETURN_IF_ERROR(Serve());
    if (woke) {
      ASSIGN_OR_RETURN(auto sources, source_reader_->Take());
      ASSIGN_OR_RETURN(auto targets, target_reader_->Take());
      ASSIGN_OR_RETURN(auto maps, map_reader_->Take());
      if (!sources.empty() || !targets.empty() || !maps.empty()) last_progress = Clock::now();
      for (const auto& m : sources) RETURN_IF_ERROR(AcceptWindow(m, true, k));
      for (const auto& m : targets) RETURN_IF_ERROR(AcceptWindow(m, false, k));
      for (const auto& m : maps) RETURN_IF_ERROR(AcceptMap(m, k));
      RETURN_IF_ERROR(decision_reader_->Take().status());  // late duplicates of earlier updates
    }
    if (Clock::now() - last_progress > c_.request_timeout()) {
      ++attempt_;
      c_.log->warn("update {}: inputs incomplete after {} ms (sources {}/{}, target {}, map {}); "
                   "asking again (attempt {})",
                   k, c_.request_timeout().count(), inputs_[k].source.size(),
                   run_->source_microbatches, inputs_[k].target.has_value(),
                   inputs_[k].map.has_value(), attempt_);
      RETURN_IF_ERROR(Request(k));
      last_progress = Clock::now();
    }
  }
  return OkStatus();
}

Result<training::GateDecision> Trainer::AwaitDecision(const adaptation::GateStats& stats) {
  RETURN_IF_ERROR(stats_writer_->Write(ToGateStatsMsg(c_.run_id, stats)));
  auto sent = Clock::now();
  while (!Stopping()) {
    ASSIGN_OR_RETURN(const bool woke, waitset_->Wait(std::chrono::milliseconds(200)));
    RETURN_IF_ERROR(Serve());
    if (woke) {
      ASSIGN_OR_RETURN(auto decisions, decision_reader_->Take());
      for (const transport::GateDecisionMsg& m : decisions) {
        if (m.update != stats.update) continue;  // an answer to an earlier request
        auto d = FromGateDecisionMsg(transport::kGateDecisionTopic, m);
        if (!d.ok()) {
          c_.log->warn("{}: rejected", d.status().message());
          continue;
        }
        return *d;
      }
      // Windows of the next updates (pipelined) keep arriving meanwhile.
      ASSIGN_OR_RETURN(auto sources, source_reader_->Take());
      ASSIGN_OR_RETURN(auto targets, target_reader_->Take());
      ASSIGN_OR_RETURN(auto maps, map_reader_->Take());
      for (const auto& m : sources) RETURN_IF_ERROR(AcceptWindow(m, true, stats.update + 1));
      for (const auto& m : targets) RETURN_IF_ERROR(AcceptWindow(m, false, stats.update + 1));
      for (const auto& m : maps) RETURN_IF_ERROR(AcceptMap(m, stats.update + 1));
    }
    if (Clock::now() - sent > c_.request_timeout()) {
      c_.log->warn("update {}: no decision from colon3r-gate after {} ms; sending GateStats again",
                   stats.update, c_.request_timeout().count());
      RETURN_IF_ERROR(stats_writer_->Write(ToGateStatsMsg(c_.run_id, stats)));
      sent = Clock::now();
    }
  }
  return UnavailableError("stopped while waiting for the gate's decision");
}

Status Trainer::PublishTeacher(int64_t as_of) {
  transport::WeightsSnapshot s;
  s.run_id = c_.run_id;
  s.version = teacher_.version();
  s.as_of_update = as_of;
  s.tensors = ToCpu(teacher_.tensors());
  return snapshots_->Publish(s);
}

Status Trainer::ConnectDataParallel(adaptation::StudentTrainer& student) {
  const auto& dp_config = c_.config.pipeline().data_parallel();
  if (dp_config.ranks() <= 1) return OkStatus();
  adaptation::DataParallelOptions dpo;
  dpo.store = dp_config.store();
  dpo.rank = 0;
  dpo.ranks = dp_config.ranks();
  dpo.timeout_s = dp_config.timeout_s();
  c_.log->info("data_parallel rank=0 ranks={} store={} (waiting for every rank)", dpo.ranks,
               dpo.store);
  ASSIGN_OR_RETURN(dp_, adaptation::DataParallel::Connect(dpo));
  student.SetDataParallel(dp_.get());
  return OkStatus();
}

Status Trainer::Run() {
  ASSIGN_OR_RETURN(adaptation::AdaptationRun run,
                   adaptation::AdaptationRun::FromConfig(c_.config, c_.run_options));
  run_.emplace(std::move(run));
  const adaptation::AdaptationRun& r = *run_;
  incarnation_ = std::chrono::duration_cast<std::chrono::nanoseconds>(
                     std::chrono::system_clock::now().time_since_epoch())
                     .count();
  ASSIGN_OR_RETURN(std::unique_ptr<adaptation::StudentTrainer> student,
                   adaptation::StudentTrainer::Create(r));
  // Every update's windows arrive as new tensors over DDS: a device cache could never hit and
  // would only hold dead windows.
  student->SetWindowCacheBytes(0);
  RETURN_IF_ERROR(ConnectDataParallel(*student));
  teacher_ = adaptation::TeacherState(adaptation::CloneTensors(student->trainable()),
                                      r.gate.ema_momentum);
  training::GateState gate;
  ASSIGN_OR_RETURN(adaptation::AdaptationState state, adaptation::OpenAdaptationState(r, true));
  const int64_t first = state.update;
  if (first > 0) {
    RETURN_IF_ERROR(student->Restore(state.tensors, r.state_path));
    if (r.traits.target) {
      RETURN_IF_ERROR(adaptation::RestoreTensors(teacher_.tensors(), state.tensors, "teacher.",
                                                 r.state_path));
      gate = state.gate;
      teacher_.Restore(first, gate.teacher_version, state.teacher_weights_update);
    }
    c_.log->info("resume state={} update={}", r.state_path, first);
  }
  state.tensors.clear();
  ASSIGN_OR_RETURN(adaptation::RunLog run_log, adaptation::RunLog::Open(r.log_path, first));
  RETURN_IF_ERROR(CreateEndpoints());
  if (r.traits.target) RETURN_IF_ERROR(PublishTeacher(first));
  ASSIGN_OR_RETURN(manifest_, AwaitManifest());
  if (Stopping()) return OkStatus();
  sampler_.emplace(c_.config.seed(), manifest_.source_windows,
                   r.traits.target ? manifest_.target_windows : 0, r.source_microbatches);
  RETURN_IF_ERROR(AwaitServices());
  c_.log->info("adapt mode={} pipeline={} updates={} first={} source_windows={} "
               "target_windows={}",
               r.name, c_.config.pipeline().mode(), r.updates, first, manifest_.source_windows,
               manifest_.target_windows);

  adaptation::Progress progress("student[" + r.name + "]", first, r.updates);
  const int64_t every = std::max(1, c_.config.run().checkpoint_every());
  const int64_t sync_every = c_.pipelined ? c_.config.pipeline().teacher_sync_every() : 1;
  int64_t published_version = teacher_.version();
  for (int64_t k = first + 1; k <= r.updates; ++k) {
    current_ = k;
    RETURN_IF_ERROR(Collect(k));
    if (Stopping()) return OkStatus();
    UpdateInputs in = std::move(inputs_[k]);
    inputs_.erase(inputs_.begin(), inputs_.upper_bound(k));
    adaptation::StudentInputs si;
    si.update = k;
    for (int64_t v = 0; v < r.source_microbatches; ++v) {
      si.source.push_back(&in.source.at(v));
      si.source_indices.push_back(sampler_->Source(k, v));
    }
    if (r.traits.target) {
      si.target = &*in.target;
      si.target_index = sampler_->Target(k);
      si.reliability = &*in.map;
    }
    ASSIGN_OR_RETURN(const adaptation::GateStats stats, student->Step(si));
    std::optional<training::GateDecision> decision;
    std::optional<int64_t> staleness;
    if (r.traits.target) {
      auto d = AwaitDecision(stats);
      if (!d.ok() && Stopping()) return OkStatus();
      if (!d.ok()) return d.status();
      decision = *d;
      RETURN_IF_ERROR(teacher_.Apply(*decision, student->trainable()));
      gate = {k, decision->teacher_version, decision->accepted, decision->rejected};
      if (c_.pipelined) staleness = (k - 1) - stats.weights_update_used;
    }
    RETURN_IF_ERROR(
        run_log.Write(adaptation::UpdateLogLine(r.name, stats, decision, staleness)));
    progress.Update(k, adaptation::UpdateSummary(stats, decision) +
                           (staleness ? " staleness " + std::to_string(*staleness) : ""));
    if (k % every == 0 || k == r.updates) {
      RETURN_IF_ERROR(adaptation::WriteAdaptationState(
          state, k, *student, r.traits.target ? &teacher_ : nullptr,
          r.traits.target ? std::optional<training::GateState>(gate) : std::nullopt));
    }
    if (r.traits.target && teacher_.version() != published_version &&
        (k % sync_every == 0 || decision->action == training::GateAction::kSync)) {
      RETURN_IF_ERROR(PublishTeacher(k));
      published_version = teacher_.version();
    }
  }
  RETURN_IF_ERROR(student->SaveMergedWeights(r.weights_path, adaptation::FinalWeightsMetadata(r)));
  c_.log->info("adapt done mode={} weights={} updates={} teacher_version={} seconds={:.1f}",
               r.name, r.weights_path, r.updates, teacher_.version(), progress.Elapsed());
  if (dp_) {
    c_.log->info("data_parallel done rank=0 ranks={} all_reduces={} all_reduce_seconds={:.3f}",
                 dp_->ranks(), dp_->timing().collectives, dp_->timing().seconds);
  }
  transport::ControlMsg done;
  done.run_id = c_.run_id;
  done.command = "done";
  done.update = r.updates;
  done.attrs_json = "{}";
  RETURN_IF_ERROR(control_->Write(done));
  RETURN_IF_ERROR(heartbeat_->Beat("done", r.updates));
  // Let the other services read "done" before this writer (and its history) goes away.
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  return OkStatus();
}

}  // namespace

Status RunStudent(ServiceContext& c) {
  Trainer trainer(c);
  return trainer.Run();
}

}  // namespace colon3r::service
