#include "colon3r/geometry/camera_models.hpp"

#include <c10/core/GradMode.h>

#include <Eigen/Core>
#include <Eigen/LU>

#include <cmath>
#include <sstream>

#include "colon3r/core/check.hpp"
#include "colon3r/geometry/scaramuzza.hpp"
#include "tensor_util.hpp"

namespace colon3r::geometry {
namespace {

using internal::RowShape;
using internal::ShapeString;

std::string Num(double value) {
  std::ostringstream os;
  os.precision(12);
  os << value;
  return os.str();
}

void CheckPointShapes(const at::Tensor& values, int64_t channels, const char* what) {
  COLON3R_CHECK(values.defined() && values.dim() >= 1 && values.size(-1) == channels)
      << what << ": expected [...," << channels << "], got " << ShapeString(values);
  COLON3R_CHECK(values.is_floating_point()) << what << ": expected a floating-point tensor";
}

// Evaluates z(rho) = a0 + a2 rho^2 + a3 rho^3 + a4 rho^4 and z'(rho) on tensors.
at::Tensor PolyZ(const ScaramuzzaParams& p, const at::Tensor& rho) {
  return p.a0 + rho * rho * (p.a2 + rho * (p.a3 + rho * p.a4));
}
at::Tensor PolyZPrime(const ScaramuzzaParams& p, const at::Tensor& rho) {
  return rho * (2.0 * p.a2 + rho * (3.0 * p.a3 + rho * (4.0 * p.a4)));
}

// Batched safeguarded Newton: Newton steps, replaced by bisection whenever they leave the bracket.
constexpr int kMaxNewtonIterations = 60;
constexpr int kConvergenceCheckEvery = 5;

}  // namespace

// ---------------------------------------------------------------------------------------------
// Pinhole

namespace {

// PinholeCameras::Create's host checks: K's shape and dtype, the image size.
Status CheckPinholeArguments(const at::Tensor& intrinsics, int64_t width, int64_t height) {
  if (!intrinsics.defined() || intrinsics.dim() != 3 || intrinsics.size(1) != 3 ||
      intrinsics.size(2) != 3) {
    return InvalidArgumentError("intrinsics: expected [S,3,3], got " + ShapeString(intrinsics));
  }
  if (!intrinsics.is_floating_point()) {
    return InvalidArgumentError("intrinsics: expected a floating-point tensor, got " +
                                std::string(c10::toString(intrinsics.scalar_type())));
  }
  if (width <= 0 || height <= 0) {
    return InvalidArgumentError("image size: expected width > 0 and height > 0, got " +
                                std::to_string(width) + "x" + std::to_string(height));
  }
  return OkStatus();
}

at::Tensor BadFocal(const at::Tensor& f) { return (~(f > 0)) | (~at::isfinite(f)); }

}  // namespace

Result<PinholeCameras> PinholeCameras::CreateUnread(at::Tensor intrinsics, int64_t width,
                                                    int64_t height, at::Tensor* bad_focal) {
  RETURN_IF_ERROR(CheckPinholeArguments(intrinsics, width, height));
  c10::NoGradGuard no_grad;
  *bad_focal = at::cat({BadFocal(intrinsics.select(1, 0).select(1, 0)),
                        BadFocal(intrinsics.select(1, 1).select(1, 1))})
                   .sum();
  return PinholeCameras(std::move(intrinsics), width, height);
}

Result<PinholeCameras> PinholeCameras::Create(at::Tensor intrinsics, int64_t width,
                                              int64_t height) {
  RETURN_IF_ERROR(CheckPinholeArguments(intrinsics, width, height));
  c10::NoGradGuard no_grad;
  const at::Tensor fx = intrinsics.select(1, 0).select(1, 0);
  const at::Tensor fy = intrinsics.select(1, 1).select(1, 1);
  // One device read when both are valid (the usual case; was one per focal length), the frame
  // and value only for an error.
  if (!at::stack({BadFocal(fx), BadFocal(fy)}).any().item<bool>()) {
    return PinholeCameras(std::move(intrinsics), width, height);
  }
  for (const auto& [name, f] : {std::pair<const char*, at::Tensor>{"fx", fx}, {"fy", fy}}) {
    const at::Tensor bad = BadFocal(f);
    if (bad.any().item<bool>()) {
      const int64_t frame = bad.to(at::kLong).argmax().item<int64_t>();
      return InvalidArgumentError(std::string("intrinsics: ") + name + " of frame " +
                                  std::to_string(frame) + " must be finite and > 0, got " +
                                  Num(f[frame].item<double>()));
    }
  }
  return PinholeCameras(std::move(intrinsics), width, height);
}

namespace {

// Per-row K [N,3,3] in `like`'s dtype/device; rows of `like` are [N,...].
at::Tensor RowIntrinsics(const at::Tensor& intrinsics, const at::Tensor& frames,
                         const at::Tensor& like) {
  const int64_t n = like.size(0);
  at::Tensor k;
  if (frames.defined()) {
    COLON3R_CHECK(frames.dim() == 1 && frames.size(0) == n)
        << "frames: expected [" << n << "], got " << ShapeString(frames);
    k = intrinsics.index_select(0, frames.to(intrinsics.device(), at::kLong));
  } else {
    // Without `frames`, row n uses frame n (or the single frame of a one-frame model).
    COLON3R_CHECK(intrinsics.size(0) == n || intrinsics.size(0) == 1)
        << "frames undefined: expected " << intrinsics.size(0) << " rows, got " << n;
    k = intrinsics.size(0) == n ? intrinsics : intrinsics.expand({n, 3, 3});
  }
  return k.to(like.options());
}

}  // namespace

at::Tensor PinholeCameras::Unproject(const at::Tensor& pixels, const at::Tensor& depth,
                                     const at::Tensor& frames) const {
  CheckPointShapes(pixels, 2, "pixels");
  COLON3R_CHECK(pixels.dim() >= 2) << "pixels: expected [N,...,2], got " << ShapeString(pixels);
  COLON3R_CHECK(depth.defined() && depth.sizes() == pixels.sizes().slice(0, pixels.dim() - 1))
      << "depth: expected " << ShapeString(pixels.select(-1, 0)) << ", got " << ShapeString(depth);
  const at::Tensor k = RowIntrinsics(intrinsics_, frames, pixels);
  const auto row = RowShape(pixels.size(0), pixels.dim() - 1);
  const at::Tensor fx = k.select(1, 0).select(1, 0).view(row);
  const at::Tensor fy = k.select(1, 1).select(1, 1).view(row);
  const at::Tensor cx = k.select(1, 0).select(1, 2).view(row);
  const at::Tensor cy = k.select(1, 1).select(1, 2).view(row);
  const at::Tensor d = depth.to(pixels.scalar_type());
  const at::Tensor x = (pixels.select(-1, 0) - cx) / fx * d;
  const at::Tensor y = (pixels.select(-1, 1) - cy) / fy * d;
  return at::stack({x, y, d}, -1);
}

Projection PinholeCameras::Project(const at::Tensor& points, const at::Tensor& frames) const {
  CheckPointShapes(points, 3, "points");
  COLON3R_CHECK(points.dim() >= 2) << "points: expected [N,...,3], got " << ShapeString(points);
  const at::Tensor k = RowIntrinsics(intrinsics_, frames, points);
  const auto row = RowShape(points.size(0), points.dim() - 1);
  const at::Tensor fx = k.select(1, 0).select(1, 0).view(row);
  const at::Tensor fy = k.select(1, 1).select(1, 1).view(row);
  const at::Tensor cx = k.select(1, 0).select(1, 2).view(row);
  const at::Tensor cy = k.select(1, 1).select(1, 2).view(row);
  const at::Tensor z = points.select(-1, 2);
  const at::Tensor in_front = z > 0;
  // A safe divisor keeps inf/NaN out of the graph where the pixel is unspecified anyway.
  const at::Tensor z_safe = at::where(in_front, z, at::ones_like(z));
  const at::Tensor u = fx * points.select(-1, 0) / z_safe + cx;
  const at::Tensor v = fy * points.select(-1, 1) / z_safe + cy;
  Projection out;
  out.pixels = at::stack({u, v}, -1);
  out.depth = z;
  out.valid = in_front & at::isfinite(u) & at::isfinite(v);
  return out;
}

// ---------------------------------------------------------------------------------------------
// Scaramuzza

ScaramuzzaParams ScaramuzzaParams::C3vdV1() {
  ScaramuzzaParams p;
  p.width = 1350;
  p.height = 1080;
  p.cx = 678.544839263292;
  p.cy = 542.975887548343;
  p.a0 = 769.243600037458;
  p.a1 = 0.0;
  p.a2 = -8.12770624150226e-4;
  p.a3 = 6.25674244578925e-7;
  p.a4 = -1.19662182144280e-9;
  p.c = 0.999986882249990;
  p.d = 0.00288273829525059;
  p.e = -0.00296316513429569;
  p.stretch = Stretch::kRenderer;
  return p;
}

Status ScaramuzzaParams::Validate() const {
  if (width <= 0) return InvalidArgumentError("width: expected > 0, got " + std::to_string(width));
  if (height <= 0) {
    return InvalidArgumentError("height: expected > 0, got " + std::to_string(height));
  }
  const std::pair<const char*, double> fields[] = {{"cx", cx}, {"cy", cy}, {"a0", a0}, {"a1", a1},
                                                   {"a2", a2}, {"a3", a3}, {"a4", a4}, {"c", c},
                                                   {"d", d},   {"e", e}};
  for (const auto& [name, value] : fields) {
    if (!std::isfinite(value)) {
      return InvalidArgumentError(std::string(name) + ": expected a finite value, got " +
                                  Num(value));
    }
  }
  if (!(a0 > 0)) return InvalidArgumentError("a0: expected > 0, got " + Num(a0));
  const double det = StretchMatrix(*this).determinant();
  if (!(std::abs(det) > 1e-12)) {
    return InvalidArgumentError(
        "c, d, e: the stretch matrix must be invertible, got det = " + Num(det) + " (c=" + Num(c) +
        ", d=" + Num(d) + ", e=" + Num(e) + ")");
  }
  return OkStatus();
}

Result<ScaramuzzaCamera> ScaramuzzaCamera::Create(const ScaramuzzaParams& params) {
  RETURN_IF_ERROR(params.Validate().WithContext("ScaramuzzaParams"));
  return ScaramuzzaCamera(params);
}

at::Tensor ScaramuzzaCamera::Unproject(const at::Tensor& pixels, const at::Tensor& depth,
                                       const at::Tensor& /*frames*/) const {
  CheckPointShapes(pixels, 2, "pixels");
  COLON3R_CHECK(depth.defined() && depth.sizes() == pixels.sizes().slice(0, pixels.dim() - 1))
      << "depth: expected " << ShapeString(pixels.select(-1, 0)) << ", got " << ShapeString(depth);
  const auto& p = params_;
  const Eigen::Matrix2d inverse = StretchMatrix(p).inverse();
  const at::Tensor px = pixels.to(at::kDouble);
  const at::Tensor d = depth.to(pixels.options().dtype(at::kDouble));
  const at::Tensor xp = px.select(-1, 0) - p.cx;
  const at::Tensor yp = px.select(-1, 1) - p.cy;
  const at::Tensor x2 = inverse(0, 0) * xp + inverse(0, 1) * yp;
  const at::Tensor y2 = inverse(1, 0) * xp + inverse(1, 1) * yp;
  // The clamp keeps the gradient of sqrt finite at the centre pixel.
  const at::Tensor rho = at::sqrt((x2 * x2 + y2 * y2).clamp_min(1e-300));
  const at::Tensor z = PolyZ(p, rho);
  return at::stack({x2 / z * d, y2 / z * d, d}, -1).to(pixels.scalar_type());
}

Projection ScaramuzzaCamera::Project(const at::Tensor& points, const at::Tensor& /*frames*/) const {
  CheckPointShapes(points, 3, "points");
  const auto& p = params_;
  const at::Tensor pts = points.to(at::kDouble);
  const at::Tensor x = pts.select(-1, 0), y = pts.select(-1, 1), z = pts.select(-1, 2);
  const at::Tensor r2 = x * x + y * y;
  const at::Tensor on_axis = r2 == 0;
  const at::Tensor r = at::sqrt(r2.clamp_min(1e-300));
  const double rho_cap = ScaramuzzaMaxRadius(p);

  // Root of G(rho) = r z(rho) - Z rho (= r times the quartic, so no division by r) in
  // (0, rho_cap]. G(0) = r a0 > 0, and on [0, rho_cap] G changes sign at most once
  // (ScaramuzzaMaxRadius), so G(rho_cap) < 0 brackets exactly the smallest positive root.
  at::Tensor rho, converged, bracketed;
  {
    c10::NoGradGuard no_grad;
    const at::Tensor rd = r.detach(), zd = z.detach();
    auto g = [&](const at::Tensor& t) { return rd * PolyZ(p, t) - zd * t; };
    const at::Tensor cap = at::full_like(rd, rho_cap);
    bracketed = (g(cap) < 0) & ~on_axis & at::isfinite(rd) & at::isfinite(zd);
    // Start at the root of the linearisation at 0, rho0 = a0 / m, when it is inside the bracket.
    at::Tensor start = p.a0 * rd / zd;
    start = at::where((zd > 0) & (start > 0) & (start < cap), start, cap);
    rho = at::where(bracketed, start, at::zeros_like(start));
    at::Tensor lo = at::zeros_like(rho), hi = cap.clone();
    at::Tensor step = at::zeros_like(rho);
    for (int iter = 0; iter < kMaxNewtonIterations; ++iter) {
      const at::Tensor value = g(rho);
      const at::Tensor slope = rd * PolyZPrime(p, rho) - zd;
      lo = at::where(value > 0, rho, lo);
      hi = at::where(value < 0, rho, hi);
      const at::Tensor newton = rho - value / slope;
      at::Tensor next = at::where((newton >= lo) & (newton <= hi), newton, 0.5 * (lo + hi));
      next = at::where((value == 0) | ~bracketed, rho, next);
      step = (next - rho).abs();
      rho = next;
      if ((iter + 1) % kConvergenceCheckEvery == 0 &&
          (step <= 1e-13 * (1.0 + rho)).all().item<bool>()) {
        break;
      }
    }
    converged = bracketed & (step <= 1e-9 * (1.0 + rho)) & (rho > 0);
  }

  // Implicit-function step: the value stays the converged root (plus a last Newton correction),
  // and d rho / d(X, Y, Z) = -dG/d(X, Y, Z) / G'(rho) without differentiating the iterations.
  const at::Tensor slope = (r.detach() * PolyZPrime(p, rho) - z.detach());
  const at::Tensor slope_safe = at::where(converged, slope, -at::ones_like(slope));
  const at::Tensor residual = r * PolyZ(p, rho) - z * rho;
  const at::Tensor rho_diff =
      at::where(converged, rho - residual / slope_safe, at::zeros_like(rho));
  const at::Tensor r_safe = at::where(on_axis, at::ones_like(r), r);
  const at::Tensor scale = rho_diff / r_safe;
  const at::Tensor x2 = scale * x, y2 = scale * y;
  const Eigen::Matrix2d a = StretchMatrix(p);
  const at::Tensor u = a(0, 0) * x2 + a(0, 1) * y2 + p.cx;
  const at::Tensor v = a(1, 0) * x2 + a(1, 1) * y2 + p.cy;

  Projection out;
  out.pixels = at::stack({u, v}, -1).to(points.scalar_type());
  out.depth = points.select(-1, 2);
  out.valid = (converged | (on_axis & (z > 0))) & at::isfinite(u) & at::isfinite(v);
  return out;
}

// ---------------------------------------------------------------------------------------------

at::Tensor PixelGrid(int64_t height, int64_t width, const at::TensorOptions& options) {
  const at::Tensor rows = at::arange(height, options);
  const at::Tensor cols = at::arange(width, options);
  const auto grids = at::meshgrid({rows, cols}, "ij");
  return at::stack({grids[1], grids[0]}, -1);
}

at::Tensor InImage(const at::Tensor& pixels, int64_t width, int64_t height, double border) {
  const at::Tensor u = pixels.select(-1, 0), v = pixels.select(-1, 1);
  return (u >= border) & (u <= static_cast<double>(width - 1) - border) & (v >= border) &
         (v <= static_cast<double>(height - 1) - border);
}

}  // namespace colon3r::geometry
