// Hierarchical quasi-rigid reliability of METHOD.md §5 (Eqs. 8-11):
//
//   w = w_seq * w_pair * w_pix,  all in [0,1], computed from predictions only, no gradient.
//
// for every directed pair (i, j), i != j, of a target window (P = S(S-1) pairs in the order of
// geometry::AllDirectedPairs: (0,1), (0,2), ..., (1,0), (1,2), ...) and every pixel u of view i.
// The work is split in two steps because everything but w_seq depends on the teacher only:
//
//   ASSIGN_OR_RETURN(auto teacher, ComputeTeacherReliability(images, teacher_geometry, options));
//   ASSIGN_OR_RETURN(auto reliability, CombineWithStudent(teacher, student_depth, options));
//   loss weights: reliability.weights [P,H,W]; gate statistic S_k: reliability.mean_weight.
//
// Conventions are those of colon3r::geometry: camera-axis depth, OpenCV axes, world-to-camera
// extrinsics, pixel centres at integer coordinates. Tensors may be float32 or float64 on any
// device; every output tensor has the dtype and device of the teacher depth and is detached
// (computed under c10::NoGradGuard), even when inputs require grad. The functions have no state;
// they may run concurrently on different threads (grad mode is thread-local).
//
// Concrete choices where METHOD.md leaves room: a "valid transfer" (coverage, rho_geo) is a pixel
// with m = 1; the forward-backward error of rho_geo is the cycle error e of eta_cyc; medians are
// LibTorch's nanmedian (the lower middle value for an even count).
//
// Two implementations of the per-pair pixel terms give the same result to rounding: for pinhole
// cameras in float32 / float64, one pass per (pair, pixel) (a CUDA kernel, or a CPU loop over
// at::parallel_for's threads) that writes each output once; for every other camera model (and
// with SetFusedPairPixels(false)), tensor operators vectorised over the P pairs, whose peak
// memory is a few [P,H,W,3] tensors of the working dtype.
#pragma once

#include <ATen/ATen.h>

#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "colon3r/core/status.hpp"
#include "colon3r/geometry/camera_models.hpp"
#include "colon3r/geometry/cross_view.hpp"
#include "colon3r/reliability/options.hpp"

namespace colon3r::reliability {

// The teacher's predictions for one window of S frames of H x W pixels.
struct WindowGeometry {
  at::Tensor depth;       // [S,H,W] camera-axis depth D^tea
  at::Tensor depth_conf;  // [S,H,W] depth confidence C^D (> 0); undefined -> eta_conf = 1
  at::Tensor extrinsics;  // [S,3,4] world-to-camera T^tea
  // The camera model of the window (METHOD.md §7); when null, a pinhole model is built from
  // `intrinsics` (the predicted field of view, the default of METHOD.md §1).
  std::shared_ptr<const geometry::CameraModel> camera;
  at::Tensor intrinsics;  // [S,3,3] pinhole K per frame, used only when `camera` is null
};

// Named per-pixel maps [P,H,W] in [0,1], for inspection (one PNG per term and pair).
using NamedTensors = std::vector<std::pair<std::string, at::Tensor>>;

// Everything of §5 that depends on the teacher only.
struct TeacherReliability {
  int64_t frames = 0, height = 0, width = 0;
  geometry::PairIndex pairs;  // src i / dst j, [P] int64 each

  // ---- Transfer (Eq. 7), [P,H,W,2] / [P,H,W]; unspecified where mask = 0 ----
  at::Tensor pixels;             // u' = Pi_j(T_j T_i^-1 D_i(u) K_i^-1 [u;1])
  at::Tensor transferred_depth;  // d~ = z(X_j)
  at::Tensor target_depth;       // D^tea_j(u'), bilinear

