// An inspection report of the hierarchical quasi-rigid reliability of one window (METHOD.md §5,
// Eqs. 8-11): every per-pixel term as a grid of the S(S-1) directed pairs, the pair terms as
// S x S matrices, the frames with their C_img status, the sequence gate, a JSON summary and an
// HTML page that shows them all.
//
//   ASSIGN_OR_RETURN(auto teacher, reliability::ComputeTeacherReliability(w.images, geometry));
//   ASSIGN_OR_RETURN(auto rel, reliability::CombineWithStudent(teacher, student_depth));
//   RETURN_IF_ERROR(WriteReliabilityReport(w, rel, "runs/reliability/seq_a_0000", {}));
//
// `colon3r reliability` (tools/colon3r/cmd_reliability.cpp) builds the teacher from a checkpoint
// or from the window's ground truth and calls this. No OpenCV in this header.
#pragma once

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "colon3r/core/status.hpp"
#include "colon3r/data/window_tensors.hpp"
#include "colon3r/reliability/reliability.hpp"

namespace colon3r::report {

struct ReliabilityReportOptions {
  std::string title = "Colon3R reliability";
  std::string data;     // shown in index.html and summary.json (dataset root, format)
  std::string teacher;  // what the teacher is ("ground truth", a checkpoint path)
  std::string student;  // what the student depth is ("teacher depth", a checkpoint path)
  // Width in pixels of one tile of the term grids and of frames.png; the [H,W] maps are scaled
  // by tile_width / W (enlarged with nearest-neighbour sampling, so pixels stay visible).
  int tile_width = 160;
  // Leaves out every picture that shows the frames (frames.png and the pixel-term grids, whose
  // diagonal tiles are the frames): for reports that leave the care team. pairs.png (per-pair
  // numbers only), summary.json and index.html's tables are still written.
  bool redact = false;

  // InvalidArgument "ReliabilityReportOptions.tile_width = <v>: must be in [16, 2048]".
  Status Validate() const;
};

// Pixel geometry of a term grid <term>.png: a title band, a column header (target j), a row
// header (source i) on the left, S x S tiles separated by `gap` pixels, and the colour bar on the
// right. Tile (i, j) covers [TileX(j), TileX(j) + tile_width) x [TileY(i), TileY(i) + tile_height).
struct TermGridLayout {
  int tile_width = 0, tile_height = 0;  // tile_height = round(H * tile_width / W), >= 1
  int gap = 0;
  int left = 0, top = 0;      // top-left corner of tile (0, 0)
  int width = 0, height = 0;  // the whole image
  int TileX(int64_t j) const { return left + static_cast<int>(j) * (tile_width + gap); }
  int TileY(int64_t i) const { return top + static_cast<int>(i) * (tile_height + gap); }
};

// The layout of the grids of a window of `frames` frames of `height` x `width` pixels.
TermGridLayout ComputeTermGridLayout(int64_t frames, int64_t height, int64_t width,
                                     const ReliabilityReportOptions& options = {});

// The window's ground truth as the teacher of ComputeTeacherReliability (the oracle of
// `colon3r reliability` without --teacher): extrinsics = window.extrinsics (relative to frame 0),
// intrinsics = window.intrinsics, no confidence (eta_conf = 1), and depth = window.depth with its
// unlabelled pixels (valid = 0, or a depth not finite and > 0: the far lumen beyond the
// renderer's or scanner's range) set to the largest valid depth of their frame — a lower bound of
// their true depth — so that C_geo judges the geometry rather than the labelling.
struct GroundTruthTeacher {
  reliability::WindowGeometry geometry;
  int64_t filled_pixels = 0;  // unlabelled pixels that received their frame's largest depth
};
// FailedPrecondition when the window has no depth, poses or pinhole K, or a frame has no valid
// depth at all (naming the frame).
Result<GroundTruthTeacher> GroundTruthAsTeacher(const data::WindowTensors& window);

// The mean over pairs and pixels of each term of Reliability::NamedTerms(), in that order
// (m, eta_conf, eta_dep, eta_cyc, eta_vis, eta_app, w_pix, w); the mean of "w" is S_k.
std::vector<std::pair<std::string, double>> TermMeans(const reliability::Reliability& rel);

// Writes into `dir` (created when missing), every file atomically (temporary file + rename):
//   <term>.png    for each term of rel.NamedTerms(): the S x S grid of TermGridLayout; tile (i, j)
//                 (i != j) is the term of pair i -> j over the pixels u of view i, VIRIDIS on
//                 [0, 1] (values clamped) with pixels of m = 0 black (every term but m is 0 there
//                 by definition), labelled with the tile's mean; the diagonal tile (i, i) is the
//                 RGB of frame i; the colour bar on the right is labelled 0, 0.5, 1.
//   pairs.png     S x S heat maps of coverage, rho_sup, rho_mot, rho_geo, w_pair and h_pair
//                 (row = source i, column = target j, values printed in the cells, diagonal grey).
//   frames.png    the S RGB frames in a row with their frame number, C_img (pass / FAIL, green /
//                 red border), exposed fraction, Laplacian variance and teacher median depth.
//   summary.json  {title, data, teacher, student, sequence, start, frames, height, width, pairs,
//                 w_seq, reason, c_img, c_geo, rho_n, pair_pass_fraction, mean_weight (S_k),
//                 window_median_depth, teacher_valid, teacher_invalid_reason,
//                 term_means {<term>: mean}, term_pair_means {<term>: S x S},
//                 pair_terms {coverage, h_pair, rho_sup, rho_mot, rho_geo, w_pair, translation,
//                 rotation_deg: S x S, null on the diagonal},
//                 frame_terms [{frame, c_img, exposed_fraction, laplacian_variance,
//                 median_depth}]}; NaN and infinity are written as null.
//   index.html    self-contained page (inline CSS, no script) with the summary, the pair and
//                 frame tables and every PNG above (relative paths).
// Tensors may live on any device and have any floating dtype (copied to the CPU).
// Errors: options.Validate(); InvalidArgument naming the tensor when window.images is not
// [S,3,H,W] with the S, H, W of rel.teacher or rel has no weights; IoError naming the path when a
// folder or file cannot be written; Internal for LibTorch / OpenCV errors.
Status WriteReliabilityReport(const data::WindowTensors& window,
                              const reliability::Reliability& rel, const std::string& dir,
                              const ReliabilityReportOptions& options = {});

}  // namespace colon3r::report
