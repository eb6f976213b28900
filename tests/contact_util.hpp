// Helpers shared by test_stiffness.cpp and test_extreme.cpp: the Hertz-damped
// head-on collision in dimensionless form (the reference), the same collision run
// by the engine, and the total energy of an elastic scene in a walled box.
//
// The law of gran/hertz/history along the line of centres (d = overlap, v = impact
// speed, K = kn sqrt(R*)): meff d'' = -sqrt(d R*) (kn d + meff gamma_n d'). With
// d = D x, t = (D / v) tau and D = (5 meff v^2 / 4K)^(2/5) (the undamped Hertz peak):
//   x'' = -(5/4) x^(3/2) - beta x^(1/2) x',   x(0) = 0, x'(0) = 1,
//   beta = gamma_n sqrt(R*) D^(3/2) / v.
// So the restitution e = -x'(end) depends on kn, meff, R*, gamma_n and v only
// through beta (LAMMPS' damping scales with sqrt(d R*): e is not a material
// constant); for beta = 0 the contact lasts tau_c = 2.9432752 (t_c = 2.9432752 D / v).
#pragma once

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <string>
#include <vector>

#include "kdem/engine.hpp"
#include "kdem/io.hpp"

namespace kdem_test {

constexpr double kPi = 3.14159265358979323846;
constexpr double kUnitDensity = 6.0 / kPi;  // mass 1 for d = 1
// 2 sqrt(pi) Gamma(7/5) / Gamma(9/10): t_c = kHertzTime * D / v.
inline double hertz_time_constant() { return 2.0 * std::sqrt(kPi) * std::tgamma(1.4) / std::tgamma(0.9); }

inline double hertz_peak(double kn, double meff, double reff, double v) {
  return std::pow(5.0 * meff * v * v / (4.0 * kn * std::sqrt(reff)), 0.4);
}
inline double hertz_beta(double kn, double gamma_n, double meff, double reff, double v) {
  return gamma_n * std::sqrt(reff) * std::pow(hertz_peak(kn, meff, reff, v), 1.5) / v;
}

struct Rebound {
  double restitution;  // -x'(end)
  double duration;     // tau at the end (t = duration * D / v)
  double peak;         // largest x (overlap / D)
};

// RK4 in tau with n steps per tau_c. The force is zero for x <= 0, which is the
// free flight after separation, so the step that crosses x = 0 ends with the exit
// velocity up to h * |x''| on its stages, |x''| <= beta sqrt(h) there: the result
// is converged to ~beta h^1.5 (checked in test_stiffness).
inline Rebound hertz_rebound(double beta, int n) {
  const double h = hertz_time_constant() / n;
  auto acc = [beta](double x, double u) { return x > 0.0 ? -std::sqrt(x) * (1.25 * x + beta * u) : 0.0; };
  double x = 0.0, u = 1.0, t = 0.0;
  Rebound r{0.0, 0.0, 0.0};
  for (long k = 0; k < 50L * n; ++k) {
    const double a1 = acc(x, u), x1 = u;
    const double a2 = acc(x + 0.5 * h * x1, u + 0.5 * h * a1), x2 = u + 0.5 * h * a1;
    const double a3 = acc(x + 0.5 * h * x2, u + 0.5 * h * a2), x3 = u + 0.5 * h * a2;
    const double a4 = acc(x + h * x3, u + h * a3), x4 = u + h * a3;
    const double xn = x + h / 6.0 * (x1 + 2 * x2 + 2 * x3 + x4);
    const double un = u + h / 6.0 * (a1 + 2 * a2 + 2 * a3 + a4);
    if (xn <= 0.0) {  // linear interpolation of the crossing inside the step
      r.duration = t + h * x / (x - xn);
      r.restitution = -un;
      return r;
    }
    x = xn;
    u = un;
    t += h;
    r.peak = std::max(r.peak, x);
  }
  ADD_FAILURE() << "reference collision did not end";
  return r;
}

struct Sphere {
  double diameter, density;
};

struct HeadOn {
  double restitution;  // (relative speed after) / (impact speed)
  double duration;     // steps with the pair overlapping, times dt
  double peak;         // largest overlap at the step positions
  double meff, reff;   // of the pair, from the engine's masses
  long steps;
  bool finite;  // every snapshot finite
};

// Sphere a (id 1) on the left moving right, sphere b (id 2) on the right: both
// mobile with zero total momentum, or b frozen (type 2) and a moving at v. The
// contact starts 0.37 of a step after the start, so its onset is not aligned with
// a step. Runs until two steps after separation (or max_steps).
inline HeadOn head_on(const Sphere& a, const Sphere& b, bool b_frozen, const kdem::ContactParams& law,
                      double v, double dt, long max_steps = 200000) {
  kdem::HostParticles p;
  const double ra = 0.5 * a.diameter, rb = 0.5 * b.diameter, gap = 0.37 * v * dt;
  p.push(1, 1, a.diameter, a.density, {-ra - 0.5 * gap, 0.0, 0.0});
  p.push(2, b_frozen ? 2 : 1, b.diameter, b.density, {rb + 0.5 * gap, 0.0, 0.0});
  const double ma = p.mass[0], mb = p.mass[1];
  if (b_frozen) {
    p.v[0] = {v, 0.0, 0.0};
  } else {
    p.v[0] = {v * mb / (ma + mb), 0.0, 0.0};
    p.v[1] = {-v * ma / (ma + mb), 0.0, 0.0};
  }
  const double box = 2.0 * (ra + rb);
  p.box_lo = {-box, -box, -box};
  p.box_hi = {box, box, box};
  kdem::EngineOptions o;
  o.dt = dt;
  o.skin = 0.2 * std::min(ra, rb);
  o.contact = law;
  kdem::Engine e(o, p, b_frozen ? std::vector<int>{2} : std::vector<int>{});
  e.setup();
  HeadOn out{0, 0, 0, b_frozen ? ma : ma * mb / (ma + mb), ra * rb / (ra + rb), 0, true};
  long overlapping = 0, after = 0;
  for (long n = 0; n < max_steps && after < 3; ++n) {
    e.step();
    ++out.steps;
    const kdem::HostParticles s = e.snapshot(0);
    const int i = s.id[0] == 1 ? 0 : 1, j = 1 - i;
    const double r = std::abs(s.x[j][0] - s.x[i][0]);
    for (int c = 0; c < 3; ++c)
      out.finite = out.finite && std::isfinite(s.x[i][c] + s.v[i][c] + s.x[j][c] + s.v[j][c]);
    if (r < ra + rb) {  // the engine's contact test
      ++overlapping;
      out.peak = std::max(out.peak, ra + rb - r);
    } else if (overlapping > 0) {
      ++after;  // two steps after separation the velocities no longer change
    }
    out.restitution = (s.v[j][0] - s.v[i][0]) / v;
  }
  out.duration = overlapping * dt;
  return out;
}

// A closed box [0, L]^3 of three wall pairs with the given law.
inline kdem::WallSet box_walls(double length, const kdem::ContactParams& law) {
  kdem::WallSet walls;
  walls.count = 3;
  for (int a = 0; a < 3; ++a) {
    kdem::WallParams& w = walls.wall[a];
    w.axis = a;
    w.has_lo = w.has_hi = true;
    w.lo = 0.0;
    w.hi = length;
    w.contact = law;
  }
  return walls;
}

// Kinetic + rotational + Hertz potential energy ((2/5) kn sqrt(R*) d^(5/2) per
// pair and per wall contact, only the nearer plane of each pair acting) in the box
// of box_walls(length), plus m |g| h for gravity g along -y.
inline double elastic_energy(const kdem::HostParticles& s, double kn, double length, double g = 0.0) {
  double e = 0.0;
  const int n = static_cast<int>(s.size());
  for (int i = 0; i < n; ++i) {
    const double m = s.mass[i], R = s.radius[i], inertia = 0.4 * m * R * R;
    for (int c = 0; c < 3; ++c) {
      e += 0.5 * m * s.v[i][c] * s.v[i][c] + 0.5 * inertia * s.omega[i][c] * s.omega[i][c];
      const double dist = std::min(s.x[i][c], length - s.x[i][c]);
      if (dist < R) e += 0.4 * kn * std::sqrt(R) * std::pow(R - dist, 2.5);
    }
    e += m * g * s.x[i][1];
    for (int j = i + 1; j < n; ++j) {
      double r2 = 0.0;
      for (int c = 0; c < 3; ++c) r2 += (s.x[i][c] - s.x[j][c]) * (s.x[i][c] - s.x[j][c]);
      const double radsum = R + s.radius[j];
      if (r2 >= radsum * radsum) continue;
      e += 0.4 * kn * std::sqrt(R * s.radius[j] / radsum) * std::pow(radsum - std::sqrt(r2), 2.5);
    }
  }
  return e;
}

// A particle scene: the [run] keys, the data file, further sections (contact,
// gravity, walls, ...) and a dump every `dump_every` steps into out/traj.dump.
inline std::string particle_scene(const std::string& run, const std::string& data,
                                  const std::string& sections, int dump_every) {
  return "[run]\n" + run + "[particles]\ndata = \"" + data + "\"\n" + sections +
         "[output]\ndir = \"out\"\ndump = \"traj.dump\"\ndump_every = " + std::to_string(dump_every) + "\n";
}

inline bool all_finite(const kdem::HostParticles& s) {
  for (std::size_t i = 0; i < s.size(); ++i)
    for (int c = 0; c < 3; ++c)
      if (!std::isfinite(s.x[i][c]) || !std::isfinite(s.v[i][c]) || !std::isfinite(s.omega[i][c]))
        return false;
  return true;
}

}  // namespace kdem_test
