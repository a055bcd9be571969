#include "colon3r/data/window_dataset.hpp"

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <map>

#include "colon3r/core/logging.hpp"
#include "colon3r/data/video.hpp"

namespace colon3r::data {
namespace fs = std::filesystem;

namespace {

bool IsSequence(DatasetFormat format, const fs::path& path) {
  auto count = CountDatasetFrames(format, path.string());
  return count.ok() && *count > 0;
}

void Discover(DatasetFormat format, const fs::path& dir, int levels,
              std::vector<std::string>& out) {
  if (IsSequence(format, dir)) {
    out.push_back(dir.string());
    return;
  }
  if (levels == 0) return;
  std::error_code ec;
  std::vector<fs::path> children;
  for (const auto& entry : fs::directory_iterator(dir, ec)) {
    if (entry.is_directory(ec) && entry.path().filename() != kVideoGroundTruthDir) {
      children.push_back(entry.path());
    }
  }
  std::sort(children.begin(), children.end());
  for (const fs::path& child : children) Discover(format, child, levels - 1, out);
}

std::string RelativeName(const fs::path& root, const fs::path& path) {
  std::error_code ec;
  const fs::path rel = fs::relative(path, root, ec);
  if (ec || rel.empty() || rel == ".") return path.filename().string();
  return rel.generic_string();
}

}  // namespace

Result<std::vector<std::string>> DiscoverSequences(DatasetFormat format, const std::string& root) {
  std::error_code ec;
  if (!fs::exists(root, ec)) return NotFoundError("dataset root '" + root + "' does not exist");
  std::vector<std::string> out;
  Discover(format, fs::path(root), 2, out);
  if (out.empty()) {
    return NotFoundError("dataset root '" + root + "' holds no " + DatasetFormatName(format) +
                         " sequence (itself or sub-folders)");
  }
  for (const std::string& path : out) {
    Status layout = CheckSequenceLayout(format, path);
    if (!layout.ok()) return layout.WithContext("dataset root '" + root + "'");
  }
  return out;
}

Result<DatasetFormat> ResolveDatasetFormat(std::string_view name, const std::string& root) {
  if (name.empty() || name == "auto") return DetectDatasetFormat(root);
  return ParseDatasetFormat(name);
}

Result<DatasetFormat> DetectDatasetFormat(const std::string& root) {
  std::error_code ec;
  if (!fs::exists(root, ec)) return NotFoundError("dataset root '" + root + "' does not exist");
  // Candidate sequence folders of every reader, each classified by its own layout.
  std::vector<std::string> candidates;
  for (DatasetFormat f : {DatasetFormat::kC3vd, DatasetFormat::kSimcol3d, DatasetFormat::kVideo}) {
    Discover(f, fs::path(root), 2, candidates);
  }
  std::map<DatasetFormat, std::string> kinds;  // layout -> first sequence of it
  for (const std::string& path : candidates) {
    const std::vector<DatasetFormat> layouts = SequenceLayouts(path);
    if (layouts.empty()) continue;
    // The labeled layouts before the image folder, which every labeled folder also is.
    const DatasetFormat kind = layouts.front();
    if (kind == DatasetFormat::kC3vd && layouts.size() > 1 &&
        layouts[1] == DatasetFormat::kSimcol3d) {
      return CheckSequenceLayout(kind, path).WithContext("dataset root '" + root + "'");
    }
    kinds.try_emplace(kind, path);
  }
  if (kinds.empty()) {
    return NotFoundError("dataset root '" + root +
                         "' holds no C3VD, SimCol3D or video sequence (itself or two levels of "
                         "sub-folders)");
  }
  if (kinds.size() > 1) {
    std::string found;
    for (const auto& [kind, path] : kinds) {
      found += std::string(found.empty() ? "" : ", ") + DatasetFormatName(kind) + " ('" + path +
               "')";
    }
    return InvalidArgumentError("dataset root '" + root + "' holds sequences of several layouts: " +
                                found + "; give each its own root");
  }
  return kinds.begin()->first;
}

Result<std::vector<WindowRef>> ListWindows(const DatasetSpec& spec) {
  std::vector<WindowRef> refs;
  if (!spec.protocol.empty()) {
    ASSIGN_OR_RETURN(const Protocol protocol, ReadProtocol(spec.protocol));
    if (protocol.format != spec.format) {
      return InvalidArgumentError("protocol '" + spec.protocol + "' is for format " +
                                  DatasetFormatName(protocol.format) + ", the data is " +
                                  DatasetFormatName(spec.format));
    }
    for (const WindowSpec& w : protocol.windows) {
      refs.push_back({(fs::path(spec.root) / w.sequence).string(), w});
    }
  } else {
    if (spec.window_frames < 1) {
      return InvalidArgumentError(
          "DatasetSpec.window_frames = " + std::to_string(spec.window_frames) + ": must be >= 1");
    }
    const int64_t stride = spec.stride > 0 ? spec.stride : spec.window_frames;
    ASSIGN_OR_RETURN(const std::vector<std::string> sequences,
                     DiscoverSequences(spec.format, spec.root));
    for (const std::string& path : sequences) {
      ASSIGN_OR_RETURN(const int64_t frames, CountDatasetFrames(spec.format, path));
      const std::string name = RelativeName(spec.root, path);
      ASSIGN_OR_RETURN(const std::vector<WindowSpec> windows,
                       StrideWindows(name, frames, spec.window_frames, stride));
      for (const WindowSpec& w : windows) refs.push_back({path, w});
    }
  }
  if (spec.max_windows > 0 && static_cast<int64_t>(refs.size()) > spec.max_windows) {
    refs.resize(static_cast<size_t>(spec.max_windows));
  }
  if (refs.empty()) {
    return NotFoundError("dataset '" + spec.root + "' has no window of " +
                         std::to_string(spec.window_frames) + " frames");
  }
  return refs;
}

Result<WindowDataset> WindowDataset::Load(const DatasetSpec& spec, const PrepareOptions& prepare) {
  auto log = GetLogger("data");
  ASSIGN_OR_RETURN(std::vector<WindowRef> refs, ListWindows(spec));
  WindowDataset set;
  set.spec_ = spec;
  // Read each sequence once (only the frames its windows cover), then slice the windows.
  std::map<std::string, std::pair<int64_t, int64_t>> spans;  // path -> [first, end)
  for (const WindowRef& r : refs) {
    auto [it, inserted] = spans.try_emplace(r.path, r.spec.start, r.spec.start + r.spec.frames);
    if (!inserted) {
      it->second.first = std::min(it->second.first, r.spec.start);
      it->second.second = std::max(it->second.second, r.spec.start + r.spec.frames);
    }
  }
  const auto t0 = std::chrono::steady_clock::now();
  std::map<std::string, Sequence> sequences;
  for (const auto& [path, span] : spans) {
    auto seq = ReadDataset(spec.format, path, {span.first, span.second - span.first});
    if (!seq.ok()) return seq.status().WithContext("reading sequence '" + path + "'");
    sequences.emplace(path, std::move(*seq));
  }
  for (const WindowRef& r : refs) {
    const Sequence& seq = sequences.at(r.path);
    const int64_t offset = r.spec.start - spans.at(r.path).first;
    auto window = SliceSequence(seq, offset, r.spec.frames);
    if (!window.ok()) {
      return window.status().WithContext("sequence '" + r.path + "' window at frame " +
                                         std::to_string(r.spec.start));
    }
    window->name = r.spec.sequence;
    auto tensors = PrepareWindow(*window, prepare, r.spec.start);
    if (!tensors.ok()) {
      return tensors.status().WithContext("sequence '" + r.path + "' window at frame " +
                                          std::to_string(r.spec.start));
    }
    set.windows_.push_back(std::move(*tensors));
    set.refs_.push_back(r);
  }
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  log->info("dataset root={} format={} sequences={} windows={} size={}x{} load_s={:.2f}", spec.root,
            DatasetFormatName(spec.format), sequences.size(), set.size(),
            set.windows_.front().width(), set.windows_.front().height(), seconds);
  return set;
}

bool WindowDataset::has_ground_truth() const {
  return !windows_.empty() && std::all_of(windows_.begin(), windows_.end(), [](const auto& w) {
    return w.has_depth() && w.has_poses();
  });
}

void WindowDataset::DropGroundTruth() {
  for (WindowTensors& w : windows_) {
    w.depth = at::Tensor();
    w.valid = at::Tensor();
    w.extrinsics = at::Tensor();
    w.world_points = at::Tensor();
  }
}

void WindowDataset::Append(const WindowDataset& other) {
  refs_.insert(refs_.end(), other.refs_.begin(), other.refs_.end());
  windows_.insert(windows_.end(), other.windows_.begin(), other.windows_.end());
}

}  // namespace colon3r::data
