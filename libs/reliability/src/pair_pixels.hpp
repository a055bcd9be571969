#pragma once

// The per-pair pixel terms of METHOD.md §5 (the transfer of Eq. 7, the mask m and the terms of
// Eq. 11, the consistency count of rho_geo) in one pass, for pinhole cameras: one call of
// PairPixel computes everything of one pixel u of view i for one pair (i, j). The operator path
// (reliability.cpp, every camera model) makes ~600 LibTorch operators of it, each a pass over
// [P,H,W] tensors: ~17 GB of memory traffic for a window of 8 frames of 518 x 518 (56 pairs);
// this reads each input once and writes each output once (~0.7 GB).
//
// The same function is the body of the CPU loop (pair_pixels.cpp, at::parallel_for) and of the
// CUDA kernel (pair_pixels_cuda.cu): the CPU tests check it against the operator path in CI,
// the GPU test checks the kernel against both. Arithmetic follows the operator path's formulas
// term by term (the same divisions, the same safe stand-ins for masked-out pixels), so the two
// agree to rounding; where rounding decides a comparison (a pixel on the border, at the
// occlusion ratio) the mask may differ on such a tie.
//
// No torch header: the caller checks shapes and passes contiguous buffers.

#include <cmath>
#include <cstdint>

#if defined(__CUDACC__)
#define COLON3R_HOST_DEVICE __host__ __device__ __forceinline__
#else
#define COLON3R_HOST_DEVICE inline
#endif

namespace colon3r::reliability::internal {

template <typename T>
struct PairPixelArgs {
  int64_t frames = 0, height = 0, width = 0, pairs = 0;

  // ---- Inputs (contiguous, row-major) ----
  const T* depth = nullptr;        // [S,H,W] teacher depth (valid: finite and > 0)
  const T* conf = nullptr;         // [S,H,W] depth confidence, or nullptr (eta_conf = m)
  const T* conf_median = nullptr;  // [S] median confidence of each frame (with conf)
  const T* grey = nullptr;         // [S,H,W] luminance
  const bool* specular = nullptr;  // [S,H,W] specular pixels, or nullptr (no images)
  const T* normals = nullptr;      // [S,H,W,3] unit surface normals of each frame (NaN: none)
  const T* intrinsics = nullptr;   // [S,4] (fx, fy, cx, cy) of each frame
  const int64_t* src = nullptr;    // [P] frame i of each pair
  const int64_t* dst = nullptr;    // [P] frame j of each pair
  const T* forward = nullptr;      // [P,3,4] T_j T_i^-1 (rotation | translation)
  const T* back = nullptr;         // [P,3,4] T_i T_j^-1
  const T* centre = nullptr;       // [P,3] camera j's centre in camera i's frame

  // ---- Options (ReliabilityOptions) ----
  T border = 1, occlusion_ratio = 1.1, eta_dep_rel = 0.05, eta_cyc_sigma = 1, eta_app_scale = 0.1;
  T geo_depth_rel = 0.1, geo_fb_px = 2;

