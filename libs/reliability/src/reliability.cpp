#include "colon3r/reliability/reliability.hpp"

#include <c10/core/GradMode.h>

#include <cmath>
#include <limits>
#include <sstream>

#include "colon3r/geometry/depth.hpp"
#include "colon3r/geometry/se3.hpp"
#include "colon3r/tensor/upload.hpp"
#include "image_quality.hpp"
#include "pixel_terms.hpp"
#include "tensor_checks.hpp"

namespace colon3r::reliability {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

std::string Num(double value, int precision = 3) {
  std::ostringstream os;
  os.precision(precision);
  os << value;
  return os.str();
}

std::string Percent(double fraction) { return Num(100.0 * fraction) + "%"; }

void AppendReason(std::string* reasons, const std::string& reason) {
  if (!reasons->empty()) *reasons += "; ";
  *reasons += reason;
}

// Input checks of ComputeTeacherReliability; returns the camera to use (`owned` keeps a pinhole
// model built from intrinsics alive).
// With `bad_focal`, the intrinsics' focal lengths are not read but counted into it (0 with a
// camera model).
Result<const geometry::CameraModel*> CheckTeacherInputs(
    const std::string& where, const at::Tensor& images, const WindowGeometry& teacher,
    std::unique_ptr<geometry::PinholeCameras>* owned, at::Tensor* bad_focal) {
  const at::Tensor& depth = teacher.depth;
  if (!depth.defined() || depth.dim() != 3 || depth.size(0) < 2 || depth.size(1) < 3 ||
      depth.size(2) < 3) {
    return InvalidArgumentError(where + ": teacher depth has shape " +
                                internal::ShapeString(depth) +
                                ", expected [S,H,W] with S >= 2 frames and H, W >= 3 pixels");
  }
  const int64_t s = depth.size(0), h = depth.size(1), w = depth.size(2);
  RETURN_IF_ERROR(
      internal::CheckFloatTensor(where, depth, "teacher depth", depth.sizes(), "[S,H,W]", ""));
  const std::string from_depth = "(S,H,W from teacher depth)";
  RETURN_IF_ERROR(
      internal::CheckFloatTensor(where, images, "images", {s, 3, h, w}, "[S,3,H,W]", from_depth));
  if (teacher.depth_conf.defined()) {
    RETURN_IF_ERROR(internal::CheckFloatTensor(where, teacher.depth_conf, "teacher depth_conf",
                                               {s, h, w}, "[S,H,W]", from_depth));
  }
  RETURN_IF_ERROR(internal::CheckFloatTensor(where, teacher.extrinsics, "teacher extrinsics",
                                             {s, 3, 4}, "[S,3,4]", "(S from teacher depth)"));
  if (teacher.camera) {
    if (teacher.camera->width() != w || teacher.camera->height() != h) {
      return InvalidArgumentError(where + ": teacher camera '" + teacher.camera->Name() + "' is " +
                                  std::to_string(teacher.camera->width()) + "x" +
                                  std::to_string(teacher.camera->height()) +
                                  " pixels, teacher depth has shape " +
                                  internal::ShapeString(depth) + " (expected W x H to match)");
    }
    // Every pair reads the intrinsics of both of its frames (Unproject / Project per frame).
    const auto* pinhole = dynamic_cast<const geometry::PinholeCameras*>(teacher.camera.get());
    if (pinhole != nullptr && pinhole->intrinsics().size(0) != s) {
      return InvalidArgumentError(where + ": teacher camera '" + teacher.camera->Name() +
                                  "' has intrinsics of " +
                                  std::to_string(pinhole->intrinsics().size(0)) +
                                  " frames, expected S=" + std::to_string(s) +
                                  " (from teacher depth)");
    }
    if (bad_focal != nullptr) *bad_focal = at::zeros({}, depth.options().dtype(at::kLong));
    return teacher.camera.get();
  }
  if (!teacher.intrinsics.defined()) {
    return InvalidArgumentError(where +
                                ": teacher camera is null and teacher intrinsics is undefined, "
                                "expected a camera model or intrinsics [S,3,3]");
  }
  RETURN_IF_ERROR(internal::CheckFloatTensor(where, teacher.intrinsics, "teacher intrinsics",
                                             {s, 3, 3}, "[S,3,3]", "(S from teacher depth)"));
  at::Tensor k = teacher.intrinsics.detach().to(depth.options());
  auto pinhole = bad_focal != nullptr
                     ? geometry::PinholeCameras::CreateUnread(std::move(k), w, h, bad_focal)
                     : geometry::PinholeCameras::Create(std::move(k), w, h);
  if (!pinhole.ok()) return pinhole.status().WithContext(where + ": teacher");
  *owned = std::make_unique<geometry::PinholeCameras>(std::move(pinhole).value());
  return owned->get();
}

// The window's median valid teacher depth and what "every teacher output is finite and > 0"
// (C_geo) needs, on the device: float64 [4] = the median, then the depth, confidence and
// extrinsics entries non-finite or <= 0 (float64 holds the counts exactly, < 2^53).
at::Tensor WindowChecks(const at::Tensor& depth, const at::Tensor& depth_ok, const at::Tensor& conf,
                        const at::Tensor& extrinsics) {
  const at::Device device = depth_ok.device();
  const at::Tensor median =
      at::nanmedian(at::where(depth_ok, depth, at::full_like(depth, kNaN)).reshape({-1}));
  const at::Tensor bad_conf_count =
      conf.defined() ? (~(at::isfinite(conf) & (conf > 0))).sum().to(device)
                     : at::zeros({}, depth_ok.options().dtype(at::kLong));
  return at::stack({median.to(at::kDouble), (~depth_ok).sum().to(at::kDouble),
                    bad_conf_count.to(at::kDouble),
                    (~at::isfinite(extrinsics.to(device))).sum().to(at::kDouble)});
}

// The window fields of `out` from the host values of WindowChecks.
void ApplyWindowChecks(const double* v, TeacherReliability* out) {
  out->window_median_depth = v[0];
  std::string& reasons = out->teacher_invalid_reason;
  reasons.clear();
  const auto bad_depth = static_cast<int64_t>(v[1]), bad_conf = static_cast<int64_t>(v[2]);
  const auto bad_pose = static_cast<int64_t>(v[3]);
  if (bad_depth > 0) {
    AppendReason(&reasons, "teacher depth has " + std::to_string(bad_depth) + " of " +
                               std::to_string(out->frames * out->height * out->width) +
                               " values non-finite or non-positive");
  }
  if (bad_conf > 0) {
    AppendReason(&reasons, "teacher depth_conf has " + std::to_string(bad_conf) +
                               " values non-finite or non-positive");
  }
  if (bad_pose > 0) {
    AppendReason(&reasons,
                 "teacher extrinsics have " + std::to_string(bad_pose) + " non-finite entries");
  }
  out->teacher_valid = reasons.empty();
}

}  // namespace

