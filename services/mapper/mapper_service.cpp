#include "mapper_service.hpp"

#include <ATen/ATen.h>
#include <c10/core/GradMode.h>
#include <spdlog/spdlog.h>

#include <chrono>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "colon3r/adaptation/run.hpp"
#include "colon3r/mapping/global_map.hpp"
#include "colon3r/mapping/map_io.hpp"
#include "colon3r/mapping/window_prediction.hpp"
#include "colon3r/model/parameter_groups.hpp"
#include "colon3r/service/wire.hpp"
#include "colon3r/transport/names.hpp"
#include "colon3r/transport/qos.hpp"
#include "colon3r/transport/snapshot.hpp"

namespace colon3r::service {
namespace fs = std::filesystem;
namespace {

int64_t NowNs() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

// A live window's tensors, checked: images [S,3,H,W] F32, frame_ids [S] I64, timestamps [S] F64,
// capture_ns [S] I64.
struct LiveWindow {
  at::Tensor images;
  std::vector<int64_t> frame_ids;
  std::vector<double> timestamps;
  int64_t last_capture_ns = 0;
};

Status LiveFieldError(const std::string& field, const std::string& what) {
  return InvalidArgumentError("topic " + std::string(transport::kLiveWindowTopic) +
                              " field tensors[" + field + "]: " + what);
}

Result<LiveWindow> FromLiveWindowMsg(const transport::WindowMsg& m, int64_t frames) {
  LiveWindow w;
  const at::Tensor* images = transport::FindTensor(m.tensors, "images");
  if (images == nullptr || images->dim() != 4 || images->size(0) != frames ||
      images->size(1) != 3 || images->scalar_type() != at::kFloat) {
    return LiveFieldError("images", "expected [" + std::to_string(frames) + ",3,H,W] F32");
  }
  w.images = *images;
  auto vector_of = [&](const char* name, at::ScalarType type) -> Result<at::Tensor> {
    const at::Tensor* t = transport::FindTensor(m.tensors, name);
    if (t == nullptr || t->dim() != 1 || t->size(0) != frames || t->scalar_type() != type) {
      return LiveFieldError(name, "expected [" + std::to_string(frames) + "] " +
                                      std::string(c10::toString(type)));
    }
    return t->contiguous();
  };
  ASSIGN_OR_RETURN(const at::Tensor ids, vector_of("frame_ids", at::kLong));
  ASSIGN_OR_RETURN(const at::Tensor stamps, vector_of("timestamps", at::kDouble));
  ASSIGN_OR_RETURN(const at::Tensor capture, vector_of("capture_ns", at::kLong));
  w.frame_ids.assign(ids.data_ptr<int64_t>(), ids.data_ptr<int64_t>() + frames);
  w.timestamps.assign(stamps.data_ptr<double>(), stamps.data_ptr<double>() + frames);
  w.last_capture_ns = capture.data_ptr<int64_t>()[frames - 1];
  return w;
}

transport::MapSummaryMsg ToSummaryMsg(const std::string& run_id, const mapping::MapSummary& s,
                                      int64_t dropped, double latency_ms, int pass) {
  transport::MapSummaryMsg m;
  m.run_id = run_id;
  m.frames = s.frames;
  m.windows = s.windows;
  m.points = s.points;
  m.fragments = s.fragments;
  for (int i = 0; i < 3; ++i) {
    m.extent_min[i] = s.extent_min[i];
    m.extent_max[i] = s.extent_max[i];
  }
  m.drift_cm = s.drift_cm;
  m.teacher_version = s.teacher_version;
  m.dropped_frames = dropped;
  m.latency_ms = latency_ms;
  m.timestamp_ns = NowNs();
  m.attrs_json = nlohmann::json{{"voxel_cm", s.voxel_cm}, {"pass", pass}}.dump();
  return m;
}

// The mapper's working state: the teacher, the map of the current pass, where it goes.
struct Mapper {
  ServiceContext* c = nullptr;
  adaptation::AdaptationRun run;
  std::shared_ptr<model::Vggt> teacher;
  model::NamedTensors tensors;
  mapping::MapOptions options;
  std::optional<mapping::GlobalMap> map;
  fs::path dir;
  int64_t version = 0;
  int64_t last_frame = -1;
  int64_t dropped = 0;
  int64_t since_write = 0;
  int pass = 0;
  double latency_ms = 0;

