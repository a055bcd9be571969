#include "colon3r/training/target_losses.hpp"

#include <c10/core/GradMode.h>

#include <limits>
#include <string>
#include <vector>

#include "colon3r/core/check.hpp"
#include "colon3r/tensor/medians.hpp"
#include "tensor_shape.hpp"

namespace colon3r::training {
namespace {

using internal::CheckFloating;
using internal::CheckShape;
using internal::ShapeString;

// A 0-dim zero in `t`'s dtype that is connected to t's graph (zero gradient) even when t holds
// NaN/Inf, unlike 0 * t.sum().
at::Tensor ConnectedZero(const at::Tensor& t) { return t.reshape({-1}).slice(0, 0, 0).sum(); }

at::Tensor FiniteAndPositive(const at::Tensor& depth) { return at::isfinite(depth) & (depth > 0); }

// Shape, dtype checks shared by the anchor loss and the scale drift.
Status CheckDepthAndReference(const at::Tensor& student, const std::string& student_name,
                              const at::Tensor& reference, const at::Tensor& valid) {
  RETURN_IF_ERROR(CheckShape(student, student_name, "[S,H,W]", {-1, -1, -1}));
  RETURN_IF_ERROR(CheckFloating(student, student_name));
  const std::vector<int64_t> shape(student.sizes().begin(), student.sizes().end());
  RETURN_IF_ERROR(CheckShape(reference, "reference_depth", "[S,H,W] as " + student_name, shape));
  RETURN_IF_ERROR(CheckFloating(reference, "reference_depth"));
  if (valid.defined()) {
    RETURN_IF_ERROR(CheckShape(valid, "valid", "[S,H,W] as " + student_name, shape));
    if (valid.scalar_type() != at::kBool) {
      return InvalidArgumentError("valid: expected dtype bool, got " +
                                  std::string(c10::toString(valid.scalar_type())));
    }
  }
  return OkStatus();
}

// valid AND both depths finite and > 0: the pixels whose medians L_anc and Delta_scale compare.
at::Tensor CommonPixels(const at::Tensor& student, const at::Tensor& reference,
                        const at::Tensor& valid) {
  c10::NoGradGuard no_grad;
  at::Tensor mask = FiniteAndPositive(student) & FiniteAndPositive(reference);
  if (valid.defined()) mask = mask & valid.to(student.device());
  return mask;
}

}  // namespace

Result<CrossViewLoss> ComputeCrossViewLoss(const at::Tensor& student_depth,
                                           const geometry::CrossViewTransfer& teacher_transfer,
                                           const at::Tensor& weights, InputChecks checks) {
  RETURN_IF_ERROR(CheckShape(student_depth, "student_depth", "[S,H,W]", {-1, -1, -1}));
  RETURN_IF_ERROR(CheckFloating(student_depth, "student_depth"));
  const int64_t s = student_depth.size(0), h = student_depth.size(1), w = student_depth.size(2);
  if (h < 2 || w < 2) {
    return InvalidArgumentError("student_depth: expected H, W >= 2 (bilinear sampling), got " +
                                ShapeString(student_depth.sizes()));
  }
  const at::Tensor& pixels_in = teacher_transfer.pixels;
  RETURN_IF_ERROR(CheckShape(pixels_in, "teacher_transfer.pixels", "[P,H,W,2]", {-1, h, w, 2}));
  RETURN_IF_ERROR(CheckFloating(pixels_in, "teacher_transfer.pixels"));
  const int64_t p = pixels_in.size(0);
  RETURN_IF_ERROR(
      CheckShape(teacher_transfer.depth, "teacher_transfer.depth", "[P,H,W]", {p, h, w}));
  RETURN_IF_ERROR(CheckFloating(teacher_transfer.depth, "teacher_transfer.depth"));
  RETURN_IF_ERROR(CheckShape(weights, "weights", "[P,H,W]", {p, h, w}));
  if (!at::isFloatingType(weights.scalar_type()) && weights.scalar_type() != at::kBool) {
    return InvalidArgumentError("weights: expected a floating or bool dtype, got " +
                                std::string(c10::toString(weights.scalar_type())));
  }
  const at::Tensor& dst_in = teacher_transfer.pairs.dst;
  RETURN_IF_ERROR(CheckShape(dst_in, "teacher_transfer.pairs.dst", "[P]", {p}));
  if (dst_in.scalar_type() != at::kLong) {
    return InvalidArgumentError("teacher_transfer.pairs.dst: expected dtype int64, got " +
                                std::string(c10::toString(dst_in.scalar_type())));
  }
  const at::Tensor& valid_in = teacher_transfer.valid;
  if (valid_in.defined()) {
    RETURN_IF_ERROR(CheckShape(valid_in, "teacher_transfer.valid", "[P,H,W]", {p, h, w}));
    if (valid_in.scalar_type() != at::kBool) {
      return InvalidArgumentError("teacher_transfer.valid: expected dtype bool, got " +
                                  std::string(c10::toString(valid_in.scalar_type())));
    }
  }

  CrossViewLoss out;
  out.pairs = p;
  if (p == 0) {
    out.weighted_abs_sum = ConnectedZero(student_depth);
    out.weight_sum = at::zeros({}, student_depth.options());
    out.loss = out.weighted_abs_sum.clone();
    return out;
  }

  const at::TensorOptions options = student_depth.options().requires_grad(false);
  const at::Tensor wgt = weights.detach().to(options);
  const at::Tensor d_tilde = teacher_transfer.depth.detach().to(options);
  const at::Tensor u_prime = pixels_in.detach().to(options);
  const at::Tensor dst = dst_in.to(student_depth.device());
  const at::Tensor positive = wgt > 0;
  if (checks == InputChecks::kShapesAndValues) {
    // One synchronisation for every value check.
    c10::NoGradGuard no_grad;
    std::vector<at::Tensor> counts = {
        ((dst < 0) | (dst >= s)).sum(),
        (~at::isfinite(wgt) | (wgt < 0)).sum(),
        (positive & ~(at::isfinite(d_tilde) & at::isfinite(u_prime).all(-1))).sum(),
    };
    if (valid_in.defined()) counts.push_back((positive & ~valid_in.to(dst.device())).sum());
    const at::Tensor c = at::stack(counts).to(at::kCPU);
    const int64_t* n = c.data_ptr<int64_t>();
    if (n[0] > 0) {
      return InvalidArgumentError("teacher_transfer.pairs.dst: " + std::to_string(n[0]) +
                                  " frame indices outside [0, " + std::to_string(s) +
                                  ") of student_depth " + ShapeString(student_depth.sizes()));
    }
    if (n[1] > 0) {
      return InvalidArgumentError("weights: expected finite values >= 0, got " +
                                  std::to_string(n[1]) + " negative or non-finite");
    }
    if (n[2] > 0) {
      return InvalidArgumentError(
          "weights: " + std::to_string(n[2]) +
          " pixels have w > 0 where teacher_transfer.depth or .pixels is not finite");
    }
    if (counts.size() > 3 && n[3] > 0) {
      return InvalidArgumentError("weights: " + std::to_string(n[3]) +
                                  " pixels have w > 0 where teacher_transfer.valid is false");
    }
  }

  // Unweighted pixels get harmless values before any arithmetic, so that no NaN/Inf of the
  // transfer reaches the graph (0 * NaN in a backward pass would still be NaN).
  const at::Tensor zeros = at::zeros_like(d_tilde);
  const at::Tensor d_safe = at::where(positive, d_tilde, zeros);
  const at::Tensor u_safe = at::where(positive.unsqueeze(-1), u_prime, at::zeros_like(u_prime));
  const at::Tensor sampled =
      geometry::SampleBilinear(student_depth.index_select(0, dst), u_safe);  // D^stu_j(u')
  const at::Tensor weighted = at::where(positive, wgt * (sampled - d_safe).abs(), zeros);
  out.weighted_abs_sum = weighted.sum();
  out.weight_sum = wgt.sum();
  // Where sum(w) == 0 every term is 0, so dividing by 1 gives a connected 0 (Eq. 5's 0/0).
  out.loss = out.weighted_abs_sum /
             at::where(out.weight_sum > 0, out.weight_sum, at::ones_like(out.weight_sum));
  return out;
}

at::Tensor FrameMedians(const at::Tensor& depth, const at::Tensor& valid) {
  COLON3R_CHECK(depth.defined() && depth.dim() == 3 && depth.is_floating_point())
      << "depth: expected a floating [S,H,W] tensor, got "
      << (depth.defined() ? ShapeString(depth.sizes()) : std::string("undefined"));
  COLON3R_CHECK(!valid.defined() ||
                (valid.sizes().equals(depth.sizes()) && valid.scalar_type() == at::kBool))
      << "valid: expected bool " << ShapeString(depth.sizes()) << ", got "
      << ShapeString(valid.sizes()) << " " << c10::toString(valid.scalar_type());
  at::Tensor mask;
  {
    c10::NoGradGuard no_grad;
    mask = FiniteAndPositive(depth);
    if (valid.defined()) mask = mask & valid.to(depth.device());
  }
  if (depth.size(0) == 0) return at::empty({0}, depth.options());
  // One sort of all frames (RowNanMedians: at::median's value of each frame's selection, with no
  // device read; was a masked_select per frame, one read each, 32 per update of the student).
  const at::Tensor values =
      at::where(mask, depth, at::full({}, std::numeric_limits<double>::quiet_NaN(),
                                      depth.options().requires_grad(false)));
  return RowNanMedians(values.reshape({depth.size(0), -1}));
}

Result<at::Tensor> ComputeAnchorLoss(const at::Tensor& student_depth,
                                     const at::Tensor& reference_depth, const at::Tensor& valid) {
  RETURN_IF_ERROR(CheckDepthAndReference(student_depth, "student_depth", reference_depth, valid));
  const at::Tensor reference =
      reference_depth.detach().to(student_depth.options().requires_grad(false));
  const at::Tensor pixels = CommonPixels(student_depth, reference, valid);
  const at::Tensor med_student = FrameMedians(student_depth, pixels);
  const at::Tensor med_reference = FrameMedians(reference, pixels);
  // Both medians are NaN exactly for frames without a common pixel; those are replaced by 1
  // before any arithmetic, so that no NaN enters the backward pass, and left out of the mean
  // (no frame left: a zero connected to the graph). Masks, not masked_select: no device read.
  const at::Tensor keep = at::isfinite(med_student) & at::isfinite(med_reference);
  const at::Tensor one = at::ones({}, med_student.options().requires_grad(false));
  const at::Tensor terms =
      (at::log(at::where(keep, med_student, one)) - at::log(at::where(keep, med_reference, one)))
          .abs();
  const at::Tensor kept = keep.sum().clamp_min(1).to(terms.scalar_type());
  return at::where(keep, terms, at::zeros({}, terms.options().requires_grad(false))).sum() / kept;
}

Result<double> ScaleDrift(const at::Tensor& student_depth_post, const at::Tensor& reference_depth,
                          const at::Tensor& valid) {
  ASSIGN_OR_RETURN(const at::Tensor drift,
                   ScaleDriftOnDevice(student_depth_post, reference_depth, valid));
  return drift.item<double>();
}

Result<at::Tensor> ScaleDriftOnDevice(const at::Tensor& student_depth_post,
                                      const at::Tensor& reference_depth, const at::Tensor& valid) {
  RETURN_IF_ERROR(
      CheckDepthAndReference(student_depth_post, "student_depth_post", reference_depth, valid));
  c10::NoGradGuard no_grad;
  const at::Tensor student = student_depth_post.detach();
  const at::Tensor reference = reference_depth.detach().to(student.options());
  const at::Tensor pixels = CommonPixels(student, reference, valid);
  if (student.size(0) == 0) {
    return at::full({}, std::numeric_limits<double>::quiet_NaN(),
                    at::TensorOptions(at::kDouble).device(student.device()));
  }
  const at::Tensor ratio = FrameMedians(student, pixels) / FrameMedians(reference, pixels);
  return (ratio - 1.0).abs().mean().to(at::kDouble);
}

}  // namespace colon3r::training
