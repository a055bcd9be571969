#include "ingest_service.hpp"

#include <spdlog/spdlog.h>

#include <memory>
#include <nlohmann/json.hpp>
#include <set>

#include "colon3r/adaptation/run.hpp"
#include "colon3r/adaptation/sampler.hpp"
#include "colon3r/service/wire.hpp"
#include "colon3r/transport/names.hpp"
#include "colon3r/transport/qos.hpp"
#include "live_ingest.hpp"

namespace colon3r::service {
namespace {

// The training path: datasets, manifest, and the windows of every update the trainer asks for.
Status ServeTraining(ServiceContext& c, Heartbeat& heartbeat) {
  ASSIGN_OR_RETURN(const adaptation::AdaptationRun run,
                   adaptation::AdaptationRun::FromConfig(c.config, c.run_options));
  ASSIGN_OR_RETURN(const data::WindowDataset source, adaptation::LoadSourceWindows(run));
  ASSIGN_OR_RETURN(const data::WindowDataset target, adaptation::LoadTargetWindows(run));
  const adaptation::WindowSampler sampler(c.config.seed(), source.size(), target.size(),
                                          run.source_microbatches);
  ASSIGN_OR_RETURN(auto source_writer, transport::Writer<transport::WindowMsg>::Create(
                                           *c.participant, transport::kSourceWindowTopic,
                                           transport::QosClass::kWork));
  ASSIGN_OR_RETURN(auto target_writer, transport::Writer<transport::WindowMsg>::Create(
                                           *c.participant, transport::kTargetWindowTopic,
                                           transport::QosClass::kWork));
  ASSIGN_OR_RETURN(auto manifest_writer, transport::Writer<transport::ControlMsg>::Create(
                                             *c.participant, kRunManifestTopic,
                                             transport::QosClass::kState));
  ASSIGN_OR_RETURN(ControlReader control, ControlReader::Create(c));
  ASSIGN_OR_RETURN(transport::WaitSet waitset, transport::WaitSet::Create(*c.participant));
  RETURN_IF_ERROR(waitset.Attach(control.reader()));
  RETURN_IF_ERROR(waitset.AttachGuard(*c.stop));

  const data::WindowTensors& first = source.window(0);
  const transport::ControlMsg manifest =
      ToRunManifestMsg(c.run_id, {source.size(), target.size(), first.frames(), first.height(),
                                  first.width()});
  RETURN_IF_ERROR(manifest_writer.Write(manifest));
  c.log->info("datasets source_windows={} target_windows={} frames={} size={}x{}", source.size(),
              target.size(), first.frames(), first.width(), first.height());

  std::set<int64_t> served;
  int64_t served_attempt = -1, served_incarnation = -1;
  while (!c.shutdown->requested()) {
    RETURN_IF_ERROR(heartbeat.Beat("ready", control.state().update));
    ASSIGN_OR_RETURN(const bool woke, waitset.Wait(std::chrono::milliseconds(500)));
    if (!woke) continue;
    ASSIGN_OR_RETURN(const bool changed, control.Poll());
    const ControlState& s = control.state();
    if (s.done) break;
    if (!changed || s.update < 1) continue;
    if (s.attempt != served_attempt || s.incarnation != served_incarnation) served.clear();
    served_attempt = s.attempt;
    served_incarnation = s.incarnation;
    const int64_t last = std::min<int64_t>(run.updates, s.update + (c.pipelined ? s.prefetch : 0));
    for (int64_t k = s.update; k <= last; ++k) {
      if (served.count(k)) continue;
      for (int64_t v = 0; v < run.source_microbatches; ++v) {
        const int64_t i = sampler.Source(k, v);
        RETURN_IF_ERROR(source_writer.Write(
            ToWindowMsg(c.run_id, k, static_cast<int32_t>(v), i, source.window(i), true)));
      }
      if (run.traits.target) {
        const int64_t i = sampler.Target(k);
        RETURN_IF_ERROR(
            target_writer.Write(ToWindowMsg(c.run_id, k, 0, i, target.window(i), false)));
      }
      served.insert(k);
      c.log->debug("published update={} attempt={}", k, s.attempt);
    }
    served.erase(served.begin(), served.lower_bound(s.update));
  }
  return heartbeat.Beat("done", control.state().update);
}

// A node without trainer-side data: only the live path runs; heartbeats until its stream ends.
Status WaitForLive(ServiceContext& c, Heartbeat& heartbeat, const LiveIngest& live) {
  ASSIGN_OR_RETURN(transport::WaitSet waitset, transport::WaitSet::Create(*c.participant));
  RETURN_IF_ERROR(waitset.AttachGuard(*c.stop));
  while (!c.shutdown->requested() && !live.finished()) {
    RETURN_IF_ERROR(heartbeat.Beat("working"));
    ASSIGN_OR_RETURN(const bool woke, waitset.Wait(std::chrono::milliseconds(200)));
    (void)woke;
  }
  return OkStatus();
}

}  // namespace

Status RunIngest(ServiceContext& c) {
  const bool training = c.config.data().source_size() > 0;
  const bool live = !c.config.pipeline().live().kind().empty();
  if (!training && !live) {
    return InvalidArgumentError(
        "ingest: nothing to serve: data.source has no dataset and pipeline.live.kind is empty");
  }
  ASSIGN_OR_RETURN(Heartbeat heartbeat, Heartbeat::Create(c));
  std::unique_ptr<LiveIngest> live_path;
  if (live) {
    ASSIGN_OR_RETURN(live_path, LiveIngest::Start(c));
  }
  const Status served =
      training ? ServeTraining(c, heartbeat) : WaitForLive(c, heartbeat, *live_path);
  // After the training path the live stream runs on until it ends (or the launch stops us).
  if (training && live_path != nullptr && served.ok()) {
    const Status waited = WaitForLive(c, heartbeat, *live_path);
    if (!waited.ok()) c.log->warn("live: {}", waited.ToString());
  }
  const Status live_status = live_path != nullptr ? live_path->Stop() : OkStatus();
  RETURN_IF_ERROR(served);
  RETURN_IF_ERROR(live_status);
  if (live_path != nullptr) RETURN_IF_ERROR(heartbeat.Beat("done"));
  return OkStatus();
}

}  // namespace colon3r::service
