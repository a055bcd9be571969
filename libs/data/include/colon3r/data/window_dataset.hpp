// Sets of fixed windows read from a dataset on disk (C3VD, SimCol3D, video / image folders, and
// the simulator's output in any of those layouts), prepared once to the model's input size and
// kept in memory as WindowTensors. Training, adaptation and evaluation all draw from it.
//
//   DatasetSpec spec{.format = DatasetFormat::kVideo, .root = "runs/demo/data/invivo"};
//   ASSIGN_OR_RETURN(WindowDataset set, WindowDataset::Load(spec, {.image_size = 112}));
//   for (int64_t i = 0; i < set.size(); ++i) Use(set.window(i));
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "colon3r/core/status.hpp"
#include "colon3r/data/window_tensors.hpp"
#include "colon3r/data/windows.hpp"

namespace colon3r::data {

struct DatasetSpec {
  DatasetFormat format = DatasetFormat::kVideo;
  // A sequence (C3VD sequence folder, SimCol3D Frames_<X> folder, video file or folder) or a
  // folder whose sub-folders (sorted by name, recursively down to 2 levels) are sequences.
  std::string root;
  // Optional protocol file (configs/protocols/*.txt): its windows, with sequences relative to
  // root, replace the stride windows; its format must equal `format`.
  std::string protocol;
  int64_t window_frames = 8;  // T
  int64_t stride = 0;         // between window starts; 0 = window_frames (non-overlapping)
  // Use only the first N windows (after sorting by sequence then start); 0 = all.
  int64_t max_windows = 0;
};

// The sequence paths under `root` for `format`: root itself when it reads as one sequence, else
// every sub-folder that does (depth-first, sorted). NotFound naming root when there is none.
Result<std::vector<std::string>> DiscoverSequences(DatasetFormat format, const std::string& root);
// The one format of the sequences under `root` (itself or two levels of sub-folders): the
// labeled layouts first, video when neither is found. InvalidArgument for a root holding
// sequences of both labeled layouts, NotFound for none.
Result<DatasetFormat> DetectDatasetFormat(const std::string& root);
// `name` parsed, or detected under `root` when it is empty or "auto".
Result<DatasetFormat> ResolveDatasetFormat(std::string_view name, const std::string& root);

struct WindowRef {
  std::string path;  // sequence path on disk
  WindowSpec spec;   // spec.sequence = sequence name used in reports (relative to root)
};

// The windows `spec` describes, in order (protocol order, or sequences then starts).
Result<std::vector<WindowRef>> ListWindows(const DatasetSpec& spec);

class WindowDataset {
 public:
  // Lists, reads and prepares every window (a progress line per sequence at info level).
  // Errors name the sequence path and window.
  static Result<WindowDataset> Load(const DatasetSpec& spec, const PrepareOptions& prepare);

  int64_t size() const { return static_cast<int64_t>(windows_.size()); }
  bool empty() const { return windows_.empty(); }
  const WindowTensors& window(int64_t i) const { return windows_.at(static_cast<size_t>(i)); }
  const WindowRef& ref(int64_t i) const { return refs_.at(static_cast<size_t>(i)); }
  const DatasetSpec& spec() const { return spec_; }
  // True when every window has ground-truth depth and poses.
  bool has_ground_truth() const;

  // Forgets every label (depth, validity, poses, world points; the images and the camera stay):
  // the adaptation target is unlabeled even when the files on disk carry ground truth.
  void DropGroundTruth();

  // Appends the windows of another dataset (e.g. phantom + synthetic source sets).
  void Append(const WindowDataset& other);

 private:
  DatasetSpec spec_;
  std::vector<WindowRef> refs_;
  std::vector<WindowTensors> windows_;
};

}  // namespace colon3r::data