NamedTensors TeacherReliability::NamedTerms() const {
  return {{"m", mask.to(w_pix.scalar_type())},
          {"eta_conf", eta_conf},
          {"eta_dep", eta_dep},
          {"eta_cyc", eta_cyc},
          {"eta_vis", eta_vis},
          {"eta_app", eta_app},
          {"w_pix", w_pix}};
}

NamedTensors Reliability::NamedTerms() const {
  NamedTensors terms = teacher.NamedTerms();
  terms.emplace_back("w", weights);
  return terms;
}

namespace {

// Both ComputeTeacherReliability*: the terms on the device and the checks [5] (bad focal lengths,
// then WindowChecks) for `pairs` on the depth's device; `defer_focal`: the focal lengths are
// counted, not read.
Result<TeacherReliabilityOnDevice> TeacherOnDevice(const std::string& where,
                                                   const at::Tensor& images,
                                                   const WindowGeometry& teacher,
                                                   const geometry::PairIndex& pairs,
                                                   const ReliabilityOptions& options,
                                                   bool defer_focal) {
  RETURN_IF_ERROR(options.Validate().WithContext(where));
  std::unique_ptr<geometry::PinholeCameras> owned_camera;
  at::Tensor bad_focal;
  ASSIGN_OR_RETURN(const geometry::CameraModel* camera,
                   CheckTeacherInputs(where, images, teacher, &owned_camera,
                                      defer_focal ? &bad_focal : nullptr));
  const int64_t frames = teacher.depth.size(0);
  if (!pairs.src.defined() || pairs.src.dim() != 1 || pairs.src.size(0) != frames * (frames - 1) ||
      !pairs.dst.defined() || pairs.dst.sizes() != pairs.src.sizes() ||
      pairs.src.device() != teacher.depth.device() || pairs.dst.device() != pairs.src.device()) {
    return InvalidArgumentError(where + ": pairs must be geometry::AllDirectedPairs(" +
                                std::to_string(frames) + ") on " +
                                teacher.depth.device().str() + " (the teacher depth's device)");
  }

  c10::NoGradGuard no_grad;
  const at::Tensor depth = teacher.depth.detach();
  const at::TensorOptions opts = depth.options();
  const int64_t s = depth.size(0), h = depth.size(1), w = depth.size(2);
  const at::Tensor extrinsics = teacher.extrinsics.detach().to(opts);
  const at::Tensor rgb = images.detach().to(opts);
  const at::Tensor conf =
      teacher.depth_conf.defined() ? teacher.depth_conf.detach().to(opts) : at::Tensor();

  TeacherReliabilityOnDevice result;
  TeacherReliability& out = result.teacher;
  out.frames = s;
  out.height = h;
  out.width = w;

  // ---- Pixel terms (Eq. 7, m, Eq. 11): one pass where it applies, else the operators ----
  internal::PairPixelInputs in;
  in.depth = depth;
  in.depth_ok = at::isfinite(depth) & (depth > 0);
  in.conf = conf;
  if (conf.defined()) in.conf_median = internal::FrameMedian(conf, conf > 0);
  in.rgb = rgb;
  in.grey = internal::Luminance(rgb);
  in.extrinsics = extrinsics;
  in.points = geometry::DepthToCameraPoints(
      at::where(in.depth_ok, depth, at::full_like(depth, kNaN)), *camera);  // [S,H,W,3]
  in.normals = internal::SurfaceNormals(in.points);
  in.pairs = pairs;
  in.relative = geometry::RelativePose(extrinsics.index_select(0, in.pairs.src),
                                       extrinsics.index_select(0, in.pairs.dst));
  in.camera = camera;
  auto terms = internal::FusedPairPixelsApply(in) ? internal::FusedPairPixels(in, options)
                                                  : internal::OperatorPairPixels(in, options);
  if (!terms.ok()) return terms.status().WithContext(where);
  const at::Tensor& m = terms->mask;
  const at::Tensor& depth_ok = in.depth_ok;
  const at::Tensor& grey = in.grey;
  const at::Tensor& relative = in.relative;
  const at::Tensor& src = in.pairs.src;
  out.eta_conf = terms->eta_conf;
  out.eta_dep = terms->eta_dep;
  out.eta_cyc = terms->eta_cyc;
  out.eta_vis = terms->eta_vis;
  out.eta_app = terms->eta_app;
  out.w_pix = terms->w_pix;
  out.cycle_error = terms->cycle_error;

  // ---- Pair terms (Eq. 10) ----
  const int64_t p = src.size(0);
  out.coverage = m.to(opts.dtype()).mean({1, 2});
  const at::Tensor pose_finite = at::isfinite(relative).reshape({p, -1}).all(1);
  out.h_pair = (out.coverage >= options.min_pair_coverage) & pose_finite;
  out.rho_sup = (out.coverage / options.full_coverage).clamp_max(1.0);
  const at::Tensor t = relative.select(-1, 3);
  out.translation = (t * t).sum(-1).sqrt();
  out.rotation_deg = geometry::RotationAngles(relative.narrow(-1, 0, 3)) * (180.0 / kPi);
  out.median_depth = internal::FrameMedian(depth, depth_ok);
  const at::Tensor all_pairs =
      at::ones({p}, at::TensorOptions().dtype(at::kBool).device(opts.device()));
  out.rho_mot = internal::UnitWhere(
      all_pairs, at::exp(-(out.translation / out.median_depth.index_select(0, src)) /
                         options.motion_translation_scale) *
                     at::exp(-out.rotation_deg / options.motion_rotation_deg));
  const at::Tensor& consistent = terms->consistent;
  const at::Tensor valid_count = m.sum({1, 2}).to(opts.dtype());
  out.rho_geo = internal::UnitWhere(
      valid_count > 0, consistent.sum({1, 2}).to(opts.dtype()) / valid_count.clamp_min(1.0));
  out.w_pair = internal::UnitWhere(
      out.h_pair, options.beta + (1.0 - options.beta) *
                                     (out.rho_sup * out.rho_mot * out.rho_geo).pow(1.0 / 3.0));

  // ---- Frame and window terms ----
  const internal::ImageQuality quality = internal::ComputeImageQuality(grey, options);
  out.exposed_fraction = quality.exposed_fraction;
  out.laplacian_variance = quality.laplacian_variance;
  out.c_img = quality.c_img;
  const at::Tensor focal_check = defer_focal ? bad_focal.to(at::kDouble).view({1})
                                             : at::zeros({1}, opts.dtype(at::kDouble));
  result.checks = at::cat({focal_check, WindowChecks(depth, depth_ok, conf, extrinsics)});

  out.pixels = terms->pixels;
  out.transferred_depth = terms->transferred_depth;
  out.target_depth = terms->target_depth;
  out.mask = m;
  out.pairs = in.pairs;
  return result;
}

}  // namespace

