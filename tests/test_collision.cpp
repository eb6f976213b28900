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
#include "kdem/engine.hpp"
#include "kdem/io.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <vector>

namespace {

constexpr double kPi = 3.14159265358979323846;

// ---------------------------------------------------------------------------
// Reference: fixed-step RK4 on (delta, delta') with event location by
// bisection on the length of the last step.
// ---------------------------------------------------------------------------
struct Law1D {
  double kn, gamma_n, meff, reff;
  double lag = 0.0;
  // delta'' for a state; delta <= 0 is free flight (no force), which is exactly
  // the motion after separation, so a step that crosses delta = 0 stays valid.
  double accel(double delta, double rate) const {
    if (delta <= 0.0) return 0.0;
    const double p = std::sqrt(delta * reff);
    return -p * (kn * delta / meff + gamma_n * rate) / (1.0 - gamma_n * p * lag);
  }
};

struct State1D {
  double delta, rate;
};

State1D rk4_step(const Law1D& law, State1D y, double h) {
  auto f = [&](const State1D& s) { return State1D{s.rate, law.accel(s.delta, s.rate)}; };
  const State1D k1 = f(y);
  const State1D k2 = f({y.delta + 0.5 * h * k1.delta, y.rate + 0.5 * h * k1.rate});
  const State1D k3 = f({y.delta + 0.5 * h * k2.delta, y.rate + 0.5 * h * k2.rate});
  const State1D k4 = f({y.delta + h * k3.delta, y.rate + h * k3.rate});
  return {y.delta + h / 6.0 * (k1.delta + 2 * k2.delta + 2 * k3.delta + k4.delta),
          y.rate + h / 6.0 * (k1.rate + 2 * k2.rate + 2 * k3.rate + k4.rate)};
}

// Finds the step length in (0, h] at which g(rk4_step(y, length)) changes sign
// (g > 0 at 0, g <= 0 at h).
template <class G>
double bisect_step(const Law1D& law, State1D y, double h, G g) {
  double lo = 0.0, hi = h;
  for (int it = 0; it < 80; ++it) {
    const double mid = 0.5 * (lo + hi);
    if (g(rk4_step(law, y, mid)) > 0.0) lo = mid;
    else hi = mid;
  }
  return 0.5 * (lo + hi);
}

struct Reference {
  double restitution;  // -delta'(end) / v
  double duration;     // time from delta = 0 to delta = 0
  double peak;         // largest overlap
};

Reference reference_collision(const Law1D& law, double v, int steps_per_hertz_time) {
  const double k = law.kn * std::sqrt(law.reff);
  const double dmax_hertz = std::pow(5.0 * law.meff * v * v / (4.0 * k), 0.4);
  const double h = 2.9432 * dmax_hertz / v / steps_per_hertz_time;
  State1D y{0.0, v};
  double t = 0.0;
  Reference out{0, 0, 0};
  bool peaked = false;
  for (long n = 0; n < 100L * steps_per_hertz_time; ++n) {
    const State1D next = rk4_step(law, y, h);
    if (!peaked && next.rate <= 0.0) {
      const double hp = bisect_step(law, y, h, [](const State1D& s) { return s.rate; });
      out.peak = rk4_step(law, y, hp).delta;
      peaked = true;
    }
    if (peaked && next.delta <= 0.0) {
      const double he = bisect_step(law, y, h, [](const State1D& s) { return s.delta; });
      const State1D end = rk4_step(law, y, he);
      out.duration = t + he;
      out.restitution = -end.rate / v;
      return out;
    }
    y = next;
    t += h;
  }
  ADD_FAILURE() << "reference integration did not end";
  return out;
}

// ---------------------------------------------------------------------------
// kdem: the same collision with the engine.
// ---------------------------------------------------------------------------
struct KdemResult {
  double restitution;
  double duration;  // (number of steps after which the pair overlaps) * dt
  double peak;      // largest overlap seen at the step positions
  double mass1, mass2;
};

KdemResult kdem_collision(double v, double gamma_n, double dt) {
  const double density = 6.0 / kPi;  // m = 1 for d = 1
  // Initial gap: contact starts 0.37 of a step after the start, so the onset is
  // not aligned with a step.
  const double gap = 0.37 * v * dt;
  kdem::HostParticles p;
  p.push(1, 1, 1.0, density, {-0.5 - 0.5 * gap, 0.0, 0.0});
  p.push(2, 1, 1.0, density, {0.5 + 0.5 * gap, 0.0, 0.0});
  p.v[0] = {0.5 * v, 0.0, 0.0};
  p.v[1] = {-0.5 * v, 0.0, 0.0};
  p.box_lo = {-5, -5, -5};
  p.box_hi = {5, 5, 5};

  kdem::EngineOptions o;
  o.dt = dt;
  o.skin = 0.2;
  o.contact.kn = 2.0e5;
  o.contact.kt = 2.0e5 * 2.0 / 7.0;
  o.contact.gamma_n = gamma_n;
  o.contact.gamma_t = 0.0;
  o.contact.mu = 0.0;
  kdem::Engine e(o, p, {});
  e.setup();

  KdemResult out{0, 0, 0, p.mass[0], p.mass[1]};
  long overlapping = 0, after = 0;
  bool touched = false;
  for (long n = 0; n < 1000000 && after < 3; ++n) {
    e.step();
    const kdem::HostParticles s = e.snapshot();
    const int a = s.id[0] == 1 ? 0 : 1, b = 1 - a;
    double r2 = 0.0;
    for (int c = 0; c < 3; ++c) r2 += (s.x[a][c] - s.x[b][c]) * (s.x[a][c] - s.x[b][c]);
    const double radsum = s.radius[a] + s.radius[b];
    if (r2 < radsum * radsum) {  // the engine's contact test
      touched = true;
      ++overlapping;
      out.peak = std::max(out.peak, radsum - std::sqrt(r2));
    } else if (touched) {
      ++after;  // two steps after separation the velocities no longer change
    }
    out.restitution = (s.v[b][0] - s.v[a][0]) / v;
  }
  out.duration = overlapping * dt;
  return out;
}

Law1D law_for(double gamma_n) { return Law1D{2.0e5, gamma_n, 0.5, 0.25}; }

// The reference is converged: halving its step changes e, t_c and the peak by
// far less than any tolerance used below (the solution has a sqrt(delta)
// non-smoothness at the ends, so RK4 converges there as h^2.5, not h^4; at
// 2e5 steps per contact the error is below 1e-10).
TEST(Collision, ReferenceIsConverged) {
  for (double gamma_n : {0.0, 50.0})
    for (double v : {0.1, 1.0, 10.0}) {
      const Reference a = reference_collision(law_for(gamma_n), v, 100000);
      const Reference b = reference_collision(law_for(gamma_n), v, 200000);
      EXPECT_NEAR(a.restitution, b.restitution, 1e-10) << "v=" << v << " gamma_n=" << gamma_n;
      EXPECT_NEAR(a.duration / b.duration, 1.0, 1e-10) << "v=" << v << " gamma_n=" << gamma_n;
      EXPECT_NEAR(a.peak / b.peak, 1.0, 1e-10) << "v=" << v << " gamma_n=" << gamma_n;
    }
}

// The reference for gamma_n = 0 is Hertz theory: e = 1, delta_max and t_c as in
// the header (closed form through Gamma functions, and the rounded 2.9432).
TEST(Collision, ReferenceMatchesHertzTheory) {
  const Law1D law = law_for(0.0);
  const double c_exact = 2.0 * std::sqrt(kPi) * std::tgamma(1.4) / std::tgamma(0.9);
  EXPECT_NEAR(c_exact, 2.9432, 5e-5);  // the quoted constant, rounded to 5 digits
  for (double v : {0.1, 1.0, 10.0}) {
    const Reference r = reference_collision(law, v, 200000);
    const double k = law.kn * std::sqrt(law.reff);
    const double dmax = std::pow(5.0 * law.meff * v * v / (4.0 * k), 0.4);
    EXPECT_NEAR(r.restitution, 1.0, 1e-9) << "v=" << v;
    EXPECT_NEAR(r.peak / dmax, 1.0, 1e-9) << "v=" << v;
    EXPECT_NEAR(r.duration / (c_exact * dmax / v), 1.0, 1e-9) << "v=" << v;
    EXPECT_NEAR(r.duration / (2.9432 * dmax / v), 1.0, 3e-5) << "v=" << v;
  }
}

// kdem at the study's dt = 1e-4 against the reference, for gamma_n = 0 and 50.
//
// Tolerances. The contact lasts tc = 150-390 steps. Velocity Verlet is second
// order: for an oscillation of angular frequency w ~ pi / tc its relative
// phase/amplitude error is ~ (w dt)^2 / 24, i.e. 3e-6 .. 2e-5 here; the force
// law is not smooth at delta = 0 (onset and release inside a step), which adds
// impulse errors of relative size ~ gamma_n sqrt(R* v dt) dt ~ 1e-5 .. 1e-4.
// We require |e_kdem - e_ref| < 2 (pi dt / tc)^2 (the leading second-order scale
// with no small coefficient: 1.3e-3 at v = 10, 1.3e-4 at v = 0.1).
// The peak overlap is sampled at the step positions: its sampling error is at
// most |delta''| (dt/2)^2 / 2 plus the second-order trajectory error, so the same
// (pi dt / tc)^2 relative bound applies.
// The duration counts the step positions inside the contact: it is tc to within
// one step plus the (much smaller) trajectory error; the brief's bound is 2 dt.
// For gamma_n = 0 the rebound must be elastic: |e - 1| < 1e-6 (velocity Verlet
// is symplectic and the force vanishes smoothly enough, as delta^(3/2), at the
// ends for the energy error to be well below that).
TEST(Collision, KdemMatchesReference) {
  const double dt = 1e-4;
  for (double gamma_n : {0.0, 50.0})
    for (double v : {0.1, 1.0, 10.0}) {
      const KdemResult k = kdem_collision(v, gamma_n, dt);
      Law1D law = law_for(gamma_n);
      law.meff = k.mass1 * k.mass2 / (k.mass1 + k.mass2);
      const Reference r = reference_collision(law, v, 200000);
      const double tol = 2.0 * std::pow(kPi * dt / r.duration, 2);
      std::printf("gamma_n=%g v=%g: e kdem %.10f ref %.10f (diff %.3e, tol %.3e); tc kdem %.6f ref %.8f (%.2f dt);"
                  " peak kdem %.8e ref %.8e (rel %.3e)\n",
                  gamma_n, v, k.restitution, r.restitution, k.restitution - r.restitution, tol, k.duration,
                  r.duration, (k.duration - r.duration) / dt, k.peak, r.peak, k.peak / r.peak - 1.0);
      EXPECT_NEAR(k.restitution, r.restitution, tol) << "v=" << v << " gamma_n=" << gamma_n;
      EXPECT_NEAR(k.duration, r.duration, 2.0 * dt) << "v=" << v << " gamma_n=" << gamma_n;
      EXPECT_NEAR(k.peak / r.peak, 1.0, tol) << "v=" << v << " gamma_n=" << gamma_n;
      if (gamma_n == 0.0) {
        EXPECT_NEAR(k.restitution, 1.0, 1e-6) << "v=" << v;
      } else {
        // Damping must actually dissipate (guards against gamma_n being ignored).
        EXPECT_LT(r.restitution, 0.99) << "v=" << v;
      }
    }
}

// Second-order convergence of kdem's restitution error: halving dt must cut the
// error by about 4 (we require > 2.5, i.e. clearly better than first order).
TEST(Collision, RestitutionErrorIsSecondOrderInDt) {
  const double v = 1.0, gamma_n = 50.0;
  const KdemResult k1 = kdem_collision(v, gamma_n, 1e-4);
  const KdemResult k2 = kdem_collision(v, gamma_n, 0.5e-4);
  Law1D law = law_for(gamma_n);
  law.meff = k1.mass1 * k1.mass2 / (k1.mass1 + k1.mass2);
  const Reference r = reference_collision(law, v, 200000);
  const double e1 = std::abs(k1.restitution - r.restitution);
  const double e2 = std::abs(k2.restitution - r.restitution);
  std::printf("restitution error dt=1e-4: %.3e, dt=5e-5: %.3e, ratio %.2f\n", e1, e2, e1 / e2);
  EXPECT_GT(e1 / e2, 2.5);
}

}  // namespace
namespace {
TEST(Collision, DISABLED_Explore) {
  for (double gamma_n : {0.0, 50.0})
    for (double v : {0.1, 1.0, 10.0}) {
      Law1D law = law_for(gamma_n);
      for (double dt : {1e-4, 5e-5, 2.5e-5, 1.25e-5}) {
      law.lag = dt/2;
      const Reference r = reference_collision(law, v, 200000);
        const KdemResult k = kdem_collision(v, gamma_n, dt);
        std::printf("g=%g v=%g dt=%g: de %.3e dpeak %.3e dtc/dt %.2f\n", gamma_n, v, dt,
                    k.restitution - r.restitution, k.peak / r.peak - 1, (k.duration - r.duration) / dt);
      }
    }
}
}
