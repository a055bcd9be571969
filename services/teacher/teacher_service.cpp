#include "teacher_service.hpp"

#include <c10/core/GradMode.h>
#include <spdlog/spdlog.h>

#include <map>
#include <nlohmann/json.hpp>

#include "colon3r/adaptation/run.hpp"
#include "colon3r/adaptation/teacher.hpp"
#include "colon3r/model/parameter_groups.hpp"
#include "colon3r/service/wire.hpp"
#include "colon3r/transport/names.hpp"
#include "colon3r/transport/qos.hpp"
#include "colon3r/transport/snapshot.hpp"

namespace colon3r::service {
namespace {

struct PendingWindow {
  int64_t window_index = 0;
  data::WindowTensors window;
};

}  // namespace

Status RunTeacher(ServiceContext& c) {
  ASSIGN_OR_RETURN(const adaptation::AdaptationRun run,
                   adaptation::AdaptationRun::FromConfig(c.config, c.run_options));
  ASSIGN_OR_RETURN(std::shared_ptr<model::Vggt> teacher, adaptation::LoadTeacher(run));
  const model::NamedTensors tensors = model::NamedTrainableParameters(*teacher);
  // Eager, or with run.cuda_graph_training one graph per window shape (snapshots copy in place).
  const adaptation::ModelForward forward = adaptation::FrozenForward(teacher, run);
  const int64_t frames = c.config.window().frames();
  int64_t version = 0, weights_update = 0;

  ASSIGN_OR_RETURN(auto window_reader, transport::Reader<transport::WindowMsg>::Create(
                                           *c.participant, transport::kTargetWindowTopic,
                                           transport::QosClass::kWork, c.run_id));
  ASSIGN_OR_RETURN(auto prediction_writer, transport::Writer<transport::PredictionMsg>::Create(
                                               *c.participant, transport::kTeacherPredictionTopic,
                                               transport::QosClass::kWork));
  ASSIGN_OR_RETURN(ControlReader control, ControlReader::Create(c));
  ASSIGN_OR_RETURN(Heartbeat heartbeat, Heartbeat::Create(c));
  auto make_receiver = [&]() {
    return transport::SnapshotReceiver::Create(
        *c.participant, transport::kTeacherWeightsManifestTopic,
        transport::kTeacherWeightsChunkTopic, transport::kTeacherWeightsRequestTopic, c.run_id);
  };
  ASSIGN_OR_RETURN(transport::SnapshotReceiver receiver, make_receiver());
  ASSIGN_OR_RETURN(transport::WaitSet waitset, transport::WaitSet::Create(*c.participant));
  RETURN_IF_ERROR(waitset.Attach(window_reader));
  RETURN_IF_ERROR(waitset.Attach(control.reader()));
  RETURN_IF_ERROR(receiver.AttachTo(waitset));
  RETURN_IF_ERROR(waitset.AttachGuard(*c.stop));

  std::map<int64_t, PendingWindow> pending;  // by update
  std::map<int64_t, transport::PredictionMsg> sent;  // recent predictions, to answer again
  int64_t incarnation = -1, attempt = -1;
  while (!c.shutdown->requested()) {
    RETURN_IF_ERROR(heartbeat.Beat("ready", control.state().update));
    ASSIGN_OR_RETURN(const bool woke, waitset.Wait(std::chrono::milliseconds(200)));
    (void)woke;
    RETURN_IF_ERROR(control.Poll().status());
    const ControlState& s = control.state();
    if (s.done) break;
    if (s.incarnation != incarnation && incarnation != -1) {
      // A restarted trainer publishes its (possibly older) teacher again: start a new receiver so
      // that snapshot is not taken for a stale one.
      ASSIGN_OR_RETURN(receiver, make_receiver());
      ASSIGN_OR_RETURN(waitset, transport::WaitSet::Create(*c.participant));
      RETURN_IF_ERROR(waitset.Attach(window_reader));
      RETURN_IF_ERROR(waitset.Attach(control.reader()));
      RETURN_IF_ERROR(receiver.AttachTo(waitset));
      RETURN_IF_ERROR(waitset.AttachGuard(*c.stop));
      sent.clear();
      weights_update = std::min<int64_t>(weights_update, std::max<int64_t>(0, s.update - 1));
    }
    ASSIGN_OR_RETURN(std::optional<transport::WeightsSnapshot> snapshot, receiver.Poll());
    if (snapshot) {
      RETURN_IF_ERROR(ApplySnapshot(*snapshot, tensors));
      version = snapshot->version;
      weights_update = snapshot->as_of_update;
      c.log->info("weights version={} as_of_update={}", version, weights_update);
    }
    // The trainer says which version is the teacher after update k - 1.
    if (s.update >= 1 && s.teacher_version == version && s.update - 1 > weights_update) {
      weights_update = s.update - 1;
    }
    ASSIGN_OR_RETURN(auto windows, window_reader.Take());
    for (const transport::WindowMsg& m : windows) {
      auto w = FromWindowMsg(transport::kTargetWindowTopic, m, frames, run.image_size, false);
      if (!w.ok()) {
        c.log->warn("{} (update {}): rejected", w.status().message(), m.update);
        continue;
      }
      pending[m.update] = PendingWindow{m.window_index, std::move(*w)};
    }
    if (s.incarnation != incarnation || s.attempt != attempt) {
      // Asked again: answer with what was already predicted for this version.
      auto it = sent.find(s.update);
      if (it != sent.end() && it->second.teacher_version == s.teacher_version) {
        RETURN_IF_ERROR(prediction_writer.Write(it->second));
      }
      incarnation = s.incarnation;
      attempt = s.attempt;
    }
    for (auto it = pending.begin(); it != pending.end();) {
      const int64_t k = it->first;
      if (k < s.update) {
        it = pending.erase(it);
        continue;
      }
      bool ready;
      if (c.pipelined) {
        ready = k <= s.update + s.prefetch &&
                (k - 1) - weights_update <= c.config.pipeline().max_staleness();
      } else {
        ready = k == s.update && version == s.teacher_version;
      }
      if (!ready) {
        ++it;
        continue;
      }
      RETURN_IF_ERROR(heartbeat.Beat("working", k));
      // The update the weights are known current for: k - 1 in lockstep (the trainer named this
      // version for k); in pipelined mode what the snapshots and requests said, never beyond k - 1
      // (after a trainer restart from an older state the teacher may know a later update).
      const int64_t current_for = c.pipelined ? std::min(weights_update, k - 1) : k - 1;
      ASSIGN_OR_RETURN(const adaptation::TeacherPrediction p,
                       adaptation::PredictTeacher(forward, it->second.window, run.device, k,
                                                  it->second.window_index, version,
                                                  current_for));
      transport::PredictionMsg msg = ToPredictionMsg(c.run_id, p);
      RETURN_IF_ERROR(prediction_writer.Write(msg));
      c.log->debug("predicted update={} window={} version={} weights_update={}", k,
                   it->second.window_index, version, current_for);
      sent[k] = std::move(msg);
      while (sent.size() > 8) sent.erase(sent.begin());
      it = pending.erase(it);
    }
  }
  RETURN_IF_ERROR(heartbeat.Beat("done", control.state().update));
  return OkStatus();
}

}  // namespace colon3r::service