Result<TeacherReliability> ComputeTeacherReliability(const at::Tensor& images,
                                                     const WindowGeometry& teacher,
                                                     const ReliabilityOptions& options) {
  const std::string where = "ComputeTeacherReliability";
  const at::Tensor& depth = teacher.depth;
  geometry::PairIndex pairs;
  if (depth.defined() && depth.dim() == 3 && depth.size(0) >= 2) {
    pairs = geometry::AllDirectedPairs(depth.size(0));
    pairs.src = UploadAsync(pairs.src, depth.device());
    pairs.dst = UploadAsync(pairs.dst, depth.device());
  }
  ASSIGN_OR_RETURN(TeacherReliabilityOnDevice on_device,
                   TeacherOnDevice(where, images, teacher, pairs, options, /*defer_focal=*/false));
  const at::Tensor checks = on_device.checks.cpu();
  ApplyWindowChecks(checks.data_ptr<double>() + 1, &on_device.teacher);
  return std::move(on_device.teacher);
}

Result<TeacherReliabilityOnDevice> ComputeTeacherReliabilityOnDevice(
    const at::Tensor& images, const WindowGeometry& teacher, const geometry::PairIndex& pairs,
    const ReliabilityOptions& options) {
  return TeacherOnDevice("ComputeTeacherReliabilityOnDevice", images, teacher, pairs, options,
                         /*defer_focal=*/true);
}

