// Conservation laws of the engine's contact law and integrator:
// (a) linear and angular momentum of a colliding, spinning, frictional cloud in free
//     space; (b) energy of an elastic, frictionless gas in a box of elastic walls,
//     and the dt^2 scaling of its error (velocity Verlet).
//
// Angular momentum with friction. For a pair contact the force on i is F (on j -F),
// F = Fn n + Ft with d = xi - xj = r n, and the torques are -Ri n x Ft on i and
// -Rj n x Ft on j (LAMMPS' lever arms, the radii). About the origin:
//   dL/dt = xi x F - xj x F - (Ri + Rj) n x Ft = (r - Ri - Rj) n x Ft = -delta n x Ft,
// not zero: the two lever arms add up to Ri + Rj, not to the centre distance r. So
// L is conserved exactly only for mu = 0 (central forces; velocity Verlet conserves
// L exactly for central forces, even velocity-dependent ones), and for mu > 0 it
// drifts by at most Sum_steps dt Sum_contacts delta |Ft| <= Sum dt Sum delta mu |Fn|,
// which the test computes from the trajectory and uses as the bound.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <map>
#include <random>
#include <vector>

#include "kdem/accuracy.hpp"
#include "kdem/engine.hpp"
#include "kdem/io.hpp"

namespace {

constexpr double kPi = 3.14159265358979323846;
using V3 = std::array<double, 3>;

V3 cross(const V3& a, const V3& b) {
  return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
double norm(const V3& a) { return std::sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]); }

// Particles by id, so that snapshots taken across list rebuilds (which reorder the
// particles) can be compared.
struct ById {
  std::map<std::int64_t, int> index;
  explicit ById(const kdem::HostParticles& p) {
    for (std::size_t i = 0; i < p.size(); ++i) index[p.id[i]] = static_cast<int>(i);
  }
};

struct Totals {
  V3 p{0, 0, 0}, l{0, 0, 0};
  double p_scale = 0.0, l_scale = 0.0;  // Sum m |v|, Sum (m |x x v| + I |w|)
};

Totals totals(const kdem::HostParticles& s) {
  Totals t;
  for (std::size_t i = 0; i < s.size(); ++i) {
    const double m = s.mass[i], inertia = 0.4 * m * s.radius[i] * s.radius[i];
    const V3 xv = cross(s.x[i], s.v[i]);
    for (int c = 0; c < 3; ++c) {
      t.p[c] += m * s.v[i][c];
      t.l[c] += m * xv[c] + inertia * s.omega[i][c];
    }
    t.p_scale += m * norm(s.v[i]);
    t.l_scale += m * norm(xv) + inertia * norm(s.omega[i]);
  }
  return t;
}

kdem::ContactParams study_contact(double mu) {
  kdem::ContactParams c;
  c.kn = 2.0e5;
  c.kt = 2.0e5 * 2.0 / 7.0;
  c.gamma_n = 50.0;
  c.gamma_t = 0.0;
  c.mu = mu;
  return c;
}

// ~100 polydisperse spheres (d in [0.8, 1]) on a jittered lattice, imploding
// towards the origin at ~1 with random parts and random spins up to 10 rad/s.
kdem::HostParticles imploding_cloud(unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  kdem::HostParticles p;
  int id = 1;
  for (int i = 0; i < 5; ++i)
    for (int j = 0; j < 5; ++j)
      for (int k = 0; k < 4; ++k) {
        const V3 x{1.3 * (i - 2) + 0.1 * u(rng), 1.3 * (j - 2) + 0.1 * u(rng),
                   1.3 * (k - 1.5) + 0.1 * u(rng)};
        const double d = 0.9 + 0.1 * u(rng);
        p.push(id, 1, d, (6.0 / kPi) * (1.0 + 0.3 * u(rng)), x);
        const double r = norm(x);
        const std::size_t n = p.size() - 1;
        for (int c = 0; c < 3; ++c) {
          p.v[n][c] = -x[c] / r + 0.3 * u(rng);
          p.omega[n][c] = 10.0 * u(rng);
        }
        ++id;
      }
  p.box_lo = {-10, -10, -10};
  p.box_hi = {10, 10, 10};
  return p;
}