  Status Write() {
    if (!map || map->links().empty()) return OkStatus();
    RETURN_IF_ERROR(mapping::WriteMap(*map, dir.string()));
    since_write = 0;
    const mapping::MapSummary s = map->Summary();
    c->log->info("map written dir={} pass={} windows={} frames={} points={} fragments={}",
                 dir.string(), pass, s.windows, s.frames, s.points, s.fragments);
    return OkStatus();
  }

  // One LiveWindow message: an end-of-stream marker (true), a malformed window (logged, skipped)
  // or a window mapped, with its summary published.
  Result<bool> Handle(const transport::WindowMsg& msg, Heartbeat& heartbeat,
                      transport::Writer<transport::MapSummaryMsg>& summary_writer) {
    if (msg.slot < 0) {  // end of stream: `update` frames captured, `start` frames dropped
      dropped = msg.start;
      c->log->info("end of stream: windows={} frames={} dropped={}", msg.window_index, msg.update,
                   msg.start);
      return true;
    }
    auto w = FromLiveWindowMsg(msg, c->config.window().frames());
    if (!w.ok()) {
      c->log->warn("{} (window {}): rejected", w.status().message(), msg.window_index);
      return false;
    }
    RETURN_IF_ERROR(heartbeat.Beat("working", map->Summary().windows));
    RETURN_IF_ERROR(Add(*w, msg.sequence));
    RETURN_IF_ERROR(
        summary_writer.Write(ToSummaryMsg(c->run_id, map->Summary(), dropped, latency_ms, pass)));
    return false;
  }

  Status Add(const LiveWindow& w, const std::string& sequence) {
    if (!w.frame_ids.empty() && w.frame_ids.front() <= last_frame - options.window_frames) {
      // Frame ids went back: a looping source started a new pass.
      RETURN_IF_ERROR(Write());
      ++pass;
      map.emplace(options);
      c->log->info("new pass {}: frame ids restart at {}", pass, w.frame_ids.front());
    }
    const auto t0 = std::chrono::steady_clock::now();
    c10::NoGradGuard no_grad;
    model::VggtForwardOptions fo;
    fo.points = false;  // the map unprojects the depth with the predicted cameras
    if (run.device.is_cuda()) fo.autocast_dtype = at::kBFloat16;
    ASSIGN_OR_RETURN(const model::VggtOutput out,
                     teacher->Forward(w.images.to(run.device).unsqueeze(0), fo));
    ASSIGN_OR_RETURN(mapping::WindowPrediction p,
                     mapping::ToWindowPrediction(out, w.images, w.frame_ids, w.timestamps,
                                                 sequence, version));
    const auto t1 = std::chrono::steady_clock::now();
    ASSIGN_OR_RETURN(const mapping::ChainLink link, map->AddWindow(p));
    last_frame = w.frame_ids.back();
    latency_ms = static_cast<double>(NowNs() - w.last_capture_ns) / 1e6;
    const double predict_ms = std::chrono::duration<double, std::milli>(t1 - t0).count();
    const double map_ms =
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t1).count();
    c->log->info("window={} frames={}..{} version={} inliers={}/{} residual={:.4f} "
                 "new_fragment={} predict_ms={:.1f} map_ms={:.1f} latency_ms={:.1f}",
                 link.window, w.frame_ids.front(), w.frame_ids.back(), version, link.inliers,
                 link.correspondences, link.residual_cm, link.new_fragment, predict_ms, map_ms,
                 latency_ms);
    ++since_write;
    if (c->config.map().write_every() > 0 && since_write >= c->config.map().write_every()) {
      RETURN_IF_ERROR(Write());
    }
    return OkStatus();
  }
};

Result<Mapper> MakeMapper(ServiceContext& c) {
  Mapper m;
  m.c = &c;
  ASSIGN_OR_RETURN(m.run, adaptation::AdaptationRun::FromConfig(c.config, c.run_options));
  ASSIGN_OR_RETURN(m.teacher, adaptation::LoadTeacher(m.run));
  m.tensors = model::NamedTrainableParameters(*m.teacher);
  m.options = mapping::MapOptions::FromConfig(c.config.map(), c.config.window().frames(),
                                              c.config.seed());
  m.map.emplace(m.options);
  m.dir = LiveMapDir(c.config);
  return m;
}

}  // namespace

