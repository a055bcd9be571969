// The values stage 2 passes between its steps, shaped like the DDS messages of SERVICES.md §3 so
// that a service can run one step alone: the teacher's prediction of a target window, the
// teacher-side reliability map, and the statistics a student update hands to the gate. Each record
// converts to and from a list of named tensors (the wire form; transport adds ids and run id);
// FromTensors checks names, dtypes and shapes and names the field it rejects.
//
// Tensors are float32 CPU or device tensors in the layout of reliability.hpp: S frames of H x W
// pixels, P = S (S - 1) directed pairs in the order of geometry::AllDirectedPairs.
#pragma once

#include <ATen/ATen.h>

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "colon3r/core/status.hpp"
#include "colon3r/reliability/reliability.hpp"

namespace colon3r::adaptation {

using TensorList = std::vector<std::pair<std::string, at::Tensor>>;

// The teacher's prediction of the target window of update k (SERVICES.md: TeacherPrediction).
struct TeacherPrediction {
  int64_t update = 0;           // k the window was drawn for
  int64_t window_index = 0;     // index in the target window set
  int64_t teacher_version = 0;  // the gate's version of the weights that predicted (0 = Theta_0)
  int64_t weights_update = 0;   // the update after which those weights were the teacher
  at::Tensor depth;             // [S,H,W] camera-axis depth (cm-like model unit), contiguous
  at::Tensor depth_conf;        // [S,H,W] > 1
  at::Tensor extrinsics;        // [S,3,4] world-to-camera, first camera identity
  at::Tensor intrinsics;        // [S,3,3] predicted pinhole K in pixels

  TensorList ToTensors() const;
  // InvalidArgument "field tensors[depth]: ..." for a missing tensor, a dtype other than float32
  // or a shape that is not [S,H,W] / [S,3,4] / [S,3,3] with the window's S, H, W.
  static Result<TeacherPrediction> FromTensors(const TensorList& tensors, int64_t frames,
                                               int64_t height, int64_t width);
};

// The teacher-side reliability of one target window (SERVICES.md: ReliabilityMap): exactly the
// fields of reliability::TeacherReliability that the student side reads (CombineWithStudent and
// the cross-view loss), or, when the teacher's output is unusable (C_geo's first clause, METHOD.md
// §5: non-finite or non-positive depth or camera), no tensors and usable = false: the student step
// then supervises nothing on this window (w = 0).
struct ReliabilityMap {
  int64_t update = 0, window_index = 0, teacher_version = 0, weights_update = 0;
  int64_t frames = 0, height = 0, width = 0;
  bool usable = false;
  std::string unusable_reason;  // set when !usable

  // From ComputeTeacherReliability (when usable):
  bool teacher_valid = false;
  std::string teacher_invalid_reason;
  double window_median_depth = 0;
  geometry::PairIndex pairs;      // src / dst [P] int64
  at::Tensor pixels;              // [P,H,W,2]
  at::Tensor transferred_depth;   // [P,H,W]
  at::Tensor mask;                // [P,H,W] bool
  at::Tensor w_pix;               // [P,H,W]
  at::Tensor w_pair;              // [P]
  at::Tensor h_pair;              // [P] bool
  at::Tensor c_img;               // [S] bool
  at::Tensor exposed_fraction;    // [S]
  at::Tensor laplacian_variance;  // [S]

  // The subset of `teacher` above (tensors shared, not copied).
  static ReliabilityMap FromTeacher(const reliability::TeacherReliability& teacher);
  // A TeacherReliability holding these fields (and the pair index), for CombineWithStudent.
  reliability::TeacherReliability ToTeacher() const;

  // Tensors only; the scalars and strings travel in the message's own fields.
  TensorList ToTensors() const;
  // Fills the tensors of a map whose scalars (frames, height, width, usable, ...) are already set.
  // InvalidArgument naming the field for a missing tensor, a wrong dtype / shape, or values that
  // CheckValues refuses.
  Status SetTensors(const TensorList& tensors);
  // What the student step relies on without reading the device (its cross-view loss checks shapes
  // only): pair indices in [0, frames) with dst != src, w_pix and w_pair finite and >= 0, w_pix > 0
  // only where mask, the transferred depth and pixels finite where mask. InvalidArgument naming
  // the field and the count. Reads the tensors (host tensors from the wire: no device).
  Status CheckValues() const;
};

// Where update k's gradient went (issue: "where the gain comes from"): the L2 norm of the
// gradient that reaches each trainable parameter group from the source terms, (1/M_s) sum_v
// L_src^(v), and from the target terms, lambda_t (L_cv + lambda_anc L_anc) (Eq. 4 routes these to
// LoRA and the depth head only), and what the AdamW step did to LoRA. Measured by the student step
// (the gradients are read, never changed), logged as "grad" in the update's log line.
struct GradientNorms {
  double lora = 0, camera = 0, depth = 0, point = 0;
};
struct GradientRouting {
  bool measured = false;
  GradientNorms source, target;  // target: zero for camera / point by construction of Eq. 4
  double lora_step = 0;   // || phi_k - phi_{k-1} ||: the LoRA parameters' change in this update
  double lora_delta = 0;  // sqrt(sum over adapters || (alpha / r) B A ||_F^2): LoRA's weight change
};

// What update k of the student reports (SERVICES.md: GateStats), and everything its log line
// holds besides the gate's decision.
struct GateStats {
  int64_t update = 0;
  double lr = 0, lambda_t = 0;
  std::vector<int64_t> source_windows;
  double l_src = 0;
  double loss = 0;  // l_src (+ lambda_t (L_cv + lambda_anc L_anc) with target terms)
  // Target terms (target = false in source-only mode: the rest is unused).
  bool target = false;
  int64_t target_window = -1;
  double l_cv = 0, l_anc = 0;
  double s_k = 0;            // mean reliability weight of the target window (METHOD.md §3)
  double delta_scale = 0;    // post-update scale drift; NaN for k <= K_h
  bool w_seq = false;
  double rho_n = 0;          // NaN when undefined
  std::string w_seq_reason;  // empty when w_seq
  // The teacher weights the target prediction came from (staleness = k - 1 - weights_update).
  int64_t teacher_version_used = 0, weights_update_used = 0;
  // Not on the wire (the student logs it; the gate does not need it).
  GradientRouting gradients;
};

}  // namespace colon3r::adaptation