struct CloudRun {
  double max_dp = 0.0;             // max |P(t) - P(0)| / p_scale
  double max_dl = 0.0;             // max |L(t) - L(0)| / l_scale
  double max_dl_over_bound = 0.0;  // max |L(t) - L(0)| / (bound(t) + rounding)
  double bound = 0.0;              // final friction bound on |dL|, absolute
  double l_scale = 0.0;
  long contact_steps = 0;    // sum over steps of the number of contacts
  double max_overlap = 0.0;  // largest delta / min(Ri, Rj)
  double spin_change = 0.0;  // largest |w(t) - w(0)|
};

// Runs the cloud and, for mu > 0, accumulates the friction bound
//   B = Sum_n dt/2 (b_n + b_{n+1}),  b_n = Sum_contacts delta mu |Fn|,
// (trapezoid, as velocity Verlet applies each step's forces in two half kicks),
// where Fn = P (kn delta - meff gamma_n (v_rel . n)) is evaluated exactly as the
// engine does at step n: positions x_n and the half-step velocities
// v_{n-1/2} = (x_n - x_{n-1}) / dt (the velocities the force pass sees).
CloudRun run_cloud(double mu, int steps, double dt) {
  const kdem::HostParticles p0 = imploding_cloud(12345);
  kdem::EngineOptions o;
  o.dt = dt;
  o.skin = 0.2;
  o.contact = study_contact(mu);
  kdem::Engine e(o, p0, {});
  e.setup();
  const Totals t0 = totals(p0);
  CloudRun out;
  out.l_scale = t0.l_scale;
  kdem::HostParticles prev = p0;
  double b_prev = 0.0;  // b_0: no contacts in the initial state (checked)
  const kdem::ContactParams c = o.contact;
  for (int n = 1; n <= steps; ++n) {
    e.step();
    const kdem::HostParticles s = e.snapshot(0);
    const ById prev_id(prev);
    const int count = static_cast<int>(s.size());
    std::vector<V3> vhalf(count);
    for (int i = 0; i < count; ++i) {
      const V3& xp = prev.x[prev_id.index.at(s.id[i])];
      for (int k = 0; k < 3; ++k) vhalf[i][k] = (s.x[i][k] - xp[k]) / dt;
    }
    double b = 0.0;
    for (int i = 0; i < count; ++i)
      for (int j = i + 1; j < count; ++j) {
        V3 d;
        for (int k = 0; k < 3; ++k) d[k] = s.x[i][k] - s.x[j][k];
        const double r = norm(d), radsum = s.radius[i] + s.radius[j];
        if (r >= radsum) continue;
        const double delta = radsum - r;
        const double reff = s.radius[i] * s.radius[j] / radsum;
        const double meff = s.mass[i] * s.mass[j] / (s.mass[i] + s.mass[j]);
        double vn = 0.0;
        for (int k = 0; k < 3; ++k) vn += (vhalf[i][k] - vhalf[j][k]) * d[k] / r;
        const double fn = std::sqrt(delta * reff) * (c.kn * delta - meff * c.gamma_n * vn);
        b += delta * mu * std::abs(fn);
        ++out.contact_steps;
        out.max_overlap = std::max(out.max_overlap, delta / std::min(s.radius[i], s.radius[j]));
      }
    out.bound += 0.5 * dt * (b_prev + b);
    b_prev = b;
    const Totals t = totals(s);
    V3 dp, dl;
    for (int k = 0; k < 3; ++k) {
      dp[k] = t.p[k] - t0.p[k];
      dl[k] = t.l[k] - t0.l[k];
    }
    out.max_dp = std::max(out.max_dp, norm(dp) / t0.p_scale);
    out.max_dl = std::max(out.max_dl, norm(dl) / t0.l_scale);
    // Rounding allowance as for mu = 0: 1e-12 of the scale.
    if (mu > 0.0)
      out.max_dl_over_bound = std::max(out.max_dl_over_bound, norm(dl) / (out.bound + 1e-12 * t0.l_scale));
    prev = s;
  }
  const ById final_id(prev);
  for (std::size_t i = 0; i < p0.size(); ++i) {
    const V3& w = prev.omega[final_id.index.at(p0.id[i])];
    V3 dw;
    for (int k = 0; k < 3; ++k) dw[k] = w[k] - p0.omega[i][k];
    out.spin_change = std::max(out.spin_change, norm(dw));
  }
  return out;
}