Status RunMapper(ServiceContext& c) {
  ASSIGN_OR_RETURN(Mapper m, MakeMapper(c));
  ASSIGN_OR_RETURN(auto live_reader, transport::Reader<transport::WindowMsg>::Create(
                                         *c.participant, transport::kLiveWindowTopic,
                                         transport::QosClass::kWork, c.run_id));
  ASSIGN_OR_RETURN(auto summary_writer, transport::Writer<transport::MapSummaryMsg>::Create(
                                            *c.participant, transport::kMapSummaryTopic,
                                            transport::QosClass::kState));
  ASSIGN_OR_RETURN(ControlReader control, ControlReader::Create(c));
  ASSIGN_OR_RETURN(Heartbeat heartbeat, Heartbeat::Create(c));
  ASSIGN_OR_RETURN(transport::SnapshotReceiver receiver,
                   transport::SnapshotReceiver::Create(
                       *c.participant, transport::kTeacherWeightsManifestTopic,
                       transport::kTeacherWeightsChunkTopic,
                       transport::kTeacherWeightsRequestTopic, c.run_id));
  ASSIGN_OR_RETURN(transport::WaitSet waitset, transport::WaitSet::Create(*c.participant));
  RETURN_IF_ERROR(waitset.Attach(live_reader));
  RETURN_IF_ERROR(waitset.Attach(control.reader()));
  RETURN_IF_ERROR(receiver.AttachTo(waitset));
  RETURN_IF_ERROR(waitset.AttachGuard(*c.stop));
  c.log->info("mapper dir={} device={} stride={} voxel_cm={} max_points={}", m.dir.string(),
              m.run.device.str(), m.options.stride, m.options.voxel_cm, m.options.max_points);

  bool ended = false;
  while (!c.shutdown->requested() && !ended) {
    RETURN_IF_ERROR(heartbeat.Beat("ready", m.map->Summary().windows));
    ASSIGN_OR_RETURN(const bool woke, waitset.Wait(std::chrono::milliseconds(200)));
    (void)woke;
    RETURN_IF_ERROR(control.Poll().status());
    if (control.state().done) break;
    ASSIGN_OR_RETURN(std::optional<transport::WeightsSnapshot> snapshot, receiver.Poll());
    if (snapshot) {
      RETURN_IF_ERROR(ApplySnapshot(*snapshot, m.tensors));
      m.version = snapshot->version;
      c.log->info("weights version={} as_of_update={}", m.version, snapshot->as_of_update);
    }
    ASSIGN_OR_RETURN(auto windows, live_reader.Take());
    for (const transport::WindowMsg& msg : windows) {
      ASSIGN_OR_RETURN(const bool end, m.Handle(msg, heartbeat, summary_writer));
      ended = ended || end;
    }
  }
  RETURN_IF_ERROR(m.Write());
  RETURN_IF_ERROR(summary_writer.Write(
      ToSummaryMsg(c.run_id, m.map->Summary(), m.dropped, m.latency_ms, m.pass)));
  RETURN_IF_ERROR(heartbeat.Beat("done", m.map->Summary().windows));
  return OkStatus();
}

}  // namespace colon3r::service
