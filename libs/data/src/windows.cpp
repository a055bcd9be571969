#include "colon3r/data/windows.hpp"

#include <algorithm>
#include <cctype>

#include <filesystem>
#include <set>

#include "colon3r/core/file_util.hpp"
#include "colon3r/data/c3vd.hpp"
#include "colon3r/data/simcol3d.hpp"
#include "colon3r/data/video.hpp"
#include "io_util.hpp"

namespace colon3r::data {
namespace {

namespace fs = std::filesystem;

template <typename T>
std::vector<T> Slice(const std::vector<T>& v, int64_t start, int64_t n) {
  if (v.empty()) return {};
  return std::vector<T>(v.begin() + start, v.begin() + start + n);
}

}  // namespace

Result<DatasetFormat> ParseDatasetFormat(std::string_view name) {
  if (name == "c3vd") return DatasetFormat::kC3vd;
  if (name == "simcol3d") return DatasetFormat::kSimcol3d;
  if (name == "video") return DatasetFormat::kVideo;
  return InvalidArgumentError("dataset format '" + std::string(name) +
                              "', expected c3vd, simcol3d or video");
}

const char* DatasetFormatName(DatasetFormat format) {
  switch (format) {
    case DatasetFormat::kC3vd:
      return "c3vd";
    case DatasetFormat::kSimcol3d:
      return "simcol3d";
    case DatasetFormat::kVideo:
      return "video";
  }
  return "?";
}

Result<std::vector<WindowSpec>> StrideWindows(const std::string& sequence, int64_t num_frames,
                                              int64_t window_frames, int64_t stride) {
  if (window_frames < 1) {
    return InvalidArgumentError("window_frames = " + std::to_string(window_frames) +
                                ", expected >= 1");
  }
  if (stride < 1)
    return InvalidArgumentError("stride = " + std::to_string(stride) + ", expected >= 1");
  std::vector<WindowSpec> windows;
  for (int64_t start = 0; start + window_frames <= num_frames; start += stride) {
    windows.push_back({sequence, start, window_frames});
  }
  return windows;
}

std::vector<std::string> Protocol::Sequences() const {
  std::vector<std::string> out;
  std::set<std::string> seen;
  for (const auto& w : windows) {
    if (seen.insert(w.sequence).second) out.push_back(w.sequence);
  }
  return out;
}

Result<Protocol> ParseProtocol(const std::string& text, const std::string& source) {
  Protocol protocol;
  protocol.source = source;
  bool have_format = false, have_frames = false;
  struct Pending {
    std::string sequence;
    int64_t start;
    size_t line;
  };
  std::vector<Pending> pending;
  const auto lines = internal::SplitLines(text);
  for (size_t i = 0; i < lines.size(); ++i) {
    const std::string where = source + " line " + std::to_string(i + 1);
    std::string_view line = lines[i];
    line = internal::Trim(line.substr(0, line.find('#')));
    if (line.empty()) continue;
    const size_t colon = line.find(':');
    if (colon != std::string_view::npos) {
      if (!pending.empty()) {
        return DataLossError(where + ": header '" + std::string(line) +
                             "' after the first window; headers come first");
      }
      const std::string key(internal::Trim(line.substr(0, colon)));
      const std::string_view value = internal::Trim(line.substr(colon + 1));
      if (key == "format") {
        auto format = ParseDatasetFormat(value);
        if (!format.ok()) return DataLossError(where + ": " + format.status().message());
        protocol.format = *format;
        have_format = true;
      } else if (key == "window_frames") {
        ASSIGN_OR_RETURN(protocol.window_frames,
                         internal::ParseInt(value, where + " window_frames"));
        if (protocol.window_frames < 1) {
          return DataLossError(where + ": window_frames = " + std::string(value) +
                               ", expected >= 1");
        }
        have_frames = true;
      } else {
        return DataLossError(where + ": unknown key '" + key +
                             "', expected 'format' or 'window_frames'");
      }
      continue;
    }
    const auto fields = internal::SplitFields(line, " \t");
    if (fields.size() != 2) {
      return DataLossError(where + ": expected '<sequence> <start_frame>', got " +
                           std::to_string(fields.size()) + " fields");
    }
    ASSIGN_OR_RETURN(const int64_t start, internal::ParseInt(fields[1], where + " start_frame"));
    if (start < 0) {
      return DataLossError(where + ": start_frame = " + std::to_string(start) + ", expected >= 0");
    }
    pending.push_back({std::string(fields[0]), start, i + 1});
  }
  if (!have_format) return DataLossError(source + ": missing header 'format: c3vd|simcol3d|video'");
  if (!have_frames) return DataLossError(source + ": missing header 'window_frames: N'");
  for (const auto& p : pending) {
    protocol.windows.push_back({p.sequence, p.start, protocol.window_frames});
  }
  return protocol;
}

Result<Protocol> ReadProtocol(const std::string& path) {
  ASSIGN_OR_RETURN(const std::string text, ReadFileToString(path));
  return ParseProtocol(text, path);
}

Result<Sequence> SliceSequence(const Sequence& seq, int64_t start, int64_t frames) {
  const int64_t n = static_cast<int64_t>(seq.size());
  if (start < 0 || frames < 0 || start + frames > n) {
    return OutOfRangeError("sequence '" + seq.name + "': window [" + std::to_string(start) + ", " +
                           std::to_string(start + frames) + ") outside its " + std::to_string(n) +
                           " frames");
  }
  RETURN_IF_ERROR(internal::ValidateSequence(seq));
  Sequence out;
  out.name = seq.name;
  out.camera = seq.camera;
  out.mesh = seq.mesh;
  out.rgb = Slice(seq.rgb, start, frames);
  out.timestamps_s = Slice(seq.timestamps_s, start, frames);
  out.depth_cm = Slice(seq.depth_cm, start, frames);
  out.world_to_camera = Slice(seq.world_to_camera, start, frames);
  out.normals = Slice(seq.normals, start, frames);
  out.valid = Slice(seq.valid, start, frames);
  out.specular = Slice(seq.specular, start, frames);
  return out;
}

Result<Sequence> ReadDataset(DatasetFormat format, const std::string& path,
                             const FrameRange& range) {
  RETURN_IF_ERROR(CheckSequenceLayout(format, path));
  switch (format) {
    case DatasetFormat::kC3vd: {
      C3vdReadOptions options;
      options.range = range;
      return ReadC3vd(path, options);
    }
    case DatasetFormat::kSimcol3d: {
      Simcol3dReadOptions options;
      options.range = range;
      return ReadSimcol3d(path, options);
    }
    case DatasetFormat::kVideo: {
      VideoReadOptions options;
      options.range = range;
      return ReadVideo(path, options);
    }
  }
  return InternalError("unknown dataset format");
}

Result<int64_t> CountDatasetFrames(DatasetFormat format, const std::string& path) {
  switch (format) {
    case DatasetFormat::kC3vd:
      return CountC3vdFrames(path);
    case DatasetFormat::kSimcol3d:
      return CountSimcol3dFrames(path);
    case DatasetFormat::kVideo:
      return CountVideoFrames(path);
  }
  return InternalError("unknown dataset format");
}

namespace {

// A video file, or a folder holding one: a video sequence (its gt/ folder, which the C3VD reader
// would accept as a nested depth-only sequence, is its ground truth).
bool HasVideoFile(const std::string& path) {
  auto is_video = [](const fs::path& p) {
    std::string e = p.extension().string();
    std::transform(e.begin(), e.end(), e.begin(), [](unsigned char c) { return std::tolower(c); });
    return e == ".avi" || e == ".mp4" || e == ".mkv" || e == ".mov" || e == ".m4v";
  };
  std::error_code ec;
  if (fs::is_regular_file(path, ec)) return is_video(path);
  if (!fs::is_directory(path, ec)) return false;
  for (const auto& entry : fs::directory_iterator(path, ec)) {
    if (entry.is_regular_file(ec) && is_video(entry.path())) return true;
  }
  return false;
}

}  // namespace

std::vector<DatasetFormat> SequenceLayouts(const std::string& path) {
  if (HasVideoFile(path)) return {DatasetFormat::kVideo};
  std::vector<DatasetFormat> out;
  for (DatasetFormat f : {DatasetFormat::kC3vd, DatasetFormat::kSimcol3d, DatasetFormat::kVideo}) {
    auto count = CountDatasetFrames(f, path);
    if (count.ok() && *count > 0) out.push_back(f);
  }
  return out;
}

Status CheckSequenceLayout(DatasetFormat format, const std::string& path) {
  const std::vector<DatasetFormat> found = SequenceLayouts(path);
  auto has = [&found](DatasetFormat f) {
    return std::find(found.begin(), found.end(), f) != found.end();
  };
  const bool c3vd = has(DatasetFormat::kC3vd), simcol = has(DatasetFormat::kSimcol3d);
  if (c3vd && simcol) {
    return InvalidArgumentError("'" + path +
                                "' is a mixed folder: it holds both a C3VD sequence "
                                "(<n>_color.png, <n>_depth.tiff, pose.txt) and a SimCol3D one "
                                "(FrameBuffer_<n>.png, Depth_<n>.png); separate them");
  }
  if (format == DatasetFormat::kVideo && (c3vd || simcol)) {
    const char* name = c3vd ? "c3vd" : "simcol3d";
    return InvalidArgumentError("'" + path + "' is a " + std::string(name) +
                                " sequence, not a video: reading it as one would take its "
                                "colour, depth and normal images for frames; use --format " +
                                name + " (or leave --format out)");
  }
  if (!has(format)) {
    if (found.empty()) {
      return NotFoundError("'" + path + "' is no " + std::string(DatasetFormatName(format)) +
                           " sequence (no reader accepts it)");
    }
    std::string names;
    for (DatasetFormat f : found) names += std::string(names.empty() ? "" : ", ") + DatasetFormatName(f);
    return InvalidArgumentError("'" + path + "' is no " + std::string(DatasetFormatName(format)) +
                                " sequence; found the layout of: " + names);
  }
  return OkStatus();
}

Status WriteDataset(DatasetFormat format, const Sequence& seq, const std::string& path) {
  switch (format) {
    case DatasetFormat::kC3vd:
      return WriteC3vd(seq, path);
    case DatasetFormat::kSimcol3d:
      return WriteSimcol3d(seq, path);
    case DatasetFormat::kVideo:
      return WriteVideo(seq, path);
  }
  return InternalError("unknown dataset format");
}

Result<Sequence> LoadWindow(DatasetFormat format, const std::string& root,
                            const WindowSpec& window) {
  fs::path path = fs::path(root) / window.sequence;
  std::error_code ec;
  if (format == DatasetFormat::kC3vd && !fs::exists(path, ec)) {
    const std::string base = fs::path(window.sequence).filename().string();
    auto renamed = C3vdV2NameOf(base);
    if (!renamed) renamed = C3vdV1NameOf(base);
    if (renamed) {
      const fs::path alt = fs::path(root) / fs::path(window.sequence).parent_path() / *renamed;
      if (fs::exists(alt, ec)) path = alt;
    }
  }
  ASSIGN_OR_RETURN(Sequence seq,
                   ReadDataset(format, path.string(), FrameRange{window.start, window.frames}));
  if (static_cast<int64_t>(seq.size()) != window.frames) {
    return OutOfRangeError(path.string() + ": window [" + std::to_string(window.start) + ", " +
                           std::to_string(window.start + window.frames) + ") has only " +
                           std::to_string(seq.size()) + " frames in the sequence");
  }
  return seq;
}

}  // namespace colon3r::data