Status FinishTeacherReliability(const std::vector<double>& checks, TeacherReliability* teacher) {
  if (checks.size() != 5) {
    return InvalidArgumentError("FinishTeacherReliability: " + std::to_string(checks.size()) +
                                " checks, expected 5 (TeacherReliabilityOnDevice::checks)");
  }
  if (checks[0] != 0) {
    return InvalidArgumentError("ComputeTeacherReliabilityOnDevice: teacher intrinsics have " +
                                std::to_string(static_cast<int64_t>(checks[0])) +
                                " focal lengths non-finite or <= 0, expected every fx, fy > 0");
  }
  ApplyWindowChecks(checks.data() + 1, teacher);
  return OkStatus();
}

Result<DeviceCombination> CombineOnDevice(const TeacherReliability& teacher,
                                          const at::Tensor& student_depth,
                                          const ReliabilityOptions& options) {
  const std::string where = "CombineWithStudent";
  RETURN_IF_ERROR(options.Validate().WithContext(where));
  if (teacher.frames < 2 || !teacher.w_pix.defined() || !teacher.w_pair.defined() ||
      !teacher.c_img.defined() || !teacher.h_pair.defined() ||
      !teacher.exposed_fraction.defined() || !teacher.laplacian_variance.defined()) {
    return InvalidArgumentError(where +
                                ": teacher reliability is empty, expected the result of "
                                "ComputeTeacherReliability");
  }
  const int64_t s = teacher.frames, h = teacher.height, w = teacher.width;
  RETURN_IF_ERROR(internal::CheckFloatTensor(where, student_depth, "student_depth", {s, h, w},
                                             "[S,H,W]", "(like the teacher depth)"));
  c10::NoGradGuard no_grad;
  const at::TensorOptions opts = teacher.w_pix.options();
  const at::TensorOptions f64 = opts.dtype(at::kDouble);
  const at::Tensor depth = student_depth.detach().to(opts);
  const at::Tensor depth_ok = at::isfinite(depth) & (depth > 0);
  const int64_t p = teacher.h_pair.size(0);

  const at::Tensor c_img = teacher.c_img.all();
  const at::Tensor passing = teacher.h_pair.sum();
  const at::Tensor bad_student = (~depth_ok).sum();
  const at::Tensor student_median =
      at::nanmedian(at::where(depth_ok, depth, at::full_like(depth, kNaN)).reshape({-1}));
  // The host logic of FinishCombination, on the device (NaN compares false there as here).
  const at::Tensor enough_pairs =
      p > 0 ? passing.to(at::kDouble) / static_cast<double>(p) >= options.min_geo_pair_fraction
            : at::full({}, 0.0 >= options.min_geo_pair_fraction, opts.dtype(at::kBool));
  const at::Tensor rho = student_median.to(at::kDouble) / teacher.window_median_depth;
  const at::Tensor w_seq = c_img & (bad_student == 0) & enough_pairs &
                           (rho >= options.rho_min) & (rho <= options.rho_max);
  DeviceCombination out;
  out.w_seq = teacher.teacher_valid ? w_seq.to(opts.dtype()) : at::zeros({}, opts);
  out.weights = teacher.w_pix * teacher.w_pair.view({p, 1, 1}) * out.w_seq;
  out.stats = at::cat({at::stack({c_img.to(f64), passing.to(f64), bad_student.to(f64),
                                  student_median.to(f64), out.weights.mean().to(f64)}),
                       teacher.c_img.to(f64), teacher.exposed_fraction.to(f64),
                       teacher.laplacian_variance.to(f64)});
  return out;
}

