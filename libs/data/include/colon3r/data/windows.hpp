// Evaluation windows: fixed T-frame windows cut from a sequence by a stride, or listed in a
// protocol file (configs/protocols/*.txt, METHOD.md §6), and the format-independent entry points
// that load a dataset (C3VD, SimCol3D, video / image folder) or one window of it into a Sequence.
//
// Protocol file format (plain text, UTF-8, one item per line; '#' starts a comment):
//
//   format: c3vd             # c3vd | simcol3d | video — how each sequence path is read
//   window_frames: 8         # T, frames per window (required, >= 1)
//   cecum_t2_a 0             # a window: "<sequence> <start_frame>" — sequence is a path
//   cecum_t2_a 24            #   relative to the dataset root, start is 0-based
//
// Header lines ("key: value") may appear anywhere before the first window; unknown keys,
// malformed lines and a window line with other than 2 fields fail naming the file and line.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "colon3r/core/status.hpp"
#include "colon3r/data/sequence.hpp"

namespace colon3r::data {

// Frames [start, start + count) of a sequence; count < 0 means "to the end".
struct FrameRange {
  int64_t start = 0;
  int64_t count = -1;
};

enum class DatasetFormat { kC3vd, kSimcol3d, kVideo };

// "c3vd", "simcol3d", "video" (InvalidArgument naming the value otherwise).
Result<DatasetFormat> ParseDatasetFormat(std::string_view name);
const char* DatasetFormatName(DatasetFormat format);

// One evaluation window: `frames` consecutive frames of `sequence` starting at `start`.
struct WindowSpec {
  std::string sequence;  // path relative to the dataset root (protocol) or the sequence's name
  int64_t start = 0;
  int64_t frames = 8;

  bool operator==(const WindowSpec& o) const {
    return sequence == o.sequence && start == o.start && frames == o.frames;
  }
};

// Windows [k*stride, k*stride + window_frames) for every k whose window fits in `num_frames`
// (a partial last window is dropped). stride = window_frames gives non-overlapping windows.
// InvalidArgument when window_frames < 1 or stride < 1.
Result<std::vector<WindowSpec>> StrideWindows(const std::string& sequence, int64_t num_frames,
                                              int64_t window_frames, int64_t stride);

struct Protocol {
  std::string source;  // file it was read from (for messages)
  DatasetFormat format = DatasetFormat::kC3vd;
  int64_t window_frames = 8;
  std::vector<WindowSpec> windows;  // in file order; every entry has frames = window_frames

  // Distinct sequences in first-appearance order.
  std::vector<std::string> Sequences() const;
};

// Parses the text of a protocol file; `source` names it in errors ("<source> line 7: ...").
// DataLoss for malformed content; the format and window_frames headers are required.
Result<Protocol> ParseProtocol(const std::string& text, const std::string& source);
Result<Protocol> ReadProtocol(const std::string& path);

// Frames [start, start + frames) of an in-memory sequence, every per-frame vector sliced
// consistently (the mesh and camera are shared). OutOfRange when the window does not fit.
Result<Sequence> SliceSequence(const Sequence& seq, int64_t start, int64_t frames);

// Format-independent reading: `path` is a C3VD sequence folder, a SimCol3D Frames_<X> folder
// (or a scene folder with exactly one trajectory), or a video file / folder (see video.hpp).
// Default readers options except `range`.
Result<Sequence> ReadDataset(DatasetFormat format, const std::string& path,
                             const FrameRange& range = {});
// Number of frames without decoding images (video: decodes headers / grabs frames).
Result<int64_t> CountDatasetFrames(DatasetFormat format, const std::string& path);

// The formats whose reader accepts `path` as one sequence of at least one frame, in enum order;
// a video file or a folder holding one is a video sequence only.
std::vector<DatasetFormat> SequenceLayouts(const std::string& path);
// OK when `path` is a `format` sequence and no other layout's: a C3VD or SimCol3D folder is not
// read as an image-folder video (its colour, depth and normal images would become "frames"), and
// a folder that both labeled readers accept is mixed. InvalidArgument naming the path, the
// layout(s) found and the --format to use; NotFound when no reader accepts it.
Status CheckSequenceLayout(DatasetFormat format, const std::string& path);
// Writes `seq` in `format` with the writers' default options (video: `path` is a folder that
// receives video.avi + gt/).
Status WriteDataset(DatasetFormat format, const Sequence& seq, const std::string& path);

// Loads one window of a protocol: the sequence at `root`/`window.sequence` (for C3VD, the
// v1 <-> v2 renamed folder is tried when that does not exist), frames of the window only.
// OutOfRange when the window extends past the sequence.
Result<Sequence> LoadWindow(DatasetFormat format, const std::string& root,
                            const WindowSpec& window);

}  // namespace colon3r::data
