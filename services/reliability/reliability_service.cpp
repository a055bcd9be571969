#include "reliability_service.hpp"

#include <spdlog/spdlog.h>

#include <map>
#include <utility>

#include "colon3r/adaptation/run.hpp"
#include "colon3r/adaptation/teacher.hpp"
#include "colon3r/service/wire.hpp"
#include "colon3r/transport/names.hpp"
#include "colon3r/transport/qos.hpp"

namespace colon3r::service {

Status RunReliability(ServiceContext& c) {
  ASSIGN_OR_RETURN(const adaptation::AdaptationRun run,
                   adaptation::AdaptationRun::FromConfig(c.config, c.run_options));
  const int64_t frames = c.config.window().frames();
  ASSIGN_OR_RETURN(auto window_reader, transport::Reader<transport::WindowMsg>::Create(
                                           *c.participant, transport::kTargetWindowTopic,
                                           transport::QosClass::kWork, c.run_id));
  ASSIGN_OR_RETURN(auto prediction_reader, transport::Reader<transport::PredictionMsg>::Create(
                                               *c.participant, transport::kTeacherPredictionTopic,
                                               transport::QosClass::kWork, c.run_id));
  ASSIGN_OR_RETURN(auto map_writer, transport::Writer<transport::ReliabilityMsg>::Create(
                                        *c.participant, transport::kReliabilityMapTopic,
                                        transport::QosClass::kWork));
  ASSIGN_OR_RETURN(ControlReader control, ControlReader::Create(c));
  ASSIGN_OR_RETURN(Heartbeat heartbeat, Heartbeat::Create(c));
  ASSIGN_OR_RETURN(transport::WaitSet waitset, transport::WaitSet::Create(*c.participant));
  RETURN_IF_ERROR(waitset.Attach(window_reader));
  RETURN_IF_ERROR(waitset.Attach(prediction_reader));
  RETURN_IF_ERROR(waitset.Attach(control.reader()));
  RETURN_IF_ERROR(waitset.AttachGuard(*c.stop));

  adaptation::TeacherScorer scorer = adaptation::TeacherScorer::ForRun(run, "reliability");
  std::map<std::pair<int64_t, int64_t>, data::WindowTensors> windows;  // (update, window index)
  std::map<std::pair<int64_t, int64_t>, std::vector<transport::PredictionMsg>> predictions;
  while (!c.shutdown->requested()) {
    RETURN_IF_ERROR(heartbeat.Beat("ready", control.state().update));
    ASSIGN_OR_RETURN(const bool woke, waitset.Wait(std::chrono::milliseconds(500)));
    if (!woke) continue;
    RETURN_IF_ERROR(control.Poll().status());
    const ControlState& s = control.state();
    if (s.done) break;
    ASSIGN_OR_RETURN(auto window_msgs, window_reader.Take());
    for (const transport::WindowMsg& m : window_msgs) {
      auto w = FromWindowMsg(transport::kTargetWindowTopic, m, frames, run.image_size, false);
      if (!w.ok()) {
        c.log->warn("{} (update {}): rejected", w.status().message(), m.update);
        continue;
      }
      windows[{m.update, m.window_index}] = std::move(*w);
    }
    ASSIGN_OR_RETURN(auto prediction_msgs, prediction_reader.Take());
    for (transport::PredictionMsg& m : prediction_msgs) {
      predictions[{m.update, m.window_index}].push_back(std::move(m));
    }
    // Score every prediction whose window is here (the window comes on another topic).
    for (auto it = predictions.begin(); it != predictions.end();) {
      auto w = windows.find(it->first);
      if (w == windows.end()) {
        ++it;
        continue;
      }
      for (const transport::PredictionMsg& m : it->second) {
        auto p = FromPredictionMsg(transport::kTeacherPredictionTopic, m, frames,
                                   w->second.height(), w->second.width());
        if (!p.ok()) {
          c.log->warn("{} (update {}): rejected", p.status().message(), m.update);
          continue;
        }
        RETURN_IF_ERROR(heartbeat.Beat("working", p->update));
        ASSIGN_OR_RETURN(const adaptation::ReliabilityMap map,
                         scorer.Score(w->second, *p));
        RETURN_IF_ERROR(map_writer.Write(ToReliabilityMsg(c.run_id, map)));
        c.log->debug("scored update={} window={} usable={}", p->update, p->window_index,
                     map.usable);
      }
      it = predictions.erase(it);
    }
    // Forget what the trainer has moved past (pipelined runs keep `prefetch` updates ahead).
    const int64_t keep_from = s.update;
    for (auto it = windows.begin(); it != windows.end();) {
      it = it->first.first < keep_from - 1 ? windows.erase(it) : std::next(it);
    }
    for (auto it = predictions.begin(); it != predictions.end();) {
      it = it->first.first < keep_from - 1 ? predictions.erase(it) : std::next(it);
    }
  }
  RETURN_IF_ERROR(heartbeat.Beat("done", control.state().update));
  return OkStatus();
}

}  // namespace colon3r::service