  // ---- Pixel terms (Eq. 11), [P,H,W] in [0,1]; every term is 0 where mask = 0 ----
  // m: u' in view (border_px), D^tea_i(u) and D^tea_j(u') finite and > 0, not occluded
  // (d~ <= occlusion_ratio * D^tea_j(u')), neither u in i nor round(u') in j specular.
  at::Tensor mask;      // bool
  at::Tensor eta_conf;  // C^D_i(u) / (C^D_i(u) + med(C^D_i)); 1 without confidences
  at::Tensor eta_dep;   // exp(-|d~ - D^tea_j(u')| / (eta_dep_rel d~))
  at::Tensor eta_cyc;   // exp(-e^2 / (2 sigma^2)), e = |u - Pi_i(T_i T_j^-1 D^tea_j(u') K_j^-1 u')|
  // max(0, cos) of the angle between the normal of the teacher surface at u (cross product of
  // finite differences of the unprojected depth of i, oriented towards camera i) and the ray from
  // the surface point to camera j's centre.
  at::Tensor eta_vis;
  at::Tensor eta_app;      // exp(-|g_i(u) - g_j(u')| / eta_app_scale), g = luminance, bilinear in j
  at::Tensor w_pix;        // m * (eta_conf eta_dep eta_cyc eta_vis eta_app)^(1/5)
  at::Tensor cycle_error;  // e in pixels, [P,H,W]; +inf where mask = 0 or the back-projection fails

  // ---- Pair terms (Eq. 10), [P] ----
  at::Tensor coverage;      // fraction of the H*W pixels of i with mask = 1
  at::Tensor h_pair;        // bool: coverage >= min_pair_coverage and a finite relative pose
  at::Tensor rho_sup;       // min(1, coverage / full_coverage)
  at::Tensor translation;   // t = |t_rel| of T_j T_i^-1 (depth unit)
  at::Tensor rotation_deg;  // theta of T_j T_i^-1 in degrees
  at::Tensor rho_mot;       // exp(-(t / med D^tea_i) / motion_translation_scale) *
                            // exp(-theta / motion_rotation_deg)
  at::Tensor rho_geo;       // fraction of mask = 1 pixels with relative depth error < geo_depth_rel
                            // and cycle error < geo_fb_px; 0 without such pixels
  at::Tensor w_pair;        // h_pair [beta + (1 - beta) (rho_sup rho_mot rho_geo)^(1/3)]

  // ---- Frame terms, [S] ----
  at::Tensor median_depth;        // median of D^tea_i over its finite positive pixels (NaN: none)
  at::Tensor exposed_fraction;    // fraction of pixels with luminance in the C_img range
  at::Tensor laplacian_variance;  // variance of the 3x3 Laplacian of the grey image
  at::Tensor c_img;               // bool: exposed_fraction >= min fraction and variance > min

  // ---- Window ----
  double window_median_depth = 0;      // med(D^tea) over all finite positive pixels of the window
  bool teacher_valid = false;          // depth (and confidence) finite and > 0, extrinsics finite
  std::string teacher_invalid_reason;  // why teacher_valid is false ("" otherwise)

  // ("m", "eta_conf", "eta_dep", "eta_cyc", "eta_vis", "eta_app", "w_pix"), each [P,H,W] in the
  // depth's floating dtype (m as 0/1).
  NamedTensors NamedTerms() const;
};

// The complete weights of one window.
struct Reliability {
  TeacherReliability teacher;

  bool c_img = false;  // every frame passes C_img
  bool c_geo = false;  // teacher and student finite and > 0, >= min_geo_pair_fraction pass h_pair
  double pair_pass_fraction = 0;  // fraction of the P pairs with h_pair = 1
  double rho_n = 0;               // med(D^stu) / med(D^tea) over the window (NaN when undefined)
  bool w_seq = false;             // c_img && c_geo && rho_min <= rho_n <= rho_max (Eq. 9)
  // Human-readable reasons when w_seq = 0, joined by "; " ("blank or blurred frame 3 (...)",
  // "scale ratio 2.7 outside [0.5, 2]", ...); empty when w_seq = 1.
  std::string reason;

  at::Tensor weights;  // [P,H,W] w = w_seq * w_pair[:,None,None] * w_pix (Eq. 8)
  // S_k of the EMA gate (METHOD.md §3): sum of w over pairs x pixels / (pairs x pixels).
  double mean_weight = 0;

