#include "pixel_terms.hpp"

#include <limits>

#include "colon3r/geometry/se3.hpp"
#include "colon3r/tensor/medians.hpp"

namespace colon3r::reliability::internal {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

// d/d(index) along `dim` of maps of size >= 3 there, with numpy.gradient's border handling.
at::Tensor Difference(const at::Tensor& values, int64_t dim) {
  const int64_t n = values.size(dim);
  const at::Tensor first = values.narrow(dim, 1, 1) - values.narrow(dim, 0, 1);
  const at::Tensor inner = (values.narrow(dim, 2, n - 2) - values.narrow(dim, 0, n - 2)) * 0.5;
  const at::Tensor last = values.narrow(dim, n - 1, 1) - values.narrow(dim, n - 2, 1);
  return at::cat({first, inner, last}, dim);
}

at::Tensor Dot(const at::Tensor& a, const at::Tensor& b) { return (a * b).sum(-1); }

}  // namespace

at::Tensor UnitWhere(const at::Tensor& mask, const at::Tensor& term) {
  return at::where(mask & at::isfinite(term), term.clamp(0.0, 1.0), at::zeros_like(term));
}

at::Tensor FrameMedian(const at::Tensor& maps, const at::Tensor& valid) {
  const at::Tensor values = at::where(valid & at::isfinite(maps), maps, at::full_like(maps, kNaN));
  return RowNanMedians(values.reshape({maps.size(0), -1}));  // at::nanmedian's values, one sort
}

at::Tensor SurfaceNormals(const at::Tensor& points) {
  const at::Tensor du = Difference(points, 2);  // along u (columns)
  const at::Tensor dv = Difference(points, 1);  // along v (rows)
  const at::Tensor ax = du.select(-1, 0), ay = du.select(-1, 1), az = du.select(-1, 2);
  const at::Tensor bx = dv.select(-1, 0), by = dv.select(-1, 1), bz = dv.select(-1, 2);
  const at::Tensor cross = at::stack({ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx}, -1);
  const at::Tensor length = Dot(cross, cross).sqrt().unsqueeze(-1);
  at::Tensor normals = at::where(length > 0, cross / length, at::full_like(cross, kNaN));
  const at::Tensor away = (Dot(normals, points) > 0).unsqueeze(-1);
  return at::where(away, -normals, normals);
}

at::Tensor VisibilityCosine(const at::Tensor& points, const at::Tensor& normals,
                            const at::Tensor& relative, const at::Tensor& src) {
  // Camera j's centre in camera i's frame: X_i = -R^T t for X_j = R X_i + t = 0.
  const at::Tensor r = relative.narrow(-1, 0, 3);
  const at::Tensor t = relative.narrow(-1, 3, 1);
  const at::Tensor centre = -at::matmul(r.transpose(-1, -2), t).squeeze(-1);  // [P,3]
  const at::Tensor ray = centre.unsqueeze(1).unsqueeze(1) - points.index_select(0, src);
  const at::Tensor length = Dot(ray, ray).sqrt();
  const at::Tensor cosine =
      Dot(normals.index_select(0, src), ray) / at::where(length > 0, length, at::ones_like(length));
  return at::where(length > 0, cosine, at::full_like(cosine, kNaN));
}

at::Tensor CycleError(const geometry::CrossViewTransfer& transfer, const at::Tensor& target_depth,
                      const at::Tensor& mask, const at::Tensor& extrinsics,
                      const geometry::CameraModel& camera) {
  const int64_t p = mask.size(0), h = mask.size(1), w = mask.size(2);
  const at::Tensor grid =
      geometry::PixelGrid(h, w, target_depth.options()).unsqueeze(0).expand({p, h, w, 2});
  // Masked-out rows get harmless stand-ins so no inf/NaN is computed where e is not used.
  const at::Tensor pixels_j = at::where(mask.unsqueeze(-1), transfer.pixels, grid);
  const at::Tensor depth_j = at::where(mask, target_depth, at::ones_like(target_depth));
  const at::Tensor& src = transfer.pairs.src;
  const at::Tensor& dst = transfer.pairs.dst;
  const at::Tensor points_j =
      camera.Unproject(pixels_j.reshape({p, h * w, 2}), depth_j.reshape({p, h * w}), dst);
  const at::Tensor back =
      geometry::RelativePose(extrinsics.index_select(0, dst), extrinsics.index_select(0, src));
  const geometry::Projection projection =
      camera.Project(geometry::TransformPoints(back, points_j), src);
  const at::Tensor delta = projection.pixels - grid.reshape({p, h * w, 2});
  const at::Tensor error = Dot(delta, delta).sqrt().reshape({p, h, w});
  const at::Tensor ok = mask & projection.valid.reshape({p, h, w}) & at::isfinite(error);
  return at::where(ok, error, at::full_like(error, kInf));
}

Result<PairPixelTerms> OperatorPairPixels(const PairPixelInputs& in,
                                          const ReliabilityOptions& options) {
  const geometry::CameraModel& camera = *in.camera;
  ASSIGN_OR_RETURN(const geometry::CrossViewTransfer transfer,
                   geometry::TransferAllPairs(in.depth, in.extrinsics, camera,
                                              static_cast<double>(options.border_px)));
  const at::Tensor& src = in.pairs.src;
  const at::Tensor& dst = in.pairs.dst;
  PairPixelTerms out;
  out.pixels = transfer.pixels;
  out.transferred_depth = transfer.depth;
  out.target_depth = geometry::SampleBilinear(in.depth.index_select(0, dst), transfer.pixels);
  geometry::CrossViewMaskOptions mask_options;
  mask_options.occlusion_ratio = options.occlusion_ratio;
  mask_options.specular_luminance = options.specular_luminance;
  mask_options.specular_saturation = options.specular_saturation;
  const at::Tensor m = geometry::CrossViewMask(transfer, out.target_depth, in.rgb, mask_options);
  out.mask = m;
  const at::Tensor& d_tilde = transfer.depth;

  const at::Tensor abs_error = (d_tilde - out.target_depth).abs();
  out.eta_dep = UnitWhere(m, at::exp(-abs_error / (options.eta_dep_rel * d_tilde)));

  out.cycle_error = CycleError(transfer, out.target_depth, m, in.extrinsics, camera);
  const double sigma = options.eta_cyc_sigma_px;
  out.eta_cyc = UnitWhere(m, at::exp(-out.cycle_error.pow(2) / (2.0 * sigma * sigma)));

  if (in.conf.defined()) {
    const int64_t s = in.conf.size(0);
    out.eta_conf = UnitWhere(
        m, (in.conf / (in.conf + in.conf_median.view({s, 1, 1}))).index_select(0, src));
  } else {
    out.eta_conf = m.to(in.depth.scalar_type());
  }
  out.eta_vis = UnitWhere(m, VisibilityCosine(in.points, in.normals, in.relative, src));

  const at::Tensor grey_j = geometry::SampleBilinear(in.grey.index_select(0, dst), transfer.pixels);
  out.eta_app =
      UnitWhere(m, at::exp(-(in.grey.index_select(0, src) - grey_j).abs() / options.eta_app_scale));

  out.w_pix = UnitWhere(
      m, (out.eta_conf * out.eta_dep * out.eta_cyc * out.eta_vis * out.eta_app).pow(1.0 / 5.0));
  out.consistent =
      m & (abs_error / d_tilde < options.geo_depth_rel) & (out.cycle_error < options.geo_fb_px);
  return out;
}

}  // namespace colon3r::reliability::internal
