#include "live_ingest.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <filesystem>
#include <optional>
#include <utility>
#include <vector>

#include "colon3r/adaptation/run.hpp"
#include "colon3r/transport/names.hpp"
#include "colon3r/transport/qos.hpp"

namespace colon3r::service {
namespace {

namespace fs = std::filesystem;

constexpr std::chrono::milliseconds kPollInterval(200);

// The model whose input the live windows are prepared for: Theta_0 when its file is here (what
// the teacher predicts with), else model.weights, else the preset.
Result<model::VggtConfig> LiveModelConfig(const ServiceContext& c) {
  const std::string init =
      !c.run_options.init_weights.empty()
          ? c.run_options.init_weights
          : (fs::path(c.config.run().dir()) / "checkpoints" / "theta0.safetensors").string();
  std::error_code ec;
  if (fs::is_regular_file(init, ec)) return adaptation::ModelConfigOfWeights(init);
  const std::string& weights = c.config.model().weights();
  if (!weights.empty() && fs::is_regular_file(weights, ec)) {
    return adaptation::ModelConfigOfWeights(weights);
  }
  auto preset = model::VggtConfig::FromPreset(c.config.model().preset());
  if (!preset.ok()) return preset.status().WithContext("model.preset");
  return preset;
}

at::Tensor LongTensor(const std::vector<int64_t>& values) {
  return at::tensor(at::ArrayRef<int64_t>(values), at::kLong);
}

}  // namespace

Result<data::LiveWindowerOptions> LiveWindowerOptionsOf(const ServiceContext& c) {
  ASSIGN_OR_RETURN(const model::VggtConfig model_config, LiveModelConfig(c));
  data::LiveWindowerOptions o;
  o.window_frames = c.config.window().frames();
  o.stride = c.config.map().stride() > 0 ? c.config.map().stride()
                                         : std::max<int64_t>(1, o.window_frames / 2);
  o.prepare.image_size = adaptation::ImageSizeOf(c.config, model_config);
  o.prepare.patch_size = static_cast<int>(model_config.patch_size);
  RETURN_IF_ERROR(o.Validate());
  return o;
}

Result<std::unique_ptr<LiveIngest>> LiveIngest::Start(ServiceContext& c) {
  const config::LiveConfig& live = c.config.pipeline().live();
  data::LiveSourceOptions options;
  options.fps = live.fps();
  options.loop = live.loop();
  options.idle_timeout_s = live.idle_timeout_s();
  options.max_frames = live.max_frames();
  if (live.queue_frames() < 1) {
    return InvalidArgumentError(
        "pipeline.live.queue_frames = " + std::to_string(live.queue_frames()) + ": must be >= 1");
  }
  ASSIGN_OR_RETURN(const data::LiveWindowerOptions windowing, LiveWindowerOptionsOf(c));
  ASSIGN_OR_RETURN(std::unique_ptr<data::LiveSource> source,
                   data::LiveSource::Open(live.kind(), live.uri(), options));
  ASSIGN_OR_RETURN(data::LiveWindower windower,
                   data::LiveWindower::Create(windowing, source->name()));
  ASSIGN_OR_RETURN(auto writer,
                   transport::Writer<transport::WindowMsg>::Create(
                       *c.participant, transport::kLiveWindowTopic, transport::QosClass::kWork));
  c.log->info("live kind={} source={} fps={:.3f} queue_frames={} window={} stride={} size={}",
              live.kind(), source->name(), source->fps(), live.queue_frames(),
              windowing.window_frames, windowing.stride, windowing.prepare.image_size);
  std::unique_ptr<LiveIngest> ingest(new LiveIngest(c, std::move(source), std::move(windower),
                                                    std::move(writer),
                                                    static_cast<size_t>(live.queue_frames())));
  LiveIngest* self = ingest.get();
  ingest->thread_ = std::thread([self] {
    self->status_ = self->Run();
    self->finished_.store(true);
  });
  return ingest;
}

LiveIngest::LiveIngest(ServiceContext& c, std::unique_ptr<data::LiveSource> source,
                       data::LiveWindower windower, transport::Writer<transport::WindowMsg> writer,
                       size_t queue_frames)
    : c_(c),
      source_(std::move(source)),
      source_name_(source_->name()),
      windower_(std::move(windower)),
      writer_(std::move(writer)),
      queue_(queue_frames) {}

LiveIngest::~LiveIngest() { (void)Stop(); }

Status LiveIngest::Stop() {
  stop_.store(true);
  if (thread_.joinable()) thread_.join();
  return status_;
}

bool LiveIngest::Stopping() const { return stop_.load() || c_.shutdown->requested(); }

void LiveIngest::WaitForReader() {
  const auto deadline =
      std::chrono::steady_clock::now() +
      std::chrono::duration_cast<std::chrono::steady_clock::duration>(
          std::chrono::duration<double>(c_.config.pipeline().startup_timeout_s()));
  while (!Stopping() && std::chrono::steady_clock::now() < deadline) {
    if (writer_.WaitForReaders(1, kPollInterval).ok()) return;
  }
  if (!Stopping()) {
    c_.log->warn(
        "topic {}: no reader after {:.0f} s (pipeline.startup_timeout_s); capturing anyway",
        transport::kLiveWindowTopic, c_.config.pipeline().startup_timeout_s());
  }
}

Status LiveIngest::Run() {
  WaitForReader();
  if (Stopping()) return PublishEnd();
  capture_ = std::make_unique<data::LiveCapture>(std::move(source_), &queue_);
  Status status;
  while (status.ok() && !Stopping()) {
    std::optional<data::LiveFrame> frame = queue_.Pop(kPollInterval);
    if (!frame) {
      if (queue_.drained()) break;
      continue;
    }
    auto window = windower_.Add(*frame);
    if (!window.ok()) {
      c_.log->warn("live frame skipped: {}", window.status().ToString());
      continue;
    }
    if (window->has_value()) status = Publish(**window);
  }
  capture_->Stop();  // never waits for anyone: interrupts the source and joins
  if (status.ok()) status = capture_->status();
  const Status end = PublishEnd();
  return status.ok() ? end : status;
}

Status LiveIngest::Publish(const data::LiveWindow& w) {
  transport::WindowMsg m;
  m.run_id = c_.run_id;
  m.update = 0;
  m.slot = 0;
  m.window_index = w.index;
  m.sequence = w.tensors.sequence;
  m.start = w.tensors.start;
  const int64_t published_ns = data::RealtimeNs();
  m.tensors = {{"images", w.tensors.images},
               {"frame_ids", LongTensor(w.frame_ids)},
               {"timestamps", at::tensor(at::ArrayRef<double>(w.timestamps_s), at::kDouble)},
               {"capture_ns", LongTensor(w.capture_ns)},
               {"published_ns", LongTensor({published_ns})}};
  // Work QoS: a mapper that falls behind blocks this write (never the capture thread, whose queue
  // drops the oldest frames meanwhile), so consecutive windows keep sharing frames. A write that
  // stays blocked past the QoS's blocking time loses this one window, logged, not the stream.
  if (Status s = writer_.Write(m); !s.ok()) {
    c_.log->warn("live window={} not delivered (topic {}): {}", w.index,
                 transport::kLiveWindowTopic, s.message());
    return OkStatus();
  }
  const data::FrameQueue::Stats q = queue_.stats();
  c_.log->info("live window={} frames={}..{} dropped={} queue={} capture_to_publish_ms={:.1f}",
               w.index, w.frame_ids.front(), w.frame_ids.back(), q.dropped, q.depth,
               static_cast<double>(published_ns - w.capture_ns.back()) / 1e6);
  return OkStatus();
}

Status LiveIngest::PublishEnd() {
  transport::WindowMsg m;
  m.run_id = c_.run_id;
  m.slot = -1;
  m.window_index = windower_.windows();
  m.sequence = source_name_;
  m.update = capture_ != nullptr ? capture_->stats().frames : 0;
  m.start = queue_.dropped();
  c_.log->info("live end of stream: windows={} frames={} dropped={} errors={}", m.window_index,
               m.update, m.start, capture_ != nullptr ? capture_->stats().errors : 0);
  return writer_.Write(m);
}

}  // namespace colon3r::service
