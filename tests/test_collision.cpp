// Binary head-on collision of two equal spheres (d = 1, m = 1, no gravity, mu = 0)
// against an independent high-accuracy integration of the same 1-D force law, and
// against Hertz theory for the undamped case.
//
// The 1-D law. Sphere 1 on the left, sphere 2 on the right, both on the x axis.
// With d = x1 - x2 (pointing from 2 to 1), n = d / r = -e_x and the overlap
// delta = R1 + R2 - r, the relative normal velocity is
//   vr . n = (v1 - v2) . n = -(v1x - v2x) = -delta',
// because delta' = -r' = v1x - v2x. The force on 1 is
//   F1 = sqrt(delta R*) (kn delta - meff gamma_n (vr . n)) n
//      = -sqrt(delta R*) (kn delta + meff gamma_n delta') e_x,
// and F2 = -F1. So delta'' = F1x / m1 - F2x / m2 = F1x / meff, i.e.
//   delta'' = -sqrt(delta R*) (kn delta / meff + gamma_n delta'),
// with delta(0) = 0, delta'(0) = v (the impact speed); the contact ends when delta
// returns to 0, and the restitution coefficient is e = -delta'(end) / v.
// For gamma_n = 0 this is the Hertz problem meff delta'' = -K delta^(3/2),
// K = kn sqrt(R*): delta_max = (5 meff v^2 / (4 K))^(2/5) and
//   t_c = 2 (delta_max / v) Int_0^1 dx / sqrt(1 - x^(5/2))
//       = 2 sqrt(pi) Gamma(7/5) / Gamma(9/10) * delta_max / v = 2.94320... delta_max / v.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <vector>

#include "kdem/accuracy.hpp"
#include "kdem/reference.hpp"

