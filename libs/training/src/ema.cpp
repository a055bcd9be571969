#include "colon3r/training/ema.hpp"

#include <c10/core/GradMode.h>

#include <cmath>
#include <sstream>
#include <string>
#include <vector>

#include "colon3r/tensor/layout.hpp"
#include "tensor_shape.hpp"

namespace colon3r::training {
namespace {

using internal::ShapeString;

// Checks every pair of `dst` against `src` before anything is written; `same_device` is required
// by the EMA step (add_ needs both operands on one device), not by the copy.
Status CheckPairs(const model::NamedTensors& dst, const model::NamedTensors& src,
                  const char* dst_name, const char* src_name, bool same_device) {
  if (dst.size() != src.size()) {
    return InvalidArgumentError(std::string(src_name) + ": expected " + std::to_string(dst.size()) +
                                " tensors as in the " + dst_name + ", got " +
                                std::to_string(src.size()));
  }
  for (size_t i = 0; i < dst.size(); ++i) {
    const auto& [dst_key, d] = dst[i];
    const auto& [src_key, s] = src[i];
    const std::string where =
        std::string(src_name) + "[" + std::to_string(i) + "] '" + src_key + "'";
    if (src_key != dst_key) {
      return InvalidArgumentError(where + ": expected key '" + dst_key + "' as in the " + dst_name +
                                  " (pairs match by position)");
    }
    if (!d.defined()) {
      return InvalidArgumentError(std::string(dst_name) + "[" + std::to_string(i) + "] '" +
                                  dst_key + "': undefined tensor");
    }
    if (!s.defined()) return InvalidArgumentError(where + ": undefined tensor");
    if (!d.is_floating_point()) {
      return InvalidArgumentError(std::string(dst_name) + "[" + std::to_string(i) + "] '" +
                                  dst_key + "': expected a floating dtype, got " +
                                  std::string(c10::toString(d.scalar_type())));
    }
    if (!s.sizes().equals(d.sizes())) {
      return InvalidArgumentError(where + ": expected shape " + ShapeString(d.sizes()) +
                                  " as in the " + dst_name + ", got " + ShapeString(s.sizes()));
    }
    if (s.scalar_type() != d.scalar_type()) {
      return InvalidArgumentError(
          where + ": expected dtype " + std::string(c10::toString(d.scalar_type())) +
          " as in the " + dst_name + ", got " + std::string(c10::toString(s.scalar_type())));
    }
    if (same_device && s.device() != d.device()) {
      return InvalidArgumentError(where + ": expected device " + d.device().str() + " as in the " +
                                  dst_name + ", got " + s.device().str());
    }
  }
  return OkStatus();
}

}  // namespace

Status EmaUpdate(const model::NamedTensors& teacher, const model::NamedTensors& student,
                 double momentum) {
  if (!(std::isfinite(momentum) && momentum >= 0.0 && momentum <= 1.0)) {
    std::ostringstream os;
    os << "momentum: expected a finite value in [0, 1], got " << momentum;
    return InvalidArgumentError(os.str());
  }
  RETURN_IF_ERROR(CheckPairs(teacher, student, "teacher", "student", /*same_device=*/true));
  c10::NoGradGuard no_grad;
  // The documented arithmetic (ema.hpp): do not rewrite as lerp_ or as one fused expression.
  // Two multi-tensor operators for the whole set (the same mul_ then add_ per element) instead
  // of two per tensor: ~360 fewer host dispatches per update of `small`; the student's tensors in
  // the teacher's layout for their fast path (layout.hpp).
  std::vector<at::Tensor> t, s;
  for (size_t i = 0; i < teacher.size(); ++i) {
    t.push_back(teacher[i].second);
    s.push_back(InLayoutOf(student[i].second, teacher[i].second));
  }
  if (t.empty()) return OkStatus();  // the _foreach_ operators refuse empty lists
  at::_foreach_mul_(t, momentum);
  at::_foreach_add_(t, s, 1.0 - momentum);
  return OkStatus();
}

Status CopyInto(const model::NamedTensors& dst, const model::NamedTensors& src) {
  RETURN_IF_ERROR(CheckPairs(dst, src, "dst", "src", /*same_device=*/false));
  c10::NoGradGuard no_grad;
  for (size_t i = 0; i < dst.size(); ++i) {
    at::Tensor d = dst[i].second;
    d.copy_(src[i].second);
  }
  return OkStatus();
}

}  // namespace colon3r::training
