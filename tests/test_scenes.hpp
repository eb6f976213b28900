// Scenes shared by the engine-level tests: a box of spheres over a frozen floor,
// and wall pairs.
#pragma once

#include <array>
#include <cstdint>
#include <random>

#include "kdem/io.hpp"
#include "kdem/types.hpp"

namespace kdem_test {

// Up to `target` spheres (36 of them the frozen floor row, type 2; the mobile ones
// d 0.8..1.2) in a 12 x 10 x 3 box, random velocities and spins: every contact
// kind occurs within a few hundred steps.
inline kdem::HostParticles box_of_spheres(unsigned seed, std::size_t target = 336) {
  kdem::HostParticles p;
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::int64_t id = 1;
  for (int i = 0; i < 12; ++i)
    for (int k = 0; k < 3; ++k) p.push(id++, 2, 1.0, 1.9098593171027443, {0.5 + i, 0.5, 0.5 + k});
  for (int attempt = 0; attempt < 200000 && p.size() < target; ++attempt) {
    const double d = 0.8 + 0.4 * u(rng), r = 0.5 * d;
    const std::array<double, 3> x = {r + (12.0 - d) * u(rng), 1.0 + r + (9.0 - d) * u(rng),
                                     r + (3.0 - d) * u(rng)};
    bool free = true;
    for (std::size_t j = 0; j < p.size() && free; ++j) {
      double d2 = 0;
      for (int c = 0; c < 3; ++c) d2 += (x[c] - p.x[j][c]) * (x[c] - p.x[j][c]);
      free = d2 > (r + p.radius[j] + 0.02) * (r + p.radius[j] + 0.02);
    }
    if (!free) continue;
    p.push(id++, 1, d, 1.9098593171027443, x);
    for (int c = 0; c < 3; ++c) {
      p.v.back()[c] = 2.0 * (u(rng) - 0.5);
      p.omega.back()[c] = 4.0 * (u(rng) - 0.5);
    }
  }
  p.box_lo = {0, 0, 0};
  p.box_hi = {12, 10, 3};
  return p;
}

inline kdem::WallParams wall(int axis, double lo, double hi, double mu) {
  kdem::WallParams w;
  w.axis = axis;
  w.has_lo = w.has_hi = true;
  w.lo = lo;
  w.hi = hi;
  w.contact.mu = mu;
  return w;
}

}  // namespace kdem_test