  // ---- Outputs ([P,H,W] unless said; contiguous) ----
  T* pixels = nullptr;  // [P,H,W,2] u'
  T* transferred_depth = nullptr;
  T* target_depth = nullptr;
  bool* mask = nullptr;
  T* eta_conf = nullptr;
  T* eta_dep = nullptr;
  T* eta_cyc = nullptr;
  T* eta_vis = nullptr;
  T* eta_app = nullptr;
  T* w_pix = nullptr;
  T* cycle_error = nullptr;
  bool* consistent = nullptr;  // m, relative depth error < geo_depth_rel, cycle error < geo_fb_px
};

namespace pair_pixels {

template <typename T>
COLON3R_HOST_DEVICE bool Finite(T x) {
  return std::isfinite(x);
}

// UnitWhere of pixel_terms.hpp: the term clamped to [0,1] where m and finite, else 0.
template <typename T>
COLON3R_HOST_DEVICE T Unit(bool m, T term) {
  if (!m || !Finite(term)) return T(0);
  return term < T(0) ? T(0) : (term > T(1) ? T(1) : term);
}

// geometry::SampleBilinear at one pixel: grid_sampler_2d, bilinear, zero padding,
// align_corners = true, a non-finite coordinate sent far outside.
template <typename T>
COLON3R_HOST_DEVICE T Sample(const T* map, int64_t h, int64_t w, T u, T v) {
  const T far = T(-1e6);
  const T gx = (Finite(u) ? u : far) * T(2.0 / static_cast<double>(w - 1)) - T(1);
  const T gy = (Finite(v) ? v : far) * T(2.0 / static_cast<double>(h - 1)) - T(1);
  const T x = ((gx + T(1)) / T(2)) * static_cast<T>(w - 1);
  const T y = ((gy + T(1)) / T(2)) * static_cast<T>(h - 1);
  const T x0 = std::floor(x), y0 = std::floor(y);
  const T x1 = x0 + T(1), y1 = y0 + T(1);
  const T corner_x[2] = {x0, x1}, corner_y[2] = {y0, y1};
  const T weight_x[2] = {x1 - x, x - x0}, weight_y[2] = {y1 - y, y - y0};
  T out = T(0);
  for (int b = 0; b < 2; ++b) {
    for (int a = 0; a < 2; ++a) {
      const T cx = corner_x[a], cy = corner_y[b];
      if (cx < T(0) || cy < T(0) || cx > static_cast<T>(w - 1) || cy > static_cast<T>(h - 1)) {
        continue;
      }
      const int64_t index = static_cast<int64_t>(cy) * w + static_cast<int64_t>(cx);
      out += map[index] * (weight_x[a] * weight_y[b]);
    }
  }
  return out;
}

// X = K^-1 [u; v; 1] d of PinholeCameras::Unproject.
template <typename T>
COLON3R_HOST_DEVICE void Unproject(const T* k, T u, T v, T d, T* x) {
  x[0] = (u - k[2]) / k[0] * d;
  x[1] = (v - k[3]) / k[1] * d;
  x[2] = d;
}

// R X + t of TransformPoints, pose [3,4] row-major.
template <typename T>
COLON3R_HOST_DEVICE void Transform(const T* pose, const T* x, T* y) {
  for (int r = 0; r < 3; ++r) {
    y[r] = x[0] * pose[4 * r] + x[1] * pose[4 * r + 1] + x[2] * pose[4 * r + 2] + pose[4 * r + 3];
  }
}

// PinholeCameras::Project: pixel, depth z and valid (in front, finite pixel).
template <typename T>
COLON3R_HOST_DEVICE bool Project(const T* k, const T* x, T* u, T* v) {
  const bool in_front = x[2] > T(0);
  const T z = in_front ? x[2] : T(1);
  *u = k[0] * x[0] / z + k[2];
  *v = k[1] * x[1] / z + k[3];
  return in_front && Finite(*u) && Finite(*v);
}

// The transfer of pixel (u, v) of view i with depth d into view j (Eq. 7,
// geometry::TransferAllPairs): u', its depth z in j, and whether it is valid (a positive finite
// depth, in front of j, inside j's image less the border).
template <typename T>
struct Transferred {
  T u = 0, v = 0, z = 0;
  bool depth_ok = false, valid = false;
};

template <typename T>
COLON3R_HOST_DEVICE Transferred<T> TransferPixel(const PairPixelArgs<T>& a, int64_t pair,
                                                 const T* k_i, const T* k_j, T u, T v, T d) {
  Transferred<T> t;
  t.depth_ok = Finite(d) && d > T(0);
  T x_i[3], x_j[3];
  Unproject(k_i, u, v, t.depth_ok ? d : T(1), x_i);
  Transform(a.forward + 12 * pair, x_i, x_j);
  const bool projected = Project(k_j, x_j, &t.u, &t.v);
  t.z = x_j[2];
  const bool in_image = t.u >= a.border && t.u <= static_cast<T>(a.width - 1) - a.border &&
                        t.v >= a.border && t.v <= static_cast<T>(a.height - 1) - a.border;
  t.valid = t.depth_ok && projected && t.z > T(0) && in_image;
  return t;
}

// Whether pixel at_i of view i or the pixel of view j nearest to (u_j, v_j) (clamped into the
// image) is specular: the specular part of geometry::CrossViewMask.
template <typename T>
COLON3R_HOST_DEVICE bool EitherSpecular(const PairPixelArgs<T>& a, int64_t at_i, int64_t j, T u_j,
                                        T v_j) {
  const T uc = std::rint(Finite(u_j) ? u_j : T(0)), vc = std::rint(Finite(v_j) ? v_j : T(0));
  const T w1 = static_cast<T>(a.width - 1), h1 = static_cast<T>(a.height - 1);
  const int64_t cu = static_cast<int64_t>(uc < T(0) ? T(0) : (uc > w1 ? w1 : uc));
  const int64_t cv = static_cast<int64_t>(vc < T(0) ? T(0) : (vc > h1 ? h1 : vc));
  return a.specular[at_i] || a.specular[j * a.height * a.width + cv * a.width + cu];
}

// The forward-backward cycle error e of internal::CycleError: u' with j's depth there sent back
// into i, its distance to u; +inf where m is false or the way back fails (masked-out pixels
// take stand-ins so that nothing is computed on garbage).
template <typename T>
COLON3R_HOST_DEVICE T CycleError(const PairPixelArgs<T>& a, int64_t pair, const T* k_i,
                                 const T* k_j, T u, T v, bool m, T u_j, T v_j, T d_j) {
  T x_back_j[3], x_back_i[3];
  Unproject(k_j, m ? u_j : u, m ? v_j : v, m ? d_j : T(1), x_back_j);
  Transform(a.back + 12 * pair, x_back_j, x_back_i);
  T u_back, v_back;
  const bool back_ok = Project(k_i, x_back_i, &u_back, &v_back);
  const T du = u_back - u, dv = v_back - v;
  const T error = std::sqrt(du * du + dv * dv);
  return m && back_ok && Finite(error) ? error : static_cast<T>(INFINITY);
}

// eta_vis before clamping: the cosine between the normal at u and the ray from u's 3-D point to
// camera j's centre (NaN without a valid depth or normal).
template <typename T>
COLON3R_HOST_DEVICE T VisibilityCosine(const PairPixelArgs<T>& a, int64_t pair, const T* k_i,
                                       int64_t at_i, T u, T v, T d, bool depth_ok) {
  const T nan = static_cast<T>(NAN);  // the macro: numeric_limits is host-only in CUDA
  T point[3];
  Unproject(k_i, u, v, depth_ok ? d : nan, point);
  const T* centre = a.centre + 3 * pair;
  const T* normal = a.normals + 3 * at_i;
  const T ray[3] = {centre[0] - point[0], centre[1] - point[1], centre[2] - point[2]};
  const T length = std::sqrt(ray[0] * ray[0] + ray[1] * ray[1] + ray[2] * ray[2]);
  return length > T(0) ? (normal[0] * ray[0] + normal[1] * ray[1] + normal[2] * ray[2]) / length
                       : nan;
}

}  // namespace pair_pixels

// Every output of pixel `index` (pair-major: index = pair * H * W + row * W + column).
template <typename T>
COLON3R_HOST_DEVICE void PairPixel(const PairPixelArgs<T>& a, int64_t index) {
  using namespace pair_pixels;  // NOLINT(build/namespaces): this header's own helpers
  const int64_t hw = a.height * a.width;
  const int64_t pair = index / hw;
  const int64_t pixel = index - pair * hw;
  const int64_t row = pixel / a.width;
  const T u = static_cast<T>(pixel - row * a.width), v = static_cast<T>(row);
  const int64_t i = a.src[pair], j = a.dst[pair];
  const T* k_i = a.intrinsics + 4 * i;
  const T* k_j = a.intrinsics + 4 * j;
  const int64_t at_i = i * hw + pixel;
  const T d = a.depth[at_i];
  const Transferred<T> t = TransferPixel(a, pair, k_i, k_j, u, v, d);

  // Mask m (geometry::CrossViewMask): valid, j's depth there positive, not occluded, not specular.
  const T d_j = Sample(a.depth + j * hw, a.height, a.width, t.u, t.v);
  bool m = t.valid && Finite(d_j) && d_j > T(0) && !(t.z > a.occlusion_ratio * d_j);
  if (a.specular != nullptr) m = m && !EitherSpecular(a, at_i, j, t.u, t.v);

  // The terms of Eq. 11, each Unit (clamped to [0,1] inside m, 0 outside).
  const T abs_error = std::fabs(t.z - d_j);
  const T eta_dep = Unit(m, std::exp(-abs_error / (a.eta_dep_rel * t.z)));
  const T error = CycleError(a, pair, k_i, k_j, u, v, m, t.u, t.v, d_j);
  const T sigma = a.eta_cyc_sigma;
  const T eta_cyc = Unit(m, std::exp(-(error * error) / (T(2) * sigma * sigma)));
  T eta_conf = m ? T(1) : T(0);
  if (a.conf != nullptr) {
    const T c = a.conf[at_i];
    eta_conf = Unit(m, c / (c + a.conf_median[i]));
  }
  const T eta_vis = Unit(m, VisibilityCosine(a, pair, k_i, at_i, u, v, d, t.depth_ok));
  const T grey_j = Sample(a.grey + j * hw, a.height, a.width, t.u, t.v);
  const T eta_app = Unit(m, std::exp(-std::fabs(a.grey[at_i] - grey_j) / a.eta_app_scale));
  const T w_pix =
      Unit(m, std::pow(eta_conf * eta_dep * eta_cyc * eta_vis * eta_app, T(1.0 / 5.0)));

  a.pixels[2 * index] = t.u;
  a.pixels[2 * index + 1] = t.v;
  a.transferred_depth[index] = t.z;
  a.target_depth[index] = d_j;
  a.mask[index] = m;
  a.eta_conf[index] = eta_conf;
  a.eta_dep[index] = eta_dep;
  a.eta_cyc[index] = eta_cyc;
  a.eta_vis[index] = eta_vis;
  a.eta_app[index] = eta_app;
  a.w_pix[index] = w_pix;
  a.cycle_error[index] = error;
  a.consistent[index] = m && abs_error / t.z < a.geo_depth_rel && error < a.geo_fb_px;
}

// ---- The CUDA kernel (pair_pixels_cuda.cu, CUDA builds only) ----
// One thread per (pair, pixel) of a.pairs x H x W; every pointer on the GPU of the current
// device. Launches on `stream` (a cudaStream_t) and returns the cudaError_t of the launch as an
// int (0 = success).
int LaunchPairPixels(const PairPixelArgs<float>& a, void* stream);
int LaunchPairPixels(const PairPixelArgs<double>& a, void* stream);
// cudaGetErrorString of such a code.
const char* PairPixelsErrorName(int code);

}  // namespace colon3r::reliability::internal
