// The target terms of stage 2 (METHOD.md §3-§4): the cross-view loss L_cv (Eq. 5-7), the scale
// anchor L_anc (METHOD.md §3 [choice]) and the scale drift Delta_scale_k the teacher gate reads
// (Eq. 4-5, gate.hpp).
//
//   L_cv  = sum_{pairs, pixels} w |D^stu_j(u') - d~| / sum w          (Eq. 5; u', d~ of Eq. 7)
//   L_anc = mean_i | log med(D^stu_i) - log med(D^ref_i) |
//   Delta_scale = mean_i | med(D^stu_post_i) / med(D^ref_i) - 1 |
//
// Depths are camera-axis depth maps [S,H,W] of one target window of S frames (any floating dtype,
// one device; the reference is converted to the student's dtype and device). The teacher side of
// L_cv, the reliability weights and the reference are detached inside: gradients reach only the
// student depth. Medians are torch medians: for an even number of values, the lower of the two
// middle ones (so the median is one of the depths, and its gradient goes to that pixel).
//
// Thread safety: the functions are pure; concurrent calls on distinct tensors are safe.
#pragma once

#include <ATen/ATen.h>

#include <cstdint>

#include "colon3r/core/status.hpp"
#include "colon3r/geometry/cross_view.hpp"

namespace colon3r::training {

// L_cv of one target window, and its two sums, so that a caller can pool windows:
// L_cv over windows = sum of weighted_abs_sum / sum of weight_sum.
struct CrossViewLoss {
  at::Tensor loss;              // 0-dim, student dtype; in the autograd graph of student_depth
  at::Tensor weighted_abs_sum;  // 0-dim, sum w |r|, in the graph too
  at::Tensor weight_sum;        // 0-dim, sum w, detached
  int64_t pairs = 0;            // P
};

// Eq. 5 on one window:
//   r = SampleBilinear(student_depth.index_select(0, pairs.dst), u') - d~      [P,H,W]
//   loss = sum(w |r|) / sum(w)
// with u' = teacher_transfer.pixels [P,H,W,2] and d~ = teacher_transfer.depth [P,H,W], from
// geometry::TransferAllPairs on the teacher's depth and poses (METHOD.md §4), and the reliability
// weights w = weights [P,H,W] (w_seq w_pair w_pix, METHOD.md §5; any floating or bool dtype, in
// the student's dtype inside). The transfer and the weights are detached here. D^stu_j(u') is
// differentiable in the student depth (bilinear, pixel centres at integers).
//
// Pixels with w == 0 contribute neither value nor gradient, even where d~ or u' is NaN/Inf there
// (they are replaced before any arithmetic). sum(w) == 0 (a rejected window) gives loss == 0,
// still connected to the graph, with a zero, finite gradient.
//
// Errors (InvalidArgument, naming the tensor): student_depth not a floating [S,H,W] tensor;
// pixels not [P,H,W,2], depth or weights not [P,H,W], pairs.dst not [P] int64 with values in
// [0, S); a weight negative or not finite; a pixel with w > 0 where d~ or u' is not finite, or
// (when teacher_transfer.valid is defined) where the transfer is not valid. The value checks cost
// one device synchronisation; kShapesOnly leaves them to a caller whose inputs are checked where
// they enter (a training step: its maps come from ComputeTeacherReliability or from the wire,
// where adaptation::ReliabilityMap::SetTensors checks the values on the host). Weights <= 0 or
// NaN still count as 0 then, and a pixel's non-finite transfer then gives a non-finite loss.
enum class InputChecks { kShapesAndValues, kShapesOnly };
Result<CrossViewLoss> ComputeCrossViewLoss(const at::Tensor& student_depth,
                                           const geometry::CrossViewTransfer& teacher_transfer,
                                           const at::Tensor& weights,
                                           InputChecks checks = InputChecks::kShapesAndValues);

// Per-frame median of depth [S,H,W] over the pixels where `valid` [S,H,W] (bool; undefined =
// every pixel) holds AND depth is finite and > 0 -> [S] in depth's dtype, NaN for a frame
// without such a pixel: at::median's value of the frame's selected values. Differentiable in
// depth (the gradient reaches the chosen pixel). One sort of all frames, no device read.
// COLON3R_CHECK on shapes (a programmer error here; the loss functions check them first).
at::Tensor FrameMedians(const at::Tensor& depth, const at::Tensor& valid);

// L_anc = mean_i | log med(D^stu_i) - log med(D^ref_i) | (METHOD.md §3 [choice]), medians of
// frame i over the same pixels: `valid` [S,H,W] bool (undefined = all) AND both depths finite and
// > 0 there. The reference median is detached; the student one is differentiable. Frames without
// such a pixel are left out of the mean; when no frame has one the loss is 0, connected to the
// graph (zero gradient). 0-dim, student dtype.
// InvalidArgument naming the tensor for a non-floating or non-[S,H,W] depth, shapes that differ,
// or a `valid` that is not bool of the same shape.
Result<at::Tensor> ComputeAnchorLoss(const at::Tensor& student_depth,
                                     const at::Tensor& reference_depth, const at::Tensor& valid);

// Delta_scale_k of the gate (METHOD.md §3): mean_i | med(D^stu_post_i) / med(D^ref_i) - 1 |, for
// the student evaluated after the update, over the pixels of frame i as in ComputeAnchorLoss;
// computed without gradient. A frame without a valid pixel makes the drift NaN (so the gate
// rejects: the student cannot be shown to keep its scale). Errors as for ComputeAnchorLoss.
Result<double> ScaleDrift(const at::Tensor& student_depth_post, const at::Tensor& reference_depth,
                          const at::Tensor& valid);
// The same as a 0-dim float64 tensor on the depth's device, without reading it (the student
// step reads it with its other statistics).
Result<at::Tensor> ScaleDriftOnDevice(const at::Tensor& student_depth_post,
                                      const at::Tensor& reference_depth, const at::Tensor& valid);

}  // namespace colon3r::training