namespace {

// Why C_img failed, per frame that fails it: `per_frame` is DeviceCombination::stats past its
// first 5 (C_img [S], the exposed fraction [S], the Laplacian variance [S]).
void AppendFrameReasons(const double* per_frame, int64_t s, const ReliabilityOptions& options,
                        std::string* reasons) {
  for (int64_t i = 0; i < s; ++i) {
    if (per_frame[i] != 0) continue;
    const double fraction = per_frame[s + i];
    const double var = per_frame[2 * s + i];
    std::string detail;
    if (!(fraction >= options.image_min_valid_fraction)) {
      detail = Percent(fraction) + " of pixels with luminance in [" +
               Num(options.image_luminance_min) + ", " + Num(options.image_luminance_max) +
               "] < " + Percent(options.image_min_valid_fraction);
    }
    if (!(var > options.image_min_laplacian_var)) {
      detail += std::string(detail.empty() ? "" : ", ") + "Laplacian variance " + Num(var) +
                " <= " + Num(options.image_min_laplacian_var);
    }
    AppendReason(reasons, "blank or blurred frame " + std::to_string(i) + " (" + detail + ")");
  }
}

}  // namespace

Result<Reliability> FinishCombination(const TeacherReliability& teacher,
                                      const DeviceCombination& combination,
                                      const std::vector<double>& stats,
                                      const ReliabilityOptions& options) {
  const int64_t s = teacher.frames;
  if (static_cast<int64_t>(stats.size()) != 5 + 3 * s) {
    return InvalidArgumentError("FinishCombination: " + std::to_string(stats.size()) +
                                " statistics, expected 5 + 3 x " + std::to_string(s) +
                                " (DeviceCombination::stats)");
  }
  Reliability out;
  out.teacher = teacher;
  std::string reasons;

  // C_img (every frame).
  out.c_img = stats[0] != 0;
  if (!out.c_img) AppendFrameReasons(stats.data() + 5, s, options, &reasons);

  // C_geo.
  const int64_t p = teacher.h_pair.size(0);
  const auto passing = static_cast<int64_t>(stats[1]);
  out.pair_pass_fraction = p > 0 ? static_cast<double>(passing) / static_cast<double>(p) : 0.0;
  const auto bad_student = static_cast<int64_t>(stats[2]);
  if (!teacher.teacher_valid) AppendReason(&reasons, teacher.teacher_invalid_reason);
  if (bad_student > 0) {
    AppendReason(&reasons, "student depth has " + std::to_string(bad_student) + " of " +
                               std::to_string(s * teacher.height * teacher.width) +
                               " values non-finite or non-positive");
  }
  const bool enough_pairs = out.pair_pass_fraction >= options.min_geo_pair_fraction;
  if (!enough_pairs) {
    AppendReason(&reasons, "only " + std::to_string(passing) + " of " + std::to_string(p) +
                               " pairs pass h_pair (coverage >= " + Num(options.min_pair_coverage) +
                               ", finite relative pose), " +
                               Percent(options.min_geo_pair_fraction) + " required");
  }
  out.c_geo = teacher.teacher_valid && bad_student == 0 && enough_pairs;

  // Scale ratio rho_n (Eq. 9).
  const double student_median = stats[3];
  out.rho_n = student_median / teacher.window_median_depth;
  const bool scale_ok = out.rho_n >= options.rho_min && out.rho_n <= options.rho_max;
  if (!scale_ok) {
    AppendReason(&reasons, std::isfinite(out.rho_n)
                               ? "scale ratio " + Num(out.rho_n) + " outside [" +
                                     Num(options.rho_min) + ", " + Num(options.rho_max) + "]"
                               : std::string("scale ratio undefined (student median ") +
                                     Num(student_median) + ", teacher median " +
                                     Num(teacher.window_median_depth) + ")");
  }

  out.w_seq = out.c_img && out.c_geo && scale_ok;
  out.reason = out.w_seq ? std::string() : reasons;
  out.weights = combination.weights;
  out.mean_weight = stats[4];
  return out;
}

Result<Reliability> CombineWithStudent(const TeacherReliability& teacher,
                                       const at::Tensor& student_depth,
                                       const ReliabilityOptions& options) {
  ASSIGN_OR_RETURN(const DeviceCombination combination,
                   CombineOnDevice(teacher, student_depth, options));
  const at::Tensor host = combination.stats.cpu();
  const double* v = host.data_ptr<double>();
  return FinishCombination(teacher, combination, std::vector<double>(v, v + host.numel()),
                           options);
}

}  // namespace colon3r::reliability
