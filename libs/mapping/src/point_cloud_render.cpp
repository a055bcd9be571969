#include "colon3r/mapping/point_cloud_render.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <vector>

#include "colon3r/core/file_util.hpp"

namespace colon3r::mapping {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kHalfFovDeg = 25.0;
// View direction of the snapshot camera: turned 55 degrees about the first camera's y axis (to
// its right) and tilted 30 degrees down, so that the lumen is seen from the side, not along it.
constexpr double kYawDeg = -55.0;
constexpr double kPitchDeg = 30.0;
constexpr int64_t kMaxRenderedPoints = 400000;
const cv::Scalar kBackground(28, 28, 28);

// The q-quantile (numpy's linear rule, q in [0, 1]) of the finite entries of `values` [N]; NaN
// when there is none. Frames the view only.
double Percentile(const at::Tensor& values, double q) {
  const at::Tensor v = values.detach().to(at::kDouble).reshape({-1});
  const at::Tensor finite = v.masked_select(at::isfinite(v)).contiguous();
  if (finite.numel() == 0) return std::numeric_limits<double>::quiet_NaN();
  const double* p = finite.data_ptr<double>();
  std::vector<double> sorted(p, p + finite.numel());
  std::sort(sorted.begin(), sorted.end());
  const double rank = q * static_cast<double>(sorted.size() - 1);
  const size_t lo = static_cast<size_t>(std::floor(rank));
  const size_t hi = std::min(lo + 1, sorted.size() - 1);
  return sorted[lo] + (rank - static_cast<double>(lo)) * (sorted[hi] - sorted[lo]);
}

void NoPointsLabel(cv::Mat* image) {
  cv::putText(*image, "no finite points", cv::Point(6, 20), cv::FONT_HERSHEY_SIMPLEX, 0.5,
              cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
}

void AppendLittleEndian(uint32_t bits, std::string* out) {
  for (int k = 0; k < 4; ++k) out->push_back(static_cast<char>((bits >> (8 * k)) & 0xffu));
}

void AppendFloat(float value, std::string* out) {
  uint32_t bits;
  std::memcpy(&bits, &value, sizeof(bits));
  AppendLittleEndian(bits, out);
}

}  // namespace

cv::Mat RenderPointCloud(const at::Tensor& points, const at::Tensor& colors, int width, int height,
                         const at::Tensor& path) {
  cv::Mat image(height, width, CV_8UC3, kBackground);
  at::Tensor p = points.detach().to(at::kDouble).reshape({-1, 3});
  at::Tensor c = colors.detach().to(at::kByte).reshape({-1, 3});
  const at::Tensor finite = at::nonzero(at::isfinite(p).all(1)).squeeze(1);
  p = p.index_select(0, finite);
  c = c.index_select(0, finite);
  if (p.size(0) == 0) {
    NoPointsLabel(&image);
    return image;
  }
  if (p.size(0) > kMaxRenderedPoints) {
    const int64_t step = (p.size(0) + kMaxRenderedPoints - 1) / kMaxRenderedPoints;
    p = p.slice(0, 0, p.size(0), step);
    c = c.slice(0, 0, c.size(0), step);
  }
  const at::Tensor centroid = p.mean(0);
  double radius = Percentile((p - centroid).norm(2, {1}), 0.95);
  if (!(radius > 0) || !std::isfinite(radius)) radius = 1.0;

  const double focal = 0.5 * width / std::tan(kHalfFovDeg * kPi / 180.0);
  const double half = std::min(kHalfFovDeg * kPi / 180.0, std::atan(0.5 * height / focal));
  const double distance = radius / std::sin(half);
  const double yaw = kYawDeg * kPi / 180.0, pitch = kPitchDeg * kPi / 180.0;
  const double fx = std::sin(yaw) * std::cos(pitch), fy = std::sin(pitch),
               fz = std::cos(yaw) * std::cos(pitch);
  // OpenCV axes for the virtual camera: z = forward, x = down x forward (right), y = z x x (down).
  double xx = fz, xy = 0, xz = -fx;  // cross((0,1,0), f)
  const double xn = std::sqrt(xx * xx + xy * xy + xz * xz);
  xx /= xn, xy /= xn, xz /= xn;
  const double yx = fy * xz - fz * xy, yy = fz * xx - fx * xz, yz = fx * xy - fy * xx;
  const at::Tensor rotation =
      at::tensor({xx, xy, xz, yx, yy, yz, fx, fy, fz}, at::kDouble).view({3, 3});
  const at::Tensor centre =
      centroid - distance * at::tensor({fx, fy, fz}, at::kDouble);  // virtual camera centre
  auto to_camera = [&](const at::Tensor& world) {
    return at::matmul(world - centre, rotation.t()).contiguous();
  };
  const double cx = 0.5 * (width - 1), cy = 0.5 * (height - 1);

  const at::Tensor q = to_camera(p);
  const at::Tensor rgb = c.contiguous();
  const double* qp = q.data_ptr<double>();
  const uint8_t* cp = rgb.data_ptr<uint8_t>();
  std::vector<double> zbuffer(static_cast<size_t>(width) * height,
                              std::numeric_limits<double>::infinity());
  const double near = 1e-3 * distance;
  for (int64_t n = 0; n < q.size(0); ++n) {
    const double z = qp[3 * n + 2];
    if (!(z > near)) continue;
    const double u = focal * qp[3 * n] / z + cx, v = focal * qp[3 * n + 1] / z + cy;
    if (!(u > -2 && u < width + 1 && v > -2 && v < height + 1)) continue;
    const int ui = static_cast<int>(std::lround(u)), vi = static_cast<int>(std::lround(v));
    const double dim = std::clamp(1.25 - 0.5 * (z - (distance - radius)) / radius, 0.45, 1.0);
    const cv::Vec3b color(static_cast<uint8_t>(cp[3 * n + 2] * dim),
                          static_cast<uint8_t>(cp[3 * n + 1] * dim),
                          static_cast<uint8_t>(cp[3 * n] * dim));
    for (int dv = -1; dv <= 1; ++dv) {
      const int y = vi + dv;
      if (y < 0 || y >= height) continue;
      for (int du = -1; du <= 1; ++du) {
        const int x = ui + du;
        if (x < 0 || x >= width) continue;
        double& depth = zbuffer[static_cast<size_t>(y) * width + x];
        if (z < depth) {
          depth = z;
          image.at<cv::Vec3b>(y, x) = color;
        }
      }
    }
  }

  if (path.defined() && path.numel() >= 3) {
    const at::Tensor k = to_camera(path.detach().to(at::kDouble).reshape({-1, 3}));
    const double* kp = k.data_ptr<double>();
    std::vector<cv::Point> dots;
    for (int64_t i = 0; i < k.size(0); ++i) {
      const double z = kp[3 * i + 2];
      if (!(z > near) || !std::isfinite(kp[3 * i]) || !std::isfinite(kp[3 * i + 1])) continue;
      const double u = focal * kp[3 * i] / z + cx, v = focal * kp[3 * i + 1] / z + cy;
      if (std::abs(u) > 4.0 * width || std::abs(v) > 4.0 * height) continue;
      dots.emplace_back(static_cast<int>(std::lround(u)), static_cast<int>(std::lround(v)));
    }
    const cv::Scalar red(40, 40, 255);
    for (size_t i = 1; i < dots.size(); ++i)
      cv::line(image, dots[i - 1], dots[i], red, 1, cv::LINE_AA);
    for (size_t i = 0; i < dots.size(); ++i) {
      cv::circle(image, dots[i], i == 0 ? 4 : 2, red, cv::FILLED, cv::LINE_AA);
    }
  }
  return image;
}

Result<int64_t> WritePly(const at::Tensor& points, const at::Tensor& colors,
                         const std::string& path, const at::Tensor& confidence,
                         const std::string& comment) {
  at::Tensor p = points.detach().to(at::kCPU, at::kFloat).reshape({-1, 3});
  at::Tensor c = colors.detach().to(at::kCPU, at::kByte).reshape({-1, 3});
  at::Tensor w = confidence.defined() ? confidence.detach().to(at::kCPU, at::kFloat).reshape({-1})
                                      : at::Tensor();
  if (p.size(0) != c.size(0) || (w.defined() && w.size(0) != p.size(0))) {
    return InvalidArgumentError(
        "WritePly " + path + ": " + std::to_string(p.size(0)) + " points but " +
        std::to_string(c.size(0)) + " colours" +
        (w.defined() ? " and " + std::to_string(w.size(0)) + " confidences" : std::string()));
  }
  const at::Tensor finite = at::nonzero(at::isfinite(p).all(1)).squeeze(1);
  p = p.index_select(0, finite).contiguous();
  c = c.index_select(0, finite).contiguous();
  if (w.defined()) w = w.index_select(0, finite).contiguous();
  const int64_t n = p.size(0);
  std::string bytes = "ply\nformat binary_little_endian 1.0\ncomment " + comment +
                      "\nelement vertex " + std::to_string(n) +
                      "\nproperty float x\nproperty float y\nproperty float z\n"
                      "property uchar red\nproperty uchar green\nproperty uchar blue\n" +
                      (w.defined() ? "property float confidence\n" : "") + "end_header\n";
  bytes.reserve(bytes.size() + static_cast<size_t>(n) * (w.defined() ? 19 : 15));
  const float* pp = p.data_ptr<float>();
  const uint8_t* cp = c.data_ptr<uint8_t>();
  const float* wp = w.defined() ? w.data_ptr<float>() : nullptr;
  for (int64_t i = 0; i < n; ++i) {
    for (int k = 0; k < 3; ++k) AppendFloat(pp[3 * i + k], &bytes);
    for (int k = 0; k < 3; ++k) bytes.push_back(static_cast<char>(cp[3 * i + k]));
    if (wp != nullptr) AppendFloat(wp[i], &bytes);
  }
  RETURN_IF_ERROR(WriteFileAtomically(path, bytes));
  return n;
}

}  // namespace colon3r::mapping