// Linear momentum: every pair force enters i and j with opposite signs and the
// two half kicks move Sum m v by dt/2 Sum F = 0, so P is conserved to rounding
// (~1e-16 per particle per step, a random walk over 8000 steps: ~1e-14).
// Tolerance 1e-12 of Sum m |v|.
// Angular momentum: exactly conserved for mu = 0 (to the same rounding: 1e-12 of
// Sum (m |x x v| + I |w|)), and for mu = 0.86 (the study's) bounded by the friction
// bound B derived in the header (plus the same rounding allowance). B is sharp: while
// the first contact slides alone, |F_t| = mu |Fn| along a fixed direction and |dL|
// equals B (measured max |dL| / B = 0.99993); a wrong torque sign or lever arm gives
// |dL| ~ (R / delta) B, 20-50 times more.
TEST(Conservation, MomentumOfCollidingSpinningCloud) {
  const int steps = 8000;  // 0.8 time units: the implosion and the rebound
  const double dt = 1e-4;
  for (double mu : {0.86, 0.0}) {
    const CloudRun r = run_cloud(mu, steps, dt);
    std::printf(
        "mu=%g: max |dP|/Sum m|v| = %.2e, max |dL|/scale = %.2e, friction bound B/scale = %.2e,"
        " max |dL|/B = %.9f, contact-steps %ld, max overlap %.3f R, max spin change %.3f\n",
        mu, r.max_dp, r.max_dl, r.bound / r.l_scale, r.max_dl_over_bound, r.contact_steps, r.max_overlap,
        r.spin_change);
    // The cloud really collided (>100 contacts of ~200 steps each; measured 25000
    // contact-steps) and stayed in the resolved regime.
    EXPECT_GT(r.contact_steps, 20000);
    EXPECT_LT(r.max_overlap, 0.1);
    EXPECT_LT(r.max_dp, 1e-12) << "mu=" << mu;
    if (mu == 0.0) {
      EXPECT_LT(r.max_dl, 1e-12);
      EXPECT_EQ(r.spin_change, 0.0);  // no tangential force, no torque
    } else {
      EXPECT_GT(r.spin_change, 1.0);  // friction acted on the spins
      EXPECT_LE(r.max_dl_over_bound, 1.0);
      // ... and the drift is real: with LAMMPS' lever arms (the radii) L is not
      // conserved, by far more than rounding (it would be if the lever arms summed
      // to r, e.g. r/2 each).
      EXPECT_GT(r.max_dl, 1e-6);
    }
  }
}

// ---------------------------------------------------------------------------
// (b) Energy: elastic (gamma_n = 0), frictionless (mu = 0) gas in a box with elastic
// frictionless walls. E = Sum (m v^2 + I w^2) / 2 + Sum_pairs (2/5) kn sqrt(R*)
// delta^(5/2) + Sum_walls (2/5) kn sqrt(R) delta^(5/2) (the Hertz potential of
// F = kn sqrt(R*) delta^(3/2)).
// ---------------------------------------------------------------------------
constexpr double kBox = 8.2;

kdem::HostParticles gas(unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::normal_distribution<double> g(0.0, 1.0);
  kdem::HostParticles p;
  int id = 1;
  for (int i = 0; i < 6; ++i)
    for (int j = 0; j < 6; ++j)
      for (int k = 0; k < 6; ++k) {
        if (id > 200) break;
        const V3 x{0.85 + 1.3 * i + 0.1 * u(rng), 0.85 + 1.3 * j + 0.1 * u(rng),
                   0.85 + 1.3 * k + 0.1 * u(rng)};
        p.push(id, 1, 0.9 + 0.1 * u(rng), 6.0 / kPi, x);
        const std::size_t n = p.size() - 1;
        for (int c = 0; c < 3; ++c) {
          p.v[n][c] = g(rng);
          p.omega[n][c] = 5.0 * u(rng);
        }
        ++id;
      }
  p.box_lo = {0, 0, 0};
  p.box_hi = {kBox, kBox, kBox};
  return p;
}