namespace {

constexpr double kPi = 3.14159265358979323846;

// The reference (fixed-step RK4 on (delta, delta') with event location) and the
// engine run live in the library: kdem/reference.hpp and kdem/accuracy.hpp.
using Law1D = kdem::reference::NormalLaw;
using Reference = kdem::reference::Collision;

Reference reference_collision(const Law1D& law, double v, int steps_per_hertz_time) {
  return kdem::reference::binary_collision(law, v, steps_per_hertz_time);
}

// kdem: the same collision with the engine (duration: the number of steps after
// which the pair overlaps, times dt; peak: the largest overlap at step positions).
struct KdemResult {
  double restitution;
  double duration;
  double peak;
  double mass1, mass2;
};

KdemResult kdem_collision(double v, double gamma_n, double dt) {
  kdem::ContactParams c;
  c.kn = 2.0e5;
  c.kt = 2.0e5 * 2.0 / 7.0;
  c.gamma_n = gamma_n;
  c.gamma_t = 0.0;
  c.mu = 0.0;
  const kdem::EngineCollision k = kdem::engine_collision(c, v, dt);
  return KdemResult{k.restitution, k.duration_steps, k.peak_sampled, k.mass1, k.mass2};
}

Law1D law_for(double gamma_n, const KdemResult* k = nullptr) {
  Law1D law{2.0e5, gamma_n, 0.5, 0.25};
  if (k) law.meff = k->mass1 * k->mass2 / (k->mass1 + k->mass2);  // the engine's masses
  return law;
}

const double kHertzConstant = 2.0 * std::sqrt(kPi) * std::tgamma(1.4) / std::tgamma(0.9);  // 2.9432752

double hertz_peak(const Law1D& law, double v) {
  return kdem::reference::hertz_peak_overlap(law.kn, law.meff, law.reff, v);
}

// Tolerances for kdem at time step dt against the exact law (derivation):
// * Velocity Verlet is second order; for an oscillation of angular frequency
//   w = pi / tc its energy error during the contact has relative amplitude
//   ~ (w dt)^2 / 8, and e = sqrt(E_out / E_in), so |e_kdem - e_ref| <= (w dt)^2 / 16.
//   (As in LAMMPS the damping force at step n+1 uses the half-step velocity
//   v(n+1/2) ~ v(t) - (dt/2) a(t): a first-order lag, but to leading order the
//   extra force gamma_n sqrt(delta R*) (dt/2) delta'' ~ -(gamma_n dt/2) R* kn
//   delta^2 / meff depends on delta only, i.e. is conservative, and does no net work
//   over a contact; so e stays second order.)
// * The peak overlap is read at step positions: sampling error <= |delta''| (dt/2)^2 / 2
//   = (w_peak dt)^2 / 8 relative with w_peak ~ 1.05 pi / tc, plus the trajectory
//   error: (w dt)^2 / 4 in all. The half-step lag above stiffens the contact by the
//   relative amount gamma_n dt sqrt(delta R*) / 2, which lowers the Hertz peak
//   (delta_max ~ stiffness^(-2/5)) by 2/5 of that: first order, so it is added.
// * The duration counts step positions inside the contact: within one step of tc
//   plus the trajectory error; the brief's bound is 2 dt.
double restitution_tolerance(double dt, double tc) { return std::pow(kPi * dt / tc, 2) / 16.0; }
double peak_tolerance(const Law1D& law, double dt, double tc, double peak) {
  return std::pow(kPi * dt / tc, 2) / 4.0 + 0.4 * law.gamma_n * dt * std::sqrt(peak * law.reff) / 2.0;
}

// The reference is converged: halving its step changes e, t_c and the peak by
// less than 1e-9, far below every tolerance used below (the solution has a
// sqrt(delta) non-smoothness at both ends, so RK4 converges there as h^2.5, not h^4).
TEST(Collision, ReferenceIsConverged) {
  for (double gamma_n : {0.0, 50.0})
    for (double v : {0.1, 1.0, 10.0}) {
      const Reference a = reference_collision(law_for(gamma_n), v, 100000);
      const Reference b = reference_collision(law_for(gamma_n), v, 200000);
      EXPECT_NEAR(a.restitution, b.restitution, 1e-9) << "v=" << v << " gamma_n=" << gamma_n;
      EXPECT_NEAR(a.duration / b.duration, 1.0, 1e-9) << "v=" << v << " gamma_n=" << gamma_n;
      EXPECT_NEAR(a.peak / b.peak, 1.0, 1e-9) << "v=" << v << " gamma_n=" << gamma_n;
    }
}

// For gamma_n = 0 the reference is the Hertz solution: e = 1, delta_max and
// t_c = 2.9432752 delta_max / v (the closed form); the often quoted 2.9432 is that
// constant truncated (relative difference 2.6e-5, inside "a few 1e-4").
TEST(Collision, ReferenceMatchesHertzTheory) {
  const Law1D law = law_for(0.0);
  EXPECT_NEAR(kHertzConstant / 2.9432, 1.0, 1e-4);
  EXPECT_NEAR(kdem::reference::kHertzTimeConstant / kHertzConstant, 1.0, 1e-7);  // the library's t_c constant
  for (double v : {0.1, 1.0, 10.0}) {
    const Reference r = reference_collision(law, v, 200000);
    const double dmax = hertz_peak(law, v);
    EXPECT_NEAR(r.restitution, 1.0, 1e-9) << "v=" << v;
    EXPECT_NEAR(r.peak / dmax, 1.0, 1e-9) << "v=" << v;
    EXPECT_NEAR(r.duration / (kHertzConstant * dmax / v), 1.0, 1e-9) << "v=" << v;
    EXPECT_NEAR(r.duration / (2.9432 * dmax / v), 1.0, 1e-4) << "v=" << v;
  }
}

// kdem at the study's dt = 1e-4 against the reference, for the study's gamma_n = 50
// and for gamma_n = 0 (tolerances derived above restitution_tolerance).
TEST(Collision, KdemMatchesReference) {
  const double dt = 1e-4;
  for (double gamma_n : {0.0, 50.0})
    for (double v : {0.1, 1.0, 10.0}) {
      const KdemResult k = kdem_collision(v, gamma_n, dt);
      const Law1D law = law_for(gamma_n, &k);
      const Reference r = reference_collision(law, v, 200000);
      const double tol_e = restitution_tolerance(dt, r.duration);
      const double tol_peak = peak_tolerance(law, dt, r.duration, r.peak);
      std::printf(
          "gamma_n=%g v=%g: e kdem %.10f ref %.10f (diff %.2e, tol %.2e); tc kdem %.4f ref %.6f"
          " (diff %.2f dt); peak kdem %.6e ref %.6e (rel %.2e, tol %.2e)\n",
          gamma_n, v, k.restitution, r.restitution, k.restitution - r.restitution, tol_e, k.duration,
          r.duration, (k.duration - r.duration) / dt, k.peak, r.peak, k.peak / r.peak - 1.0, tol_peak);
      EXPECT_NEAR(k.restitution, r.restitution, tol_e) << "v=" << v << " gamma_n=" << gamma_n;
      EXPECT_NEAR(k.duration, r.duration, 2.0 * dt) << "v=" << v << " gamma_n=" << gamma_n;
      EXPECT_NEAR(k.peak / r.peak, 1.0, tol_peak) << "v=" << v << " gamma_n=" << gamma_n;
      if (gamma_n == 0.0) {
        // Hertz theory directly (2.9432752 delta_max / v), within the same 2 dt.
        EXPECT_NEAR(k.duration, kHertzConstant * hertz_peak(law, v) / v, 2.0 * dt) << "v=" << v;
      } else {
        // The damping dissipates far more than the tolerance (guards against the
        // damping term being dropped or mis-scaled by meff).
        EXPECT_LT(r.restitution, 1.0 - 100.0 * tol_e) << "v=" << v;
      }
    }
}

// LAMMPS' Hooke law (gran/hooke/history, mu = 0): meff delta'' = -kn delta - meff
// gamma_n delta', a damped oscillator solved exactly. The contact lasts half a
// damped period, t_c = pi / w_d with w_d = sqrt(kn / meff - gamma_n^2 / 4), at any
// impact speed (Hertz' shortens with speed), and e = exp(-gamma_n t_c / 2). kdem
// within the Verlet bound above, (w dt)^2 / 16 on e, plus the ends of the
// contact: a linear spring's damping force does not vanish with the overlap, so
// the step in which the contact starts (ends) applies meff gamma_n v over a whole
// step where the contact held for a fraction of it, an impulse error of at most
// gamma_n dt / 2 times the speed then: |e_kdem - e| <= gamma_n dt (1 + e) / 2. Its
// sign follows where the ends fall between steps (measured: -1.1e-3 at dt 1e-4,
// +7.3e-4 at dt / 2), so each dt is checked against its own bound. The duration
// within 2 dt.
TEST(Collision, HookeMatchesTheDampedOscillator) {
  const double kn = 2.0e4;
  for (double dt : {1e-4, 5e-5})
    for (double gamma_n : {0.0, 40.0})
      for (double v : {0.1, 1.0, 10.0}) {
        kdem::ContactParams c;
        c.law = kdem::ContactLaw::HookeHistory;
        c.kn = kn;
        c.kt = kn * 2.0 / 7.0;
        c.gamma_n = gamma_n;
        c.gamma_t = 0.0;
        c.mu = 0.0;
        const kdem::EngineCollision k = kdem::engine_collision(c, v, dt);
        const double meff = k.mass1 * k.mass2 / (k.mass1 + k.mass2);
        const double wd = std::sqrt(kn / meff - 0.25 * gamma_n * gamma_n);
        const double tc = kPi / wd, e = std::exp(-0.5 * gamma_n * tc);
        const double tol_e = restitution_tolerance(dt, tc) + 0.5 * gamma_n * dt * (1.0 + e);
        std::printf(
            "Hooke dt=%g gamma_n=%g v=%g: e kdem %.10f exact %.10f (diff %.2e, tol %.2e); tc kdem %.6f "
            "exact %.6f\n",
            dt, gamma_n, v, k.restitution, e, k.restitution - e, tol_e, k.duration, tc);
        EXPECT_NEAR(k.restitution, e, tol_e) << "v=" << v << " gamma_n=" << gamma_n << " dt=" << dt;
        EXPECT_NEAR(k.duration, tc, 2.0 * dt) << "v=" << v << " gamma_n=" << gamma_n << " dt=" << dt;
        if (gamma_n > 0) {
          EXPECT_LT(e, 1.0 - 50.0 * tol_e) << "the damping must matter beyond the tolerance";
        }
        // Hertz' law with the same kn lasts a different time at every one of these speeds.
        const double hertz_tc = kHertzConstant * hertz_peak(Law1D{kn, 0.0, meff, 0.25}, v) / v;
        EXPECT_GT(std::abs(hertz_tc - tc), 20.0 * dt) << "v=" << v;
      }
}

// Elastic collisions (gamma_n = 0): e = 1 within 1e-6 when the contact is resolved
// by >= 240 steps (dt / tc <= 4.1e-3: dt = 1e-4 for v = 0.1 and 1, dt = 5e-5 for
// v = 10, where dt = 1e-4 gives 150 steps and 1 - e = 2.5e-6 by the (w dt)^2 scaling
// above), and the deviation converges at least as dt^2: halving dt must cut it by
// more than 2.5 (4 for second order).
TEST(Collision, ElasticRestitutionIsOneAndConvergesInDt) {
  for (double v : {0.1, 1.0, 10.0}) {
    const double dt = v > 1.0 ? 5e-5 : 1e-4;
    const double dev1 = 1.0 - kdem_collision(v, 0.0, dt).restitution;
    const double dev2 = 1.0 - kdem_collision(v, 0.0, 0.5 * dt).restitution;
    std::printf("v=%g: 1-e = %.3e at dt=%g, %.3e at dt/2 (ratio %.1f)\n", v, dev1, dt, dev2, dev1 / dev2);
    EXPECT_NEAR(dev1, 0.0, 1e-6) << "v=" << v;
    EXPECT_GT(std::abs(dev1) / std::abs(dev2), 2.5) << "v=" << v;
  }
}

}  // namespace
