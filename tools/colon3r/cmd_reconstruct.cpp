// `colon3r reconstruct --checkpoint C --data D --format F --out DIR [--config CFG]
//  [--device cpu|cuda|cuda:N] [--max-windows N] [--intrinsics predicted|calibrated]`: the map of
// every sequence of a dataset, offline.
// Each sequence is cut into consecutive windows of window.frames frames, map.stride apart (CFG's
// blocks, the defaults without --config; the input size is model.image_size or the checkpoint's),
// every window is predicted (eval, no grad) and chained into a mapping::GlobalMap, and the map
// directory is written (mapping/map_io.hpp): DIR itself for one sequence, DIR/<sequence>/ for
// several. colon3r-mapper builds the same map from live windows.
#include <ATen/ATen.h>
#include <c10/core/GradMode.h>
#include <c10/util/Exception.h>

#include <cstdio>
#include <filesystem>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "colon3r/adaptation/checkpointer.hpp"
#include "colon3r/adaptation/run.hpp"
#include "colon3r/core/config.hpp"
#include "colon3r/core/logging.hpp"
#include "colon3r/data/window_dataset.hpp"
#include "colon3r/data/window_tensors.hpp"
#include "colon3r/data/windows.hpp"
#include "colon3r/idl/colon3r_config.pb.h"
#include "colon3r/mapping/global_map.hpp"
#include "colon3r/mapping/map_io.hpp"
#include "colon3r/mapping/window_prediction.hpp"
#include "colon3r/model/checkpoint.hpp"
#include "commands.hpp"

