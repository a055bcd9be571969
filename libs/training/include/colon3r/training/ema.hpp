// The teacher's parameter updates of stage 2 (METHOD.md §3, Eq. 5): the EMA step
// teacher := mu * teacher + (1 - mu) * student after an accepted gate decision, and the one-time
// sync teacher := student at k = K_h (gate.hpp says when each applies).
//
// Both take the tensors as NamedTensors (model/parameter_groups.hpp), typically
// NamedTrainableParameters of the teacher and of the student model, and write the teacher's
// tensors in place (their storage is the teacher model's own), under c10::NoGradGuard, so neither
// records autograd history nor touches .grad(). Pairs are matched by position: both lists must
// hold the same keys in the same order, with equal shapes and dtypes. Every pair is checked
// before any tensor is written, so on error the teacher is unchanged.
//
// Thread safety: none beyond LibTorch's; the caller must not run the teacher or the student
// (forward or backward) concurrently with an update.
#pragma once

#include "colon3r/core/status.hpp"
#include "colon3r/model/parameter_groups.hpp"

namespace colon3r::training {

// Eq. 5, for every pair (t, s) in order, computed exactly as
//   t.mul_(mu).add_(s, /*alpha=*/1 - mu)
// Rounding, for reproducing the teacher bit for bit elsewhere (a distributed teacher service):
// in t's dtype T (float32 or float64), with mu_T = T(mu) and a_T = T(1 - mu) (1 - mu is formed
// in double, then rounded: a_T is not 1 - mu_T in general),
//   m = round_T(t * mu_T)                                      (mul_)
//   t' = fma(a_T, s, m)                  one rounding: add_ on CPU with the AVX2 / AVX-512
//                                        kernels (LibTorch's vectorised add is fmadd(s, a, t))
//   t' = round_T(round_T(a_T * s) + m)   two roundings: add_ on CPU with the scalar kernels
//                                        (ATEN_CPU_CAPABILITY=default)
// Measured on LibTorch 1.13 CPU (AVX2): the fused form for every element, contiguous or not, in
// float32 and float64; with ATEN_CPU_CAPABILITY=default the unfused one. On CUDA the kernel is
// `a + alpha * b`, which nvcc contracts to the fused form by default (not measured here). So a
// reproduction must use the same form as the kernel class it compares with; the surest way is to
// call EmaUpdate itself on the same kind of device. Other floating dtypes (half, bfloat16) work
// but their rounding (through float opmath) is not specified here.
//
// InvalidArgument when momentum is not finite or outside [0, 1]; when the lists differ in length;
// or for the first pair (by index) whose keys differ, or whose tensors are undefined, differ in
// shape, dtype or device, or are not floating point — the message names the index, the key(s)
// and the values seen, e.g. "student[3] 'depth_head.proj.weight': expected shape [8,4] as in the
// teacher, got [8,5]".
Status EmaUpdate(const model::NamedTensors& teacher, const model::NamedTensors& student,
                 double momentum);

// The sync of Eq. 3: dst[i] := src[i] for every pair (exact copy; src may live on another
// device). InvalidArgument as for EmaUpdate (keys, shapes and dtypes must match; devices may
// differ).
Status CopyInto(const model::NamedTensors& dst, const model::NamedTensors& src);

}  // namespace colon3r::training
