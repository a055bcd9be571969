// Live latency: a video played at its real frame rate through the live path the services run —
// capture thread -> bounded FrameQueue (drop-oldest) -> LiveWindower -> VGGT prediction ->
// GlobalMap::AddWindow — in one process, so that the numbers are the work of each stage without
// DDS (tools/bench/transport_bench gives the transport's share). Per window: capture of its last
// frame -> window complete, -> predicted, -> map updated; frames dropped by the queue under
// overload. Prints a Markdown table (median / p90 / max per stage) and, with --json, writes it.
//
//   live_latency --video runs/demo/data/heldout/invivo/seq101/video.avi --preset tiny
//                --image-size 112 [--checkpoint C] [--device cpu|cuda] [--fps F] [--frames N]
//
// --checkpoint loads trained weights (the numbers do not depend on them); otherwise the preset
// with random weights. On CUDA the aggregator runs under bf16 autocast as the official inference.
#include <ATen/ATen.h>
#include <c10/core/GradMode.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <string>
#include <vector>

#include "colon3r/core/file_util.hpp"
#include "colon3r/core/flags.hpp"
#include "colon3r/core/logging.hpp"
#include "colon3r/data/frame_queue.hpp"
#include "colon3r/data/live_capture.hpp"
#include "colon3r/data/live_source.hpp"
#include "colon3r/data/live_windower.hpp"
#include "colon3r/mapping/global_map.hpp"
#include "colon3r/mapping/window_prediction.hpp"
#include "colon3r/model/checkpoint.hpp"
#include "colon3r/model/vggt.hpp"
#include "colon3r/model/vggt_config.hpp"
#include "colon3r/tensor/torch_compat.hpp"
#include "tool_main.hpp"