namespace colon3r::cli {
namespace {

namespace fs = std::filesystem;

// What every window of the run shares.
struct Reconstruction {
  data::DatasetFormat format = data::DatasetFormat::kVideo;
  std::shared_ptr<model::Vggt> model;
  at::Device device = at::kCPU;
  data::PrepareOptions prepare;
  mapping::MapOptions options;
  bool calibrated_intrinsics = false;  // the dataset's pinhole K instead of the predicted one
};

Result<config::Colon3rConfig> ReadConfig(const Flags& flags) {
  config::Colon3rConfig config;
  if (flags.Has("config")) {
    const std::string path = flags.Get("config");
    Status loaded = LoadConfig(path, &config);
    if (!loaded.ok()) return loaded.WithContext("--config " + path);
  }
  return config;
}

Result<Reconstruction> Prepare(const Flags& flags, const config::Colon3rConfig& config) {
  Reconstruction r;
  auto format = data::ResolveDatasetFormat(flags.Get("format"), flags.Get("data"));
  if (!format.ok()) return format.status().WithContext("--format");
  r.format = *format;
  const std::string intrinsics = flags.Get("intrinsics");
  if (intrinsics != "predicted" && intrinsics != "calibrated") {
    return InvalidArgumentError("--intrinsics '" + intrinsics +
                                "': expected predicted or calibrated");
  }
  r.calibrated_intrinsics = intrinsics == "calibrated";
  ASSIGN_OR_RETURN(r.device, adaptation::ParseDevice(flags.Get("device"), "--device"));
  const std::string checkpoint = flags.Get("checkpoint");
  auto model = model::LoadVggt(checkpoint, at::kFloat);
  if (!model.ok()) return model.status().WithContext("--checkpoint " + checkpoint);
  r.model = *model;
  r.model->eval();
  r.model->to(r.device);
  r.prepare.image_size = adaptation::ImageSizeOf(config, r.model->config());
  r.prepare.patch_size = static_cast<int>(r.model->config().patch_size);
  if (r.prepare.image_size % r.prepare.patch_size != 0) {
    return InvalidArgumentError("model.image_size = " + std::to_string(r.prepare.image_size) +
                                ": must be a multiple of the checkpoint's patch_size " +
                                std::to_string(r.prepare.patch_size));
  }
  r.options = mapping::MapOptions::FromConfig(config.map(), config.window().frames(),
                                              static_cast<uint64_t>(config.seed()));
  RETURN_IF_ERROR(r.options.Validate().WithContext("--config map block"));
  return r;
}

// One window: read, prepare, predict, chain.
Result<mapping::ChainLink> AddWindow(const Reconstruction& r, const data::WindowRef& ref,
                                     mapping::GlobalMap* map) {
  const data::WindowSpec& w = ref.spec;
  ASSIGN_OR_RETURN(const data::Sequence seq,
                   data::ReadDataset(r.format, ref.path, data::FrameRange{w.start, w.frames}));
  ASSIGN_OR_RETURN(const data::WindowTensors tensors, data::PrepareWindow(seq, r.prepare, w.start));
  std::vector<int64_t> ids;
  std::vector<double> timestamps;
  for (int64_t k = 0; k < tensors.frames(); ++k) {
    ids.push_back(w.start + k);
    const bool timed = seq.timestamps_s.size() == static_cast<size_t>(tensors.frames());
    timestamps.push_back(timed ? seq.timestamps_s[static_cast<size_t>(k)]
                               : static_cast<double>(w.start + k));
  }
  try {
    c10::NoGradGuard no_grad;
    model::VggtForwardOptions forward;
    forward.points = false;  // the map unprojects the depth with the predicted cameras
    ASSIGN_OR_RETURN(model::VggtOutput out,
                     r.model->Forward(tensors.images.to(r.device).unsqueeze(0), forward));
    if (r.calibrated_intrinsics) {
      if (!tensors.intrinsics.defined()) {
        return InvalidArgumentError("--intrinsics calibrated: " + ref.path +
                                    " has no pinhole calibration");
      }
      out.intrinsics = tensors.intrinsics.unsqueeze(0).to(out.depth.options());
    }
    ASSIGN_OR_RETURN(const mapping::WindowPrediction prediction,
                     mapping::ToWindowPrediction(out, tensors.images, ids, timestamps, w.sequence,
                                                 /*teacher_version=*/0));
    return map->AddWindow(prediction);
  } catch (const c10::Error& e) {
    return InternalError(std::string("LibTorch: ") + e.what_without_backtrace());
  }
}

Status Reconstruct(const Reconstruction& r, const std::vector<data::WindowRef>& refs,
                   const std::string& out, bool one_sequence) {
  auto log = GetLogger("reconstruct");
  std::map<std::string, std::vector<const data::WindowRef*>> by_sequence;
  std::vector<std::string> order;
  for (const data::WindowRef& ref : refs) {
    if (by_sequence.count(ref.spec.sequence) == 0) order.push_back(ref.spec.sequence);
    by_sequence[ref.spec.sequence].push_back(&ref);
  }
  adaptation::Progress progress("reconstruct", 0, static_cast<int64_t>(refs.size()));
  int64_t done = 0;
  for (const std::string& name : order) {
    mapping::GlobalMap map(r.options);
    for (const data::WindowRef* ref : by_sequence[name]) {
      auto link = AddWindow(r, *ref, &map);
      if (!link.ok()) {
        return link.status().WithContext("--data " + ref->path + " window at frame " +
                                         std::to_string(ref->spec.start));
      }
      const mapping::MapSummary s = map.Summary();
      progress.Update(++done, "sequence=" + name + " points=" + std::to_string(s.points) +
                                  " fragments=" + std::to_string(s.fragments));
    }
    const std::string dir = one_sequence ? out : (fs::path(out) / name).string();
    Status written = mapping::WriteMap(map, dir);
    if (!written.ok()) return written.WithContext("--out " + out);
    const mapping::MapSummary s = map.Summary();
    log->info(
        "map sequence={} dir={} windows={} frames={} points={} fragments={} drift_cm={:.4f} "
        "voxel_cm={}",
        name, dir, s.windows, s.frames, s.points, s.fragments, s.drift_cm, s.voxel_cm);
    std::printf("%s: %lld windows, %lld frames, %lld points, %lld fragments -> %s\n", name.c_str(),
                static_cast<long long>(s.windows), static_cast<long long>(s.frames),
                static_cast<long long>(s.points), static_cast<long long>(s.fragments), dir.c_str());
  }
  std::fflush(stdout);
  return OkStatus();
}

Status RunReconstruct(const Flags& flags) {
  ASSIGN_OR_RETURN(const config::Colon3rConfig config, ReadConfig(flags));
  ASSIGN_OR_RETURN(const int64_t max_windows, flags.GetIntAtLeast("max-windows", 0));
  ASSIGN_OR_RETURN(const Reconstruction r, Prepare(flags, config));
  data::DatasetSpec spec;
  spec.format = r.format;
  spec.root = flags.Get("data");
  spec.window_frames = r.options.window_frames;
  spec.stride = r.options.EffectiveStride();
  spec.max_windows = max_windows;
  auto refs = data::ListWindows(spec);
  if (!refs.ok()) return refs.status().WithContext("--data " + spec.root);
  bool one_sequence = true;
  for (const data::WindowRef& ref : *refs) one_sequence &= ref.path == refs->front().path;
  GetLogger("reconstruct")
      ->info("reconstruct data={} windows={} frames={} stride={} size={} device={} surface={}",
             spec.root, refs->size(), spec.window_frames, spec.stride, r.prepare.image_size,
             r.device.str(), r.options.surface && mapping::GlobalMap::SurfaceSupported());
  return Reconstruct(r, *refs, flags.Get("out"), one_sequence);
}

}  // namespace

Command ReconstructCommand() {
  return {"reconstruct",
          "build the 3D map of every sequence of a dataset: windows chained by robust Sim(3), "
          "fused points, surface, trajectory (PLY, glTF, TUM, PNG, map.json)",
          "colon3r reconstruct --checkpoint C --data D [--format c3vd|simcol3d|video] --out DIR "
          "[--config CFG] [--device cpu|cuda|cuda:N] [--max-windows N] "
          "[--intrinsics predicted|calibrated]",
          {{"checkpoint", "VGGT weights (official model.safetensors or a Colon3R checkpoint)",
            false, true, ""},
           {"data", "dataset root: a sequence or a folder of sequences", false, true, ""},
           {"format", "dataset layout: c3vd, simcol3d or video (default: detected)", false, false, ""},
           {"out", "map directory (one sequence) or parent of one per sequence", false, true, ""},
           {"config",
            "configuration (.pbtxt): window.frames, the map block, model.image_size (defaults "
            "without it)",
            false, false, ""},
           {"device", "cpu, cuda or cuda:N", false, false, "cpu"},
           {"intrinsics",
            "camera that unprojects the predicted depth: predicted (from the predicted field of "
            "view) or calibrated (the dataset's pinhole camera)",
            false, false, "predicted"},
           {"max-windows", "map only the first N windows (0 = all)", false, false, "0"}},
          &RunReconstruct};
}

}  // namespace colon3r::cli
