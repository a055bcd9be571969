#include "colon3r/geometry/scaramuzza.hpp"

#include <Eigen/Eigenvalues>

#include <algorithm>
#include <cmath>
#include <limits>

namespace colon3r::geometry {

std::vector<double> RealPolynomialRoots(const std::vector<double>& coeffs) {
  int degree = static_cast<int>(coeffs.size()) - 1;
  while (degree > 0 && coeffs[degree] == 0.0) --degree;
  std::vector<double> roots;
  if (degree <= 0) return roots;
  // Companion matrix of the monic polynomial x^n + sum_k (c_k / c_n) x^k.
  Eigen::MatrixXd companion = Eigen::MatrixXd::Zero(degree, degree);
  // Row 0 holds -c_{n-1}/c_n ... -c_0/c_n; the sub-diagonal shifts.
  for (int k = 0; k < degree; ++k) companion(0, k) = -coeffs[degree - 1 - k] / coeffs[degree];
  for (int k = 1; k < degree; ++k) companion(k, k - 1) = 1.0;
  Eigen::EigenSolver<Eigen::MatrixXd> solver(companion, /*computeEigenvectors=*/false);
  const Eigen::VectorXcd values = solver.eigenvalues();
  for (int k = 0; k < values.size(); ++k) {
    if (std::abs(values[k].imag()) < 1e-9 * (1.0 + std::abs(values[k].real()))) {
      roots.push_back(values[k].real());
    }
  }
  std::sort(roots.begin(), roots.end());
  return roots;
}

std::optional<double> SmallestPositiveRoot(const std::vector<double>& coeffs) {
  std::optional<double> best;
  for (double root : RealPolynomialRoots(coeffs)) {
    if (root > 0.0) {
      best = root;
      break;
    }
  }
  if (!best) return std::nullopt;
  // Eigenvalues carry O(eps * |companion|) error; Newton restores full precision.
  double x = *best;
  for (int iter = 0; iter < 2; ++iter) {
    double value = 0.0, slope = 0.0;
    for (int k = static_cast<int>(coeffs.size()) - 1; k >= 0; --k) {
      slope = slope * x + value;
      value = value * x + coeffs[k];
    }
    if (slope == 0.0 || !std::isfinite(value / slope)) break;
    x -= value / slope;
  }
  if (!(x > 0.0)) return std::nullopt;
  return x;
}

Eigen::Matrix2d StretchMatrix(const ScaramuzzaParams& p) {
  Eigen::Matrix2d a;
  if (p.stretch == ScaramuzzaParams::Stretch::kRenderer) {
    a << p.c, p.e, p.d, 1.0;  // GLM mat2(c, d, e, 1) is column-major
  } else {
    a << p.c, p.d, p.e, 1.0;
  }
  return a;
}

double ScaramuzzaZ(const ScaramuzzaParams& p, double rho) {
  return p.a0 + rho * rho * (p.a2 + rho * (p.a3 + rho * p.a4));
}

double ScaramuzzaMaxRadius(const ScaramuzzaParams& p) {
  const Eigen::Matrix2d inverse = StretchMatrix(p).inverse();
  double corner_radius = 0.0;
  for (double u : {0.0, static_cast<double>(p.width - 1)}) {
    for (double v : {0.0, static_cast<double>(p.height - 1)}) {
      corner_radius =
          std::max(corner_radius, (inverse * Eigen::Vector2d(u - p.cx, v - p.cy)).norm());
    }
  }
  double rho_max = 4.0 * std::max(corner_radius, 1.0);
  const std::optional<double> fold =
      SmallestPositiveRoot({p.a0, 0.0, -p.a2, -2.0 * p.a3, -3.0 * p.a4});
  if (fold) rho_max = std::min(rho_max, *fold);
  return rho_max;
}

Eigen::Vector3d ScaramuzzaUnprojectScalar(const ScaramuzzaParams& p, const Eigen::Vector2d& pixel,
                                          double depth) {
  const Eigen::Vector2d xy =
      StretchMatrix(p).inverse() * Eigen::Vector2d(pixel.x() - p.cx, pixel.y() - p.cy);
  const double z = ScaramuzzaZ(p, xy.norm());
  return Eigen::Vector3d(xy.x() / z * depth, xy.y() / z * depth, depth);
}

std::optional<Eigen::Vector2d> ScaramuzzaProjectScalar(const ScaramuzzaParams& p,
                                                       const Eigen::Vector3d& point) {
  const double r = std::hypot(point.x(), point.y());
  Eigen::Vector2d xy = Eigen::Vector2d::Zero();
  if (r == 0.0) {
    if (!(point.z() > 0.0)) return std::nullopt;
  } else {
    const double m = point.z() / r;
    const std::optional<double> rho = SmallestPositiveRoot({p.a0, -m, p.a2, p.a3, p.a4});
    if (!rho) return std::nullopt;
    xy = *rho / r * point.head<2>();
  }
  const Eigen::Vector2d uv = StretchMatrix(p) * xy + Eigen::Vector2d(p.cx, p.cy);
  if (!uv.allFinite()) return std::nullopt;
  return uv;
}

}  // namespace colon3r::geometry
