// Scalar (Eigen, double) Scaramuzza model: the exact reference the batched ScaramuzzaCamera is
// tested against, and the helpers both share. Conventions as in camera_models.hpp (OpenCV axes,
// pixel (0,0) centre at (0,0), camera-axis depth). Thread-safe (pure functions).
#pragma once

#include <Eigen/Core>

#include <optional>
#include <vector>

#include "colon3r/geometry/camera_models.hpp"

namespace colon3r::geometry {

// Real roots of sum_k coeffs[k] x^k (ascending order), from the eigenvalues of the companion
// matrix; trailing zero coefficients lower the degree. A root counts as real when its imaginary
// part is below 1e-9 (1 + |root|). Sorted ascending; empty for a constant polynomial.
std::vector<double> RealPolynomialRoots(const std::vector<double>& coeffs);

// Smallest strictly positive real root of sum_k coeffs[k] x^k, polished by two Newton steps;
// nullopt when there is none.
std::optional<double> SmallestPositiveRoot(const std::vector<double>& coeffs);

// The stretch matrix A of (u - cx, v - cy) = A (x'', y'') for the params' convention.
Eigen::Matrix2d StretchMatrix(const ScaramuzzaParams& params);

// z(rho) = a0 + a2 rho^2 + a3 rho^3 + a4 rho^4 (a1 discarded, as the renderer does).
double ScaramuzzaZ(const ScaramuzzaParams& params, double rho);

// Largest radius (pixels, in the unstretched (x'', y'') plane) of the projection domain:
//   rho_max = min(r_fold, 4 x the radius of the farthest image corner),
// r_fold = first positive root of k(rho) = z - rho z' = a0 - a2 rho^2 - 2 a3 rho^3 - 3 a4 rho^4.
// On [0, rho_max] the angle of the ray (rho, z(rho)) to the optical axis increases strictly, so a
// root of the projection quartic there is unique and is its smallest positive root; the batched
// projection searches only there (points whose root lies beyond would land far outside the image
// and are reported invalid). C3VD v1: no fold, rho_max = 3476 px (rays up to ~178.7 degrees).
double ScaramuzzaMaxRadius(const ScaramuzzaParams& params);

// Renderer back-projection: ray (x'', y'', z(rho)) scaled so its z equals `depth`.
Eigen::Vector3d ScaramuzzaUnprojectScalar(const ScaramuzzaParams& params,
                                          const Eigen::Vector2d& pixel, double depth);

// Exact projection: rho = smallest strictly positive real root of
// a4 rho^4 + a3 rho^3 + a2 rho^2 - m rho + a0 = 0, m = Z / sqrt(X^2 + Y^2) (companion-matrix
// eigenvalues); X = Y = 0 with Z > 0 maps to (cx, cy). nullopt when no such root exists.
std::optional<Eigen::Vector2d> ScaramuzzaProjectScalar(const ScaramuzzaParams& params,
                                                       const Eigen::Vector3d& point);

}  // namespace colon3r::geometry