  // The teacher's terms plus ("w", weights).
  NamedTensors NamedTerms() const;
};

// The one-pass pixel terms (see the top of this file): on by default, or as
// COLON3R_FUSED_RELIABILITY (on/off/1/0) says; process-wide, thread-safe (A/B benchmarks, tests).
void SetFusedPairPixels(bool enabled);
bool FusedPairPixelsEnabled();

// Teacher-only part of §5 for one window.
//   images  [S,3,H,W] RGB in [0,1] (floating point)
//   teacher depth [S,H,W], depth_conf [S,H,W] or undefined, extrinsics [S,3,4], and a camera of
//           W x H pixels (or intrinsics [S,3,3]); S >= 2, H, W >= 3.
// Errors: InvalidArgument naming the tensor (or options field) and the expected shape / value.
Result<TeacherReliability> ComputeTeacherReliability(const at::Tensor& images,
                                                     const WindowGeometry& teacher,
                                                     const ReliabilityOptions& options = {});

// ComputeTeacherReliability without a device read or an upload, so that a CUDA graph can capture
// it (adaptation::TeacherScorer): `pairs` are geometry::AllDirectedPairs(S) on the teacher depth's
// device (made once by the caller), the focal lengths of teacher.intrinsics are counted, not
// read, and the window fields (window_median_depth, teacher_valid, teacher_invalid_reason) are
// left for FinishTeacherReliability, from the host values of `checks`: float64 [5] = focal
// lengths non-finite or <= 0 (0 with a camera model), the window median depth, the depth,
// confidence and extrinsics entries non-finite or <= 0. Errors as ComputeTeacherReliability's
// (shapes, options), and InvalidArgument naming `pairs` when they are not of that form.
struct TeacherReliabilityOnDevice {
  TeacherReliability teacher;
  at::Tensor checks;
};
Result<TeacherReliabilityOnDevice> ComputeTeacherReliabilityOnDevice(
    const at::Tensor& images, const WindowGeometry& teacher, const geometry::PairIndex& pairs,
    const ReliabilityOptions& options = {});
// InvalidArgument when `checks` are not 5 values or count bad focal lengths (the error
// ComputeTeacherReliability returns for them, without the frame and value).
Status FinishTeacherReliability(const std::vector<double>& checks, TeacherReliability* teacher);

// Adds the student-dependent sequence gate: C_geo, rho_n and w_seq, and the final weights.
//   student_depth [S,H,W] like the teacher depth (detached inside).
// Errors: InvalidArgument naming student_depth and the expected shape; invalid options.
// One device read (CombineOnDevice, then FinishCombination of its statistics).
Result<Reliability> CombineWithStudent(const TeacherReliability& teacher,
                                       const at::Tensor& student_depth,
                                       const ReliabilityOptions& options = {});

// CombineWithStudent in two halves, so that a training step reads nothing until its end: the
// weights and w_seq on the device (no read), then the host fields (C_img, C_geo, rho_n, the
// reasons, S_k) from `stats` once they are read with the step's other statistics.
struct DeviceCombination {
  at::Tensor weights;  // [P,H,W] Eq. 8, zero where w_seq fails (a device factor)
  at::Tensor w_seq;    // 0-dim, the weights' dtype: 1 when w_seq holds, else 0
  // float64 [5 + 3S]: every frame passes C_img, pairs passing h_pair, student values non-finite
  // or <= 0, the student's window median, mean(weights); then per frame C_img, the exposed
  // fraction and the Laplacian variance (for the reasons).
  at::Tensor stats;
};
Result<DeviceCombination> CombineOnDevice(const TeacherReliability& teacher,
                                          const at::Tensor& student_depth,
                                          const ReliabilityOptions& options = {});
// `stats`: the host values of combination.stats (5 + 3S of them). InvalidArgument when not.
Result<Reliability> FinishCombination(const TeacherReliability& teacher,
                                      const DeviceCombination& combination,
                                      const std::vector<double>& stats,
                                      const ReliabilityOptions& options = {});

}  // namespace colon3r::reliability
