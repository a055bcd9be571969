#include "colon3r/adaptation/records.hpp"

#include <c10/util/Exception.h>

#include "colon3r/core/safetensors.hpp"

namespace colon3r::adaptation {
namespace {

// The tensor `name` of `tensors`, of `dtype` and `shape`; InvalidArgument naming the field.
Result<at::Tensor> Take(const TensorList& tensors, const std::string& name, at::ScalarType dtype,
                        std::vector<int64_t> shape) {
  for (const auto& [key, t] : tensors) {
    if (key != name) continue;
    if (!t.defined()) return InvalidArgumentError("field tensors[" + name + "]: undefined");
    if (t.scalar_type() != dtype || t.sizes() != at::IntArrayRef(shape)) {
      return InvalidArgumentError("field tensors[" + name + "]: expected " +
                                  std::string(c10::toString(dtype)) + " " + ShapeString(shape) +
                                  ", got " + std::string(c10::toString(t.scalar_type())) + " " +
                                  ShapeString(t.sizes().vec()));
    }
    return t;
  }
  return InvalidArgumentError("field tensors[" + name + "]: missing");
}

// The count of `bad` entries as "N of M" for an error naming `field`, or OK when none.
Status NoneBad(const std::string& field, const at::Tensor& bad, const std::string& expected) {
  const int64_t n = bad.sum().item<int64_t>();
  if (n == 0) return OkStatus();
  return InvalidArgumentError("field tensors[" + field + "]: " + std::to_string(n) + " of " +
                              std::to_string(bad.numel()) + " values break " + expected);
}

}  // namespace

TensorList TeacherPrediction::ToTensors() const {
  return {{"depth", depth},
          {"depth_conf", depth_conf},
          {"extrinsics", extrinsics},
          {"intrinsics", intrinsics}};
}

Result<TeacherPrediction> TeacherPrediction::FromTensors(const TensorList& tensors, int64_t s,
                                                         int64_t h, int64_t w) {
  TeacherPrediction p;
  ASSIGN_OR_RETURN(p.depth, Take(tensors, "depth", at::kFloat, {s, h, w}));
  ASSIGN_OR_RETURN(p.depth_conf, Take(tensors, "depth_conf", at::kFloat, {s, h, w}));
  ASSIGN_OR_RETURN(p.extrinsics, Take(tensors, "extrinsics", at::kFloat, {s, 3, 4}));
  ASSIGN_OR_RETURN(p.intrinsics, Take(tensors, "intrinsics", at::kFloat, {s, 3, 3}));
  return p;
}

ReliabilityMap ReliabilityMap::FromTeacher(const reliability::TeacherReliability& t) {
  ReliabilityMap m;
  m.frames = t.frames;
  m.height = t.height;
  m.width = t.width;
  m.usable = true;
  m.teacher_valid = t.teacher_valid;
  m.teacher_invalid_reason = t.teacher_invalid_reason;
  m.window_median_depth = t.window_median_depth;
  m.pairs = t.pairs;
  m.pixels = t.pixels;
  m.transferred_depth = t.transferred_depth;
  m.mask = t.mask;
  m.w_pix = t.w_pix;
  m.w_pair = t.w_pair;
  m.h_pair = t.h_pair;
  m.c_img = t.c_img;
  m.exposed_fraction = t.exposed_fraction;
  m.laplacian_variance = t.laplacian_variance;
  return m;
}

reliability::TeacherReliability ReliabilityMap::ToTeacher() const {
  reliability::TeacherReliability t;
  t.frames = frames;
  t.height = height;
  t.width = width;
  t.teacher_valid = teacher_valid;
  t.teacher_invalid_reason = teacher_invalid_reason;
  t.window_median_depth = window_median_depth;
  t.pairs = pairs;
  t.pixels = pixels;
  t.transferred_depth = transferred_depth;
  t.mask = mask;
  t.w_pix = w_pix;
  t.w_pair = w_pair;
  t.h_pair = h_pair;
  t.c_img = c_img;
  t.exposed_fraction = exposed_fraction;
  t.laplacian_variance = laplacian_variance;
  return t;
}

TensorList ReliabilityMap::ToTensors() const {
  if (!usable) return {};
  return {{"pairs_src", pairs.src},
          {"pairs_dst", pairs.dst},
          {"pixels", pixels},
          {"transferred_depth", transferred_depth},
          {"mask", mask},
          {"w_pix", w_pix},
          {"w_pair", w_pair},
          {"h_pair", h_pair},
          {"c_img", c_img},
          {"exposed_fraction", exposed_fraction},
          {"laplacian_variance", laplacian_variance}};
}

Status ReliabilityMap::SetTensors(const TensorList& tensors) {
  if (!usable) {
    if (!tensors.empty()) return InvalidArgumentError("field tensors: an unusable map has none");
    return OkStatus();
  }
  const int64_t s = frames, h = height, w = width, p = s * (s - 1);
  if (s < 2 || h < 1 || w < 1) {
    return InvalidArgumentError("field frames/height/width: expected S >= 2, H, W >= 1, got " +
                                std::to_string(s) + "x" + std::to_string(h) + "x" +
                                std::to_string(w));
  }
  ASSIGN_OR_RETURN(pairs.src, Take(tensors, "pairs_src", at::kLong, {p}));
  ASSIGN_OR_RETURN(pairs.dst, Take(tensors, "pairs_dst", at::kLong, {p}));
  ASSIGN_OR_RETURN(pixels, Take(tensors, "pixels", at::kFloat, {p, h, w, 2}));
  ASSIGN_OR_RETURN(transferred_depth, Take(tensors, "transferred_depth", at::kFloat, {p, h, w}));
  ASSIGN_OR_RETURN(mask, Take(tensors, "mask", at::kBool, {p, h, w}));
  ASSIGN_OR_RETURN(w_pix, Take(tensors, "w_pix", at::kFloat, {p, h, w}));
  ASSIGN_OR_RETURN(w_pair, Take(tensors, "w_pair", at::kFloat, {p}));
  ASSIGN_OR_RETURN(h_pair, Take(tensors, "h_pair", at::kBool, {p}));
  ASSIGN_OR_RETURN(c_img, Take(tensors, "c_img", at::kBool, {s}));
  ASSIGN_OR_RETURN(exposed_fraction, Take(tensors, "exposed_fraction", at::kFloat, {s}));
  ASSIGN_OR_RETURN(laplacian_variance, Take(tensors, "laplacian_variance", at::kFloat, {s}));
  return CheckValues();
}

Status ReliabilityMap::CheckValues() const {
  if (!usable) return OkStatus();  // no tensors
  const auto in_range = [&](const at::Tensor& t) { return (t < 0) | (t >= frames); };
  RETURN_IF_ERROR(NoneBad("pairs_src", in_range(pairs.src), "0 <= src < frames"));
  RETURN_IF_ERROR(NoneBad("pairs_dst", in_range(pairs.dst) | (pairs.dst == pairs.src),
                          "0 <= dst < frames, dst != src"));
  RETURN_IF_ERROR(NoneBad("w_pix", ~at::isfinite(w_pix) | (w_pix < 0), "finite and >= 0"));
  RETURN_IF_ERROR(NoneBad("w_pair", ~at::isfinite(w_pair) | (w_pair < 0), "finite and >= 0"));
  RETURN_IF_ERROR(NoneBad("w_pix", (w_pix > 0) & ~mask, "w_pix > 0 only where mask"));
  RETURN_IF_ERROR(NoneBad("transferred_depth", mask & ~at::isfinite(transferred_depth),
                          "finite where mask"));
  return NoneBad("pixels", mask & ~at::isfinite(pixels).all(-1), "finite where mask");
}

}  // namespace colon3r::adaptation
