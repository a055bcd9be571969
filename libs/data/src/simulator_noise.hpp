// Deterministic hashing, random streams and lattice noise of the simulator (private header).
// Everything is a pure function of its integer arguments so that rendering does not depend on
// the number of threads or the order pixels are visited in.
#pragma once

#include <cmath>
#include <cstdint>
#include <vector>

namespace colon3r::data::sim {

constexpr double kPi = 3.14159265358979323846;

inline uint64_t Mix64(uint64_t h) {
  h ^= h >> 33;
  h *= 0xff51afd7ed558ccdULL;
  h ^= h >> 33;
  h *= 0xc4ceb9fe1a85ec53ULL;
  h ^= h >> 33;
  return h;
}

inline uint64_t Hash(uint64_t a, uint64_t b, uint64_t c = 0, uint64_t d = 0) {
  uint64_t h = Mix64(a + 0x9e3779b97f4a7c15ULL);
  h = Mix64(h ^ (b + 0x632be59bd9b4e019ULL));
  h = Mix64(h ^ (c + 0x85157af5ULL));
  return Mix64(h ^ (d + 0x2545f4914f6cdd1dULL));
}

// Uniform in [0, 1) from the top 53 bits.
inline double ToUnit(uint64_t h) { return static_cast<double>(h >> 11) * 0x1.0p-53; }

// Standard normal from two hashed uniforms (Box-Muller).
inline double HashNormal(uint64_t a, uint64_t b, uint64_t c, uint64_t d) {
  const uint64_t h = Hash(a, b, c, d);
  const double u1 = ToUnit(h) + 0x1.0p-54;
  const double u2 = ToUnit(Mix64(h ^ 0xd1b54a32d192ed03ULL));
  return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * kPi * u2);
}

// A sequential random stream (SplitMix64) for drawing the scene's parameters.
class Rng {
 public:
  explicit Rng(uint64_t seed) : state_(seed) {}
  uint64_t Next() {
    state_ += 0x9e3779b97f4a7c15ULL;
    return Mix64(state_);
  }
  double Uniform(double lo, double hi) { return lo + (hi - lo) * ToUnit(Next()); }

 private:
  uint64_t state_;
};

// A smooth random signal in [-1, 1]: a normalised sum of sinusoids with random periods around
// `period`, random phases and amplitudes.
class SmoothSignal {
 public:
  SmoothSignal() = default;
  SmoothSignal(Rng& rng, int waves, double period) {
    double total = 0;
    for (int i = 0; i < waves; ++i) {
      Wave w;
      w.amplitude = rng.Uniform(0.4, 1.0);
      w.omega = 2 * kPi / (period * rng.Uniform(0.55, 1.6));
      w.phase = rng.Uniform(0, 2 * kPi);
      total += w.amplitude;
      waves_.push_back(w);
    }
    for (Wave& w : waves_) w.amplitude /= total;
  }
  double operator()(double x) const {
    double v = 0;
    for (const Wave& w : waves_) v += w.amplitude * std::sin(w.omega * x + w.phase);
    return v;
  }
  // Integral of the signal from 0 to x.
  double Integral(double x) const {
    double v = 0;
    for (const Wave& w : waves_) {
      v += w.amplitude / w.omega * (std::cos(w.phase) - std::cos(w.omega * x + w.phase));
    }
    return v;
  }

 private:
  struct Wave {
    double amplitude = 0, omega = 1, phase = 0;
  };
  std::vector<Wave> waves_;
};

inline double SmoothStep(double e0, double e1, double x) {
  const double t = std::fmin(1.0, std::fmax(0.0, (x - e0) / (e1 - e0)));
  return t * t * (3 - 2 * t);
}

// Value noise in [0, 1] on the integer lattice, periodic with `period_y` cells along y (y wraps
// around the lumen).
inline double ValueNoise(uint64_t key, double x, double y, int64_t period_y) {
  const double fx = std::floor(x), fy = std::floor(y);
  const int64_t ix = static_cast<int64_t>(fx), iy = static_cast<int64_t>(fy);
  const double tx = x - fx, ty = y - fy;
  const double sx = tx * tx * (3 - 2 * tx), sy = ty * ty * (3 - 2 * ty);
  auto wrap = [period_y](int64_t v) { return ((v % period_y) + period_y) % period_y; };
  const uint64_t y0 = static_cast<uint64_t>(wrap(iy)), y1 = static_cast<uint64_t>(wrap(iy + 1));
  const uint64_t x0 = static_cast<uint64_t>(ix), x1 = static_cast<uint64_t>(ix + 1);
  const double v00 = ToUnit(Hash(key, x0, y0)), v10 = ToUnit(Hash(key, x1, y0));
  const double v01 = ToUnit(Hash(key, x0, y1)), v11 = ToUnit(Hash(key, x1, y1));
  const double a = v00 + (v10 - v00) * sx, b = v01 + (v11 - v01) * sx;
  return a + (b - a) * sy;
}

// Fractal sum of `octaves` value-noise octaves (gain 1/2, lacunarity 2), in [0, 1].
inline double Fbm(uint64_t key, double x, double y, int64_t period_y, int octaves) {
  double sum = 0, norm = 0, amplitude = 1, frequency = 1;
  for (int o = 0; o < octaves; ++o) {
    sum += amplitude * ValueNoise(key + static_cast<uint64_t>(o) * 7919, x * frequency,
                                  y * frequency, period_y * static_cast<int64_t>(frequency));
    norm += amplitude;
    amplitude *= 0.5;
    frequency *= 2;
  }
  return sum / norm;
}

}  // namespace colon3r::data::sim