namespace colon3r {
namespace {

const std::vector<FlagSpec> kFlags = {
    {"video", "video file played live (MJPG AVI, or any container with videoio)", false, true, ""},
    {"checkpoint", "trained weights (default: --preset with random weights)", false, false, ""},
    {"preset", "model preset without --checkpoint: tiny | small | vggt_1b", false, false, "tiny"},
    {"image-size", "model input width (0 = the model's own)", false, false, "0"},
    {"device", "cpu | cuda", false, false, "cpu"},
    {"precision",
     "inference precision: f32 | autocast | bf16 | bf16-heads (default: autocast on cuda, f32 "
     "on cpu)",
     false, false, ""},
    {"fps", "playback rate (0 = the file's own)", false, false, "0"},
    {"frames", "stop after this many frames (0 = the whole file)", false, false, "0"},
    {"window", "frames per window", false, false, "8"},
    {"stride", "frames between window starts", false, false, "4"},
    {"queue", "frame queue capacity", false, false, "32"},
    {"json", "also write the results here", false, false, ""},
};

struct Sample {
  double window_ms = 0, predict_ms = 0, map_ms = 0, total_ms = 0;
};

double Ms(int64_t from_ns, int64_t to_ns) { return static_cast<double>(to_ns - from_ns) / 1e6; }

struct Stat {
  double median = 0, p90 = 0, max = 0;
};

Stat StatOf(std::vector<double> v) {
  Stat s;
  if (v.empty()) return s;
  std::sort(v.begin(), v.end());
  s.median = v[v.size() / 2];
  s.p90 = v[std::min(v.size() - 1, static_cast<size_t>(0.9 * static_cast<double>(v.size())))];
  s.max = v.back();
  return s;
}

Result<std::shared_ptr<model::Vggt>> LoadModel(const Flags& flags, const at::Device& device) {
  std::shared_ptr<model::Vggt> vggt;
  if (flags.Has("checkpoint")) {
    ASSIGN_OR_RETURN(vggt, model::LoadVggt(flags.Get("checkpoint")));
  } else {
    ASSIGN_OR_RETURN(const model::VggtConfig config,
                     model::VggtConfig::FromPreset(flags.Get("preset")));
    ASSIGN_OR_RETURN(vggt, model::CreateVggt(config, 0));
  }
  vggt->to(device);
  vggt->eval();
  return vggt;
}

// Consumes the queue until it is drained: windows -> prediction -> map; one Sample per window.
Result<std::vector<Sample>> Consume(data::FrameQueue& queue, data::LiveWindower& windower,
                                    model::Vggt& vggt, const at::Device& device,
                                    model::VggtForwardOptions fo, mapping::GlobalMap& map) {
  std::vector<Sample> samples;
  c10::NoGradGuard no_grad;
  fo.points = false;
  while (!queue.drained()) {
    std::optional<data::LiveFrame> frame = queue.Pop(std::chrono::milliseconds(100));
    if (!frame) continue;
    ASSIGN_OR_RETURN(std::optional<data::LiveWindow> w, windower.Add(*frame));
    if (!w) continue;
    Sample s;
    const int64_t captured = w->capture_ns.back(), ready = data::RealtimeNs();
    ASSIGN_OR_RETURN(const model::VggtOutput out,
                     vggt.Forward(w->tensors.images.to(device).unsqueeze(0), fo));
    ASSIGN_OR_RETURN(mapping::WindowPrediction p,
                     mapping::ToWindowPrediction(out, w->tensors.images, w->frame_ids,
                                                 w->timestamps_s, "live", 0));
    const int64_t predicted = data::RealtimeNs();
    RETURN_IF_ERROR(map.AddWindow(p).status());
    const int64_t mapped = data::RealtimeNs();
    s.window_ms = Ms(captured, ready);
    s.predict_ms = Ms(ready, predicted);
    s.map_ms = Ms(predicted, mapped);
    s.total_ms = Ms(captured, mapped);
    samples.push_back(s);
  }
  return samples;
}

// The table on stdout and, with --json, the same numbers in a file.
Status Report(const Flags& flags, const std::vector<Sample>& samples, double seconds,
              const data::FrameQueue::Stats& qs, const mapping::MapSummary& ms, int image_size,
              double fps) {
  const bool cuda = flags.Get("device") == "cuda";
  const std::string window = flags.Get("window"), stride = flags.Get("stride");
  const std::string capacity = flags.Get("queue");
  std::vector<double> window_ms, predict_ms, map_ms, total_ms;
  for (const Sample& s : samples) {
    window_ms.push_back(s.window_ms);
    predict_ms.push_back(s.predict_ms);
    map_ms.push_back(s.map_ms);
    total_ms.push_back(s.total_ms);
  }
  const std::string model_name =
      (flags.Has("checkpoint") ? flags.Get("checkpoint") : flags.Get("preset")) + " (" +
      (flags.Has("precision") ? flags.Get("precision") : (cuda ? "autocast" : "f32")) + ")";
  std::printf("live latency: %s, %s, %d px wide model input, %s-frame windows every %s frames, "
              "%.1f fps source, queue %s\n",
              model_name.c_str(), cuda ? CudaDeviceName().c_str() : "CPU", image_size,
              window.c_str(), stride.c_str(), fps, capacity.c_str());
  std::printf("\n| stage | median ms | p90 ms | max ms |\n|---|---|---|---|\n");
  nlohmann::json j{{"model", model_name}, {"device", cuda ? CudaDeviceName() : "cpu"},
                   {"image_size", image_size}, {"window", std::stoll(window)},
                   {"stride", std::stoll(stride)}, {"fps", fps}, {"queue", std::stoll(capacity)}};
  const std::vector<std::pair<std::string, std::vector<double>*>> rows = {
      {"capture -> window complete", &window_ms},
      {"window -> predicted", &predict_ms},
      {"predicted -> map updated", &map_ms},
      {"capture -> map updated", &total_ms}};
  for (const auto& [name, v] : rows) {
    const Stat s = StatOf(*v);
    std::printf("| %s | %.1f | %.1f | %.1f |\n", name.c_str(), s.median, s.p90, s.max);
    j["stages"][name] = {{"median_ms", s.median}, {"p90_ms", s.p90}, {"max_ms", s.max}};
  }
  std::printf("\n%zu windows, %lld frames captured, %lld dropped by the queue (%.1f %%), "
              "%.1f s, %.2f windows/s; map: %lld points, %lld fragments\n",
              samples.size(), static_cast<long long>(qs.pushed),
              static_cast<long long>(qs.dropped),
              qs.pushed > 0 ? 100.0 * static_cast<double>(qs.dropped) /
                                  static_cast<double>(qs.pushed)
                            : 0.0,
              seconds, static_cast<double>(samples.size()) / seconds,
              static_cast<long long>(ms.points), static_cast<long long>(ms.fragments));
  j["windows"] = samples.size();
  j["frames"] = qs.pushed;
  j["dropped"] = qs.dropped;
  j["seconds"] = seconds;
  j["map_points"] = ms.points;
  if (samples.empty()) {
    return FailedPreconditionError("--video " + flags.Get("video") +
                                   ": no window completed (fewer frames than --window)");
  }
  if (flags.Has("json")) RETURN_IF_ERROR(WriteFileAtomically(flags.Get("json"), j.dump(2) + "\n"));
  return OkStatus();
}

Status Run(const Flags& flags) {
  RETURN_IF_ERROR(InitLogging("warn"));
  const bool cuda = flags.Get("device") == "cuda";
  if (cuda && !CudaAvailable()) return UnavailableError("--device cuda: no CUDA device here");
  const at::Device device = cuda ? at::Device(at::kCUDA) : at::Device(at::kCPU);
  ASSIGN_OR_RETURN(std::shared_ptr<model::Vggt> vggt, LoadModel(flags, device));
  ASSIGN_OR_RETURN(const model::InferencePrecision precision,
                   model::ParseInferencePrecision(
                       flags.Has("precision") ? flags.Get("precision")
                                              : (cuda ? std::string("autocast") : "f32")));
  model::VggtForwardOptions forward;
  RETURN_IF_ERROR(vggt->SetInferencePrecision(precision, &forward));
  ASSIGN_OR_RETURN(const long long image_size, flags.GetIntAtLeast("image-size", 0));
  ASSIGN_OR_RETURN(const long long window, flags.GetIntAtLeast("window", 2));
  ASSIGN_OR_RETURN(const long long stride, flags.GetIntAtLeast("stride", 1));
  ASSIGN_OR_RETURN(const long long capacity, flags.GetIntAtLeast("queue", 1));
  ASSIGN_OR_RETURN(const long long max_frames, flags.GetIntAtLeast("frames", 0));
  ASSIGN_OR_RETURN(const double fps, flags.GetDouble("fps"));

  data::LiveSourceOptions so;
  so.fps = fps;
  so.max_frames = max_frames;
  ASSIGN_OR_RETURN(std::unique_ptr<data::LiveSource> source,
                   data::LiveSource::Open("video_file", flags.Get("video"), so));
  const double source_fps = source->fps();
  data::LiveWindowerOptions wo;
  wo.window_frames = window;
  wo.stride = stride;
  wo.prepare.image_size = image_size > 0 ? static_cast<int>(image_size) : vggt->config().img_size;
  wo.prepare.patch_size = vggt->config().patch_size;
  ASSIGN_OR_RETURN(data::LiveWindower windower, data::LiveWindower::Create(wo, source->name()));
  mapping::MapOptions mo;
  mo.window_frames = static_cast<int>(window);
  mo.stride = static_cast<int>(stride);
  mo.surface = false;  // the live map is the fused cloud; the surface is built at the end
  mapping::GlobalMap map(mo);

  data::FrameQueue queue(static_cast<size_t>(capacity));
  const auto t0 = std::chrono::steady_clock::now();
  data::LiveCapture capture(std::move(source), &queue);
  ASSIGN_OR_RETURN(const std::vector<Sample> samples, Consume(queue, windower, *vggt, device, forward, map));
  capture.Stop();
  RETURN_IF_ERROR(capture.status());
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();

  return Report(flags, samples, seconds, queue.stats(), map.Summary(), wo.prepare.image_size,
                fps > 0 ? fps : source_fps);
}

}  // namespace
}  // namespace colon3r

int main(int argc, char** argv) {
  return colon3r::ToolMain(argc, argv, "live_latency", colon3r::kFlags, colon3r::Run);
}
