// `colon3r simulate --domain D --format c3vd|simcol3d|video --frames N --seed S --out DIR
//  [--size WxH] [--preview]`: renders a sequence with the colon simulator and writes it in a
// dataset's on-disk format (libs/data: c3vd.hpp, simcol3d.hpp, video.hpp), so every reader and
// tool can be tried without a download. --preview adds DIR/preview.png, a contact sheet.
//
// SimCol3D stores a pinhole camera: a Scaramuzza domain is resampled to the virtual pinhole of
// MakeVirtualPinhole (same size, centre resolution kept) before writing. C3VD depth saturates at
// 10 cm (100 mm) and SimCol3D depth at 20 cm: farther pixels are stored as invalid.
#include <cstdio>
#include <filesystem>
#include <string>

#include "colon3r/core/logging.hpp"
#include "colon3r/data/preprocess.hpp"
#include "colon3r/data/simulator.hpp"
#include "colon3r/data/simulator_preview.hpp"
#include "colon3r/data/windows.hpp"
#include "commands.hpp"

namespace colon3r::cli {
namespace {

// "WxH" -> (W, H), both in [8, 4096].
Result<std::pair<int, int>> ParseSize(const std::string& text) {
  const size_t x = text.find_first_of("xX");
  int w = 0, h = 0;
  try {
    if (x == std::string::npos) throw std::invalid_argument("no x");
    size_t used_w = 0, used_h = 0;
    w = std::stoi(text.substr(0, x), &used_w);
    h = std::stoi(text.substr(x + 1), &used_h);
    if (used_w != x || used_h != text.size() - x - 1) throw std::invalid_argument("trailing");
  } catch (const std::exception&) {
    return InvalidArgumentError("--size '" + text + "': expected WxH, e.g. 320x256");
  }
  if (w < 8 || h < 8 || w > 4096 || h > 4096) {
    return InvalidArgumentError("--size '" + text + "': width and height must be in [8, 4096]");
  }
  return std::make_pair(w, h);
}

Status RunSimulate(const Flags& flags) {
  auto log = GetLogger("cli");
  ASSIGN_OR_RETURN(const data::DatasetFormat format, data::ParseDatasetFormat(flags.Get("format")));
  ASSIGN_OR_RETURN(const long long frames, flags.GetInt("frames"));
  ASSIGN_OR_RETURN(const long long seed, flags.GetInt("seed"));
  ASSIGN_OR_RETURN(const auto size, ParseSize(flags.Get("size")));
  if (frames < 1)
    return InvalidArgumentError("--frames must be >= 1, got " + std::to_string(frames));
  if (seed < 0) return InvalidArgumentError("--seed must be >= 0, got " + std::to_string(seed));
  const std::string out = flags.Get("out");

  ASSIGN_OR_RETURN(const data::SimulatorOptions options,
                   data::LoadSimulatorPreset(flags.Get("domain")));
  ASSIGN_OR_RETURN(const data::ColonSimulator simulator,
                   data::ColonSimulator::Create(options, static_cast<uint64_t>(seed)));
  ASSIGN_OR_RETURN(data::Sequence seq,
                   simulator.Render(static_cast<int>(frames), size.first, size.second));
  seq.name = std::filesystem::path(out).filename().string();
  if (format == data::DatasetFormat::kSimcol3d &&
      seq.camera.model == data::CameraSpec::Model::kScaramuzza) {
    ASSIGN_OR_RETURN(const data::CameraSpec pinhole, data::MakeVirtualPinhole(seq.camera));
    log->info(
        "simulate: SimCol3D stores a pinhole camera; resampling the Scaramuzza frames to "
        "fx=fy={:.3f} cx={:.1f} cy={:.1f}",
        pinhole.fx, pinhole.cx, pinhole.cy);
    ASSIGN_OR_RETURN(seq, data::ResampleToPinhole(seq, pinhole));
  }
  RETURN_IF_ERROR(data::WriteDataset(format, seq, out));
  if (flags.GetSwitch("preview")) {
    RETURN_IF_ERROR(data::WriteContactSheet(seq, out + "/preview.png"));
  }
  log->info("simulate domain={} seed={} frames={} size={}x{} format={} out={}{}",
            flags.Get("domain"), seed, frames, size.first, size.second,
            data::DatasetFormatName(format), out,
            flags.GetSwitch("preview") ? " (+preview.png)" : "");
  return OkStatus();
}

}  // namespace

Command SimulateCommand() {
  return {"simulate",
          "render a colon-simulator sequence and write it as a C3VD, SimCol3D or video dataset",
          "colon3r simulate --domain D --format c3vd|simcol3d|video --frames N --seed S --out DIR "
          "[--size WxH] [--preview]",
          {{"domain", "simulator preset (phantom, synthetic, invivo) or a .pbtxt path", false, true,
            ""},
           {"format", "output layout: c3vd, simcol3d or video", false, true, ""},
           {"frames", "number of frames", false, false, "8"},
           {"seed", "scene and trajectory seed", false, false, "0"},
           {"out", "output directory (created)", false, true, ""},
           {"size", "image size WxH in pixels", false, false, "320x256"},
           {"preview", "also write DIR/preview.png, a contact sheet of RGB and depth", true, false,
            ""}},
          &RunSimulate};
}

}  // namespace colon3r::cli