double total_energy(const kdem::HostParticles& s, double kn) {
  const double lo[3] = {0.0, 0.0, 0.0}, hi[3] = {kBox, kBox, kBox};
  return kdem::elastic_energy(s, kn, lo, hi);
}

struct EnergyRun {
  double max_rel = 0.0;    // max |E(t) - E0| / E0 over the samples
  double rms_rel = 0.0;    // rms of (E(t) - E0) / E0
  double final_rel = 0.0;  // (E(end) - E0) / E0
  long wall_contacts = 0, pair_contacts = 0;
};

EnergyRun run_gas(double dt, double duration, double sample_every) {
  const kdem::HostParticles p0 = gas(777);
  kdem::EngineOptions o;
  o.dt = dt;
  o.skin = 0.2;
  o.contact = study_contact(0.0);
  o.contact.gamma_n = 0.0;
  o.walls.count = 3;
  for (int a = 0; a < 3; ++a) {
    kdem::WallParams& w = o.walls.wall[a];
    w.axis = a;
    w.has_lo = w.has_hi = true;
    w.lo = 0.0;
    w.hi = kBox;
    w.contact = o.contact;
  }
  kdem::Engine e(o, p0, {});
  e.setup();
  const double e0 = total_energy(p0, o.contact.kn);
  const long steps = std::lround(duration / dt), every = std::lround(sample_every / dt);
  EnergyRun out;
  double sum2 = 0.0;
  long samples = 0;
  for (long n = 1; n <= steps; ++n) {
    e.step();
    if (n % every != 0) continue;
    const kdem::HostParticles s = e.snapshot(0);
    const double rel = (total_energy(s, o.contact.kn) - e0) / e0;
    out.max_rel = std::max(out.max_rel, std::abs(rel));
    sum2 += rel * rel;
    ++samples;
    out.final_rel = rel;
    for (std::size_t i = 0; i < s.size(); ++i)
      for (int c = 0; c < 3; ++c)
        if (std::min(s.x[i][c], kBox - s.x[i][c]) < s.radius[i]) ++out.wall_contacts;
  }
  out.rms_rel = std::sqrt(sum2 / samples);
  return out;
}

// Velocity Verlet is symplectic and second order: for the elastic Hertz gas the
// energy error stays bounded (no secular drift) with a size ~ (w dt)^2 / 8 per
// active contact, w ~ pi / tc, tc ~ 0.02 (about 200 steps at dt = 1e-4): ~3e-5 of a
// contact's energy, and far less of the total since only a few per cent of the
// particles are in contact at a time. Bound: |E(t) - E0| < 1e-5 E0 at dt = 1e-4 over
// 20000 steps, sampled every 10 steps. Halving dt must divide the error by ~4
// (dt^2); we require > 2.5 for the rms and the maximum of |E - E0| over the same
// physical sampling times (the dt and dt/2 trajectories separate after a few
// collisions, so the ratio is statistical, not exact).
TEST(Conservation, EnergyOfElasticGasIsConservedAndSecondOrder) {
  const double dt = 1e-4, duration = 20000 * dt, sample = 10 * dt;
  const EnergyRun a = run_gas(dt, duration, sample);
  const EnergyRun b = run_gas(0.5 * dt, duration, sample);
  std::printf("dt=%g: max |dE|/E0 = %.3e, rms %.3e, final %.3e (wall contact samples %ld)\n", dt, a.max_rel,
              a.rms_rel, a.final_rel, a.wall_contacts);
  std::printf("dt=%g: max |dE|/E0 = %.3e, rms %.3e, final %.3e; ratios max %.2f rms %.2f\n", 0.5 * dt,
              b.max_rel, b.rms_rel, b.final_rel, a.max_rel / b.max_rel, a.rms_rel / b.rms_rel);
  EXPECT_GT(a.wall_contacts, 0);  // the walls took part
  EXPECT_LT(a.max_rel, 1e-5);
  EXPECT_GT(a.max_rel / b.max_rel, 2.5);
  EXPECT_GT(a.rms_rel / b.rms_rel, 2.5);
}

}  // namespace
