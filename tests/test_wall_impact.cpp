// Oblique impacts of a sphere (d = 1, m = 1) on a frictional plane y = 0 (no
// gravity) against rigid-body impact theory and against an independent
// high-accuracy integration of the 2-D contact ODE.
//
// Axes: the wall normal is n = +y, the sphere moves in +x and -y and spins about
// z. Wall contact (fix wall/gran hertz/history): delta = R - y, R* = R, meff = m,
// P = sqrt(delta R). Normal force Fn = P (kn delta - m gamma_n v_y) = P (kn delta +
// m gamma_n delta'), so delta'' = -P (kn delta / m + gamma_n delta').
// Contact-point slip velocity: v_t + R (n x w), whose x component is
// u = v_x + R w_z. Tangential spring s (x component; gamma_t = 0):
// F_t = -P kt s, Coulomb limit |F_t| <= mu |Fn| (mu |Fn| / (P kt) = smax with
// smax = mu |kn delta + m gamma_n delta'| / kt: P cancels). Torque -R (n x F_t) has
// z component +R F_t, so
//   m v_x' = F_t,   I w_z' = R F_t  (I = 0.4 m R^2),   u' = 3.5 F_t / m.
// The spring evolves as s' = u while |s| < smax (stick) and is held at
// s = sigma smax while the slip pushes it outwards, sigma u >= smax' (slip); this is
// the continuous limit of LAMMPS' "s += u dt, rescale to the Coulomb limit".
//
// Angular momentum about the contact point, Lz = I w_z - m R v_x, is constant
// (its rate is R F_t - R F_t = 0): hence the rigid-body results
//   sliding throughout: v_x' = v_x - mu (1 + e) v_n, w_z' = w_z - (5/2) mu (1 + e) v_n / R;
//   gross sticking without compliance (u' = 0): v_x' = (5/7) v_x  (w_z = 0 before).
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <string>

#include "kdem/engine.hpp"
#include "kdem/io.hpp"

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kKn = 2.0e5, kKt = 2.0e5 * 2.0 / 7.0, kGammaN = 50.0;

struct Impact {
  double vn;  // normal rebound speed (+y)
  double vx;  // tangential velocity after the impact
  double wz;  // spin after the impact
  double duration;
  // Reference only: Int max(-Fn, 0) dt / m (attractive part of the normal force)
  // and Int_{stick} |Fn| dt / m (time in which |F_t| < mu |Fn|).
  double attractive = 0.0, stick = 0.0;
};

// ---------------------------------------------------------------------------
// Reference: fixed-step RK4 on y = (delta, delta', v_x, w_z, s) with the spring in
// one of two modes, and event location (bisection on the step length) for the
// stick -> slip and slip -> stick switches, the sign change of Fn (|Fn| has a kink)
// and the end of the contact.
// ---------------------------------------------------------------------------
struct Wall2D {
  double m, R, mu;
  double inertia() const { return 0.4 * m * R * R; }
};

constexpr int kDim = 7;
using Vec = std::array<double, kDim>;
enum { kDelta = 0, kRate = 1, kVx = 2, kWz = 3, kS = 4, kAttractive = 5, kStick = 6 };

struct Mode {
  bool slip = false;
  double sigma = 0.0;  // direction of s while slipping
};

struct WallReference {
  Wall2D w;
  // Fn / P (signed; negative when the damping makes the force attractive).
  double fn_over_p(const Vec& y) const { return kKn * y[kDelta] + w.m * kGammaN * y[kRate]; }
  double p(const Vec& y) const { return std::sqrt(std::max(y[kDelta], 0.0) * w.R); }
  double accel_n(const Vec& y) const {
    return y[kDelta] > 0.0 ? -p(y) * (kKn * y[kDelta] / w.m + kGammaN * y[kRate]) : 0.0;
  }
  double smax(const Vec& y) const { return w.mu * std::abs(fn_over_p(y)) / kKt; }
  double smax_rate(const Vec& y) const {
    const double d = kKn * y[kRate] + w.m * kGammaN * accel_n(y);
    return w.mu * (fn_over_p(y) >= 0.0 ? d : -d) / kKt;
  }
  double slip_velocity(const Vec& y) const { return y[kVx] + w.R * y[kWz]; }
  double tangential_force(const Vec& y, const Mode& mode) const {
    if (y[kDelta] <= 0.0) return 0.0;
    if (mode.slip) return -mode.sigma * w.mu * p(y) * std::abs(fn_over_p(y));
    return -p(y) * kKt * y[kS];
  }
  Vec rhs(const Vec& y, const Mode& mode) const {
    const double ft = tangential_force(y, mode);
    Vec f{};
    f[kDelta] = y[kRate];
    f[kRate] = accel_n(y);
    f[kVx] = ft / w.m;
    f[kWz] = w.R * ft / w.inertia();
    f[kS] = mode.slip ? 0.0 : slip_velocity(y);  // also at delta = 0: the first stage
    const double fn = y[kDelta] > 0.0 ? p(y) * fn_over_p(y) : 0.0;
    f[kAttractive] = std::max(-fn, 0.0) / w.m;
    f[kStick] = mode.slip ? 0.0 : std::abs(fn) / w.m;
    return f;
  }
  Vec rk4(const Vec& y, double h, const Mode& mode) const {
    auto axpy = [](const Vec& a, double s, const Vec& b) {
      Vec r;
      for (int i = 0; i < kDim; ++i) r[i] = a[i] + s * b[i];
      return r;
    };
    const Vec k1 = rhs(y, mode);
    const Vec k2 = rhs(axpy(y, 0.5 * h, k1), mode);
    const Vec k3 = rhs(axpy(y, 0.5 * h, k2), mode);
    const Vec k4 = rhs(axpy(y, h, k3), mode);
    Vec out;
    for (int i = 0; i < kDim; ++i) out[i] = y[i] + h / 6.0 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
    if (mode.slip) out[kS] = mode.sigma * smax(out);
    return out;
  }
  // Which event (if any) happened between y0 and y1 in `mode`.
  enum Event { kNone, kEnd, kToSlip, kToStick, kFnSign };
  Event event(const Vec& y0, const Vec& y1, const Mode& mode) const {
    if (y1[kDelta] <= 0.0) return kEnd;
    if ((fn_over_p(y0) >= 0.0) != (fn_over_p(y1) >= 0.0)) return kFnSign;
    if (!mode.slip && std::abs(y1[kS]) >= smax(y1)) return kToSlip;
    if (mode.slip && mode.sigma * slip_velocity(y1) < smax_rate(y1)) return kToStick;
    return kNone;
  }

  Impact run(double vn, double vx, double wz, int steps) const {
    const double k = kKn * std::sqrt(w.R);
    const double tc = 2.9432752 * std::pow(5.0 * w.m * vn * vn / (4.0 * k), 0.4) / vn;
    const double h = tc / steps;
    Vec y{0.0, vn, vx, wz, 0.0, 0.0, 0.0};
    Mode mode;
    double t = 0.0;
    for (long n = 0; n < 100L * steps; ++n) {
      Vec y1 = rk4(y, h, mode);
      Event ev = event(y, y1, mode);
      double hs = h;
      if (ev != kNone) {
        double lo = 0.0, hi = h;
        for (int it = 0; it < 70; ++it) {
          const double mid = 0.5 * (lo + hi);
          if (event(y, rk4(y, mid, mode), mode) == kNone)
            lo = mid;
          else
            hi = mid;
        }
        hs = hi;
        y1 = rk4(y, hs, mode);
        ev = event(y, y1, mode);
      }
      t += hs;
      y = y1;
      if (ev == kEnd) return Impact{-y[kRate], y[kVx], y[kWz], t, y[kAttractive], y[kStick]};
      if (ev == kToSlip) {
        mode.slip = true;
        mode.sigma = y[kS] >= 0.0 ? 1.0 : -1.0;
        y[kS] = mode.sigma * smax(y);
      } else if (ev == kToStick) {
        mode.slip = false;
      }
    }
    ADD_FAILURE() << "reference integration did not end";
    return Impact{0, 0, 0, 0};
  }
};

// ---------------------------------------------------------------------------
// kdem: one sphere, one y wall at 0.
// ---------------------------------------------------------------------------
struct KdemImpact {
  Impact out;
  double mass, radius;
};

KdemImpact kdem_impact(double vn, double vx, double wz, double mu, double dt) {
  kdem::HostParticles p;
  const double gap = 0.37 * vn * dt;  // contact starts inside the first step
  p.push(1, 1, 1.0, 6.0 / kPi, {0.0, 0.5 + gap, 0.0});
  p.v[0] = {vx, -vn, 0.0};
  p.omega[0] = {0.0, 0.0, wz};
  p.box_lo = {-5, -5, -5};
  p.box_hi = {5, 5, 5};
  kdem::EngineOptions o;
  o.dt = dt;
  o.contact.kn = kKn;
  o.contact.kt = kKt;
  o.contact.gamma_n = kGammaN;
  o.contact.gamma_t = 0.0;
  o.contact.mu = mu;
  o.walls.count = 1;
  o.walls.wall[0].axis = 1;
  o.walls.wall[0].has_lo = true;
  o.walls.wall[0].lo = 0.0;
  o.walls.wall[0].contact = o.contact;
  kdem::Engine e(o, p, {});
  e.setup();
  KdemImpact r{{0, 0, 0, 0}, p.mass[0], p.radius[0]};
  long inside = 0, after = 0;
  for (long n = 0; n < 1000000 && after < 3; ++n) {
    e.step();
    const kdem::HostParticles s = e.snapshot();
    if (s.x[0][1] <= s.radius[0])
      ++inside;  // the engine's wall contact test
    else if (inside > 0)
      ++after;
    r.out = Impact{s.v[0][1], s.v[0][0], s.omega[0][2], inside * dt};
    EXPECT_EQ(s.v[0][2], 0.0);  // the motion stays in the x-y plane
    EXPECT_EQ(s.omega[0][0], 0.0);
    EXPECT_EQ(s.omega[0][1], 0.0);
  }
  return r;
}

WallReference reference_for(double mu, const KdemImpact* k = nullptr) {
  return WallReference{Wall2D{k ? k->mass : 1.0, k ? k->radius : 0.5, mu}};
}

// Angular momentum about the contact point, I w_z - m R v_x, is exactly constant
// for the engine's lever arm R: this checks the torque sign, the lever arm and
// I = 0.4 m R^2 at once (to rounding).
void expect_contact_point_angular_momentum(const KdemImpact& k, double vx0, double wz0) {
  const double inertia = 0.4 * k.mass * k.radius * k.radius;
  const double l0 = inertia * wz0 - k.mass * k.radius * vx0;
  const double l1 = inertia * k.out.wz - k.mass * k.radius * k.out.vx;
  EXPECT_NEAR(l1, l0, 1e-13 * (std::abs(l0) + k.mass * k.radius * std::abs(k.out.vx - vx0)));
  EXPECT_NE(k.out.vx, vx0);  // friction acted
}

// The reference is converged: doubling its resolution changes the results by
// less than 1e-8 of the impact speed, far below every tolerance below.
TEST(WallImpact, ReferenceIsConverged) {
  for (auto [mu, vx] : {std::pair{0.1, 5.0}, std::pair{0.86, 0.1}}) {
    const Impact a = reference_for(mu).run(1.0, vx, 0.0, 100000);
    const Impact b = reference_for(mu).run(1.0, vx, 0.0, 200000);
    EXPECT_NEAR(a.vn, b.vn, 1e-8);
    EXPECT_NEAR(a.vx, b.vx, 1e-8);
    EXPECT_NEAR(a.wz * 0.5, b.wz * 0.5, 1e-8);
  }
}

// Sliding regime: |u0| / v_n = 5 or 4 >> 3.5 mu (1 + e) = 0.69 (mu = 0.1), so the
// contact point slides throughout, in one direction sigma = sign(u0), and the
// tangential impulse is mu times the normal one. Two cases: no spin (u0 = v_x = 5),
// and topspin w_z = -10 with v_x = 1 (u0 = 1 + R w_z = -4), where friction must
// push the sphere forwards: this needs the spin term of the slip velocity.
//
// Rigid-body theory (e measured in the same run):
//   v_x' = v_x - sigma mu (1 + e) v_n,  w_z' = w_z - sigma (5/2) mu (1 + e) v_n / R.
// Where the model differs from it (not errors), computed by the reference:
// (i) the force is mu |Fn| while the normal impulse integrates Fn; near the end the
//     damping makes Fn attractive (delta < m gamma_n |delta'| / kn), which adds
//     2 mu A, A = Int max(-Fn, 0) dt / m (about 4e-5 here);
// (ii) at the onset the spring builds up until kt s = mu |Fn| (t* ~ mu m gamma_n v_n /
//     (kt |u0|) ~ 2e-5): there |F_t| < mu |Fn|, which loses at most mu S,
//     S = Int_{stick} |Fn| dt / m.
// So the reference must satisfy |v_x' - (v_x - sigma mu ((1 + e) v_n + 2 A))| <= mu S,
// and the plain rigid-body formula holds within mu (2 A + S).
// kdem: the discrete normal impulse is exactly m (1 + e) v_n with its own e, and while
// it slides the discrete tangential impulse is exactly mu times the discrete
// integral of |Fn| (both use the trapezoid of the step forces), so the plain formula
// holds for kdem within mu (2 A + S) as well, plus the discretisation of A and S
// themselves (first order: at most A + S more): tolerance mu (3 A + 2 S).
TEST(WallImpact, SlidingMatchesRigidBodyTheory) {
  const double vn = 1.0, mu = 0.1, dt = 1e-4;
  for (auto [vx, wz] : {std::pair{5.0, 0.0}, std::pair{1.0, -10.0}}) {
    const KdemImpact k = kdem_impact(vn, vx, wz, mu, dt);
    const double R = k.radius;
    const Impact r = reference_for(mu, &k).run(vn, vx, wz, 200000);
    const double sigma = vx + R * wz > 0.0 ? 1.0 : -1.0;
    std::printf("u0 = %g: reference A = %.3e S = %.3e\n", vx + R * wz, r.attractive, r.stick);
    {
      const double e = r.vn / vn;
      const double vx_corrected = vx - sigma * mu * ((1.0 + e) * vn + 2.0 * r.attractive);
      EXPECT_NEAR(r.vx, vx_corrected, mu * r.stick + 1e-12);
      EXPECT_LT(mu * (2.0 * r.attractive + r.stick), 2e-5 * vn);  // the theory applies
    }
    for (const auto& [name, imp] : {std::pair{"reference", r}, std::pair{"kdem", k.out}}) {
      const double e = imp.vn / vn;
      const double vx_theory = vx - sigma * mu * (1.0 + e) * vn;
      const double wz_theory = wz - sigma * 2.5 * mu * (1.0 + e) * vn / R;
      const double tol = std::string(name) == "kdem" ? mu * (3.0 * r.attractive + 2.0 * r.stick)
                                                     : mu * (2.0 * r.attractive + r.stick);
      std::printf(
          "  %s: e %.8f vx' %.8f (theory %.8f, diff %.2e, tol %.2e) wz' %.8f (theory %.8f, diff %.2e)\n",
          name, e, imp.vx, vx_theory, imp.vx - vx_theory, tol, imp.wz, wz_theory, imp.wz - wz_theory);
      EXPECT_NEAR(imp.vx, vx_theory, tol) << name << " u0=" << vx + R * wz;
      EXPECT_NEAR(imp.wz * R, wz_theory * R, 2.5 * tol) << name << " u0=" << vx + R * wz;
      EXPECT_GT(sigma * (imp.vx + R * imp.wz), 0.0) << name;  // still sliding the same way at the end
    }
    expect_contact_point_angular_momentum(k, vx, wz);
  }
}

// kdem against the reference, in the sliding regime (above) and in the sticking
// regime: v_t / v_n = 0.1, mu = 0.86 (the study's), where the spring holds the
// contact point for most of the contact and it slips only as Fn -> 0 at the end.
// In the sticking regime the compliant result differs from the rigid-body limit
// v_x' = (5/7) v_x (u' = 0): the tangential spring-mass mode (u'' = -3.5 kt P u / m,
// frequency sqrt(kn P / m), below the normal sqrt(1.5 kn P / m)) is cut off near
// its half period, so u reverses. This is checked on the reference, and kdem is
// compared with the reference.
//
// Tolerances for kdem (dt = 1e-4, about 280 steps per contact):
// * rebound normal speed: as in test_collision, (w dt)^2 / 16 relative, w = pi / tc;
// * sliding: tangential impulse mu * Int |Fn|, so the normal error times mu plus the
//   model corrections of the test above, mu (tol_n + 2 A + S);
// * sticking: the spring is advanced with the half-step slip velocity
//   (s += u(n+1/2) dt, as LAMMPS), a lag of dt/2 that is first order: the phase of
//   the tangential oscillation is off by w_t dt / 2 with w_t < 2 pi / tc, so
//   |du'| < |u0| pi dt / tc and |dv_x'| = |du'| / 3.5 (u' = 3.5 F_t / m).
// Spin errors are 2.5 / R times the v_x errors (angular momentum about the contact
// point is conserved, checked exactly).
TEST(WallImpact, KdemMatchesReference) {
  struct Case {
    const char* name;
    double vx, mu;
  };
  for (const Case c : {Case{"sliding", 5.0, 0.1}, Case{"sticking", 0.1, 0.86}}) {
    const double vn = 1.0, dt = 1e-4;
    const KdemImpact k = kdem_impact(vn, c.vx, 0.0, c.mu, dt);
    const Impact r = reference_for(c.mu, &k).run(vn, c.vx, 0.0, 200000);
    const double tol_n = std::pow(kPi * dt / r.duration, 2) / 16.0 * vn;
    const double tol_t =
        c.mu < 0.5 ? c.mu * (tol_n + 2.0 * r.attractive + r.stick) : c.vx * kPi * dt / r.duration / 3.5;
    std::printf(
        "%s: vn' kdem %.8f ref %.8f (diff %.2e, tol %.2e); vx' kdem %.8f ref %.8f (diff %.2e, tol %.2e);"
        " wz' kdem %.8f ref %.8f (diff %.2e); tc kdem %.4f ref %.6f\n",
        c.name, k.out.vn, r.vn, k.out.vn - r.vn, tol_n, k.out.vx, r.vx, k.out.vx - r.vx, tol_t, k.out.wz,
        r.wz, k.out.wz - r.wz, k.out.duration, r.duration);
    EXPECT_NEAR(k.out.vn, r.vn, tol_n) << c.name;
    EXPECT_NEAR(k.out.vx, r.vx, tol_t) << c.name;
    EXPECT_NEAR(k.out.wz * k.radius, r.wz * k.radius, 2.5 * tol_t) << c.name;
    EXPECT_NEAR(k.out.duration, r.duration, 2.0 * dt) << c.name;
    expect_contact_point_angular_momentum(k, c.vx, 0.0);
    if (c.mu > 0.5) {
      // Compliance: the slip velocity reverses, so v_x' < (5/7) v_x (the rigid
      // sticking limit); the tangential mode has no energy source, so |u'| < |u0|.
      const double u_ref = r.vx + k.radius * r.wz;
      std::printf(
          "sticking: u'/u0 = %.6f (reference; rigid-body limit 0), vx'/vx = %.6f (rigid 5/7 = %.6f),"
          " S/(1+e) = %.3f of the normal impulse in stick\n",
          u_ref / c.vx, r.vx / c.vx, 5.0 / 7.0, r.stick / (vn + r.vn));
      EXPECT_LT(u_ref, 0.0);
      EXPECT_LT(std::abs(u_ref), c.vx);
      EXPECT_GT(r.stick / (vn + r.vn), 0.95);  // gross sticking indeed
    }
  }
}

// The sticking-regime tangential error converges: quartering dt must cut it by
// more than 2.5 (first order gives 4).
TEST(WallImpact, StickingConvergesInDt) {
  const double vn = 1.0, vx = 0.1, mu = 0.86;
  const KdemImpact k1 = kdem_impact(vn, vx, 0.0, mu, 1e-4);
  const KdemImpact k4 = kdem_impact(vn, vx, 0.0, mu, 0.25e-4);
  const Impact r = reference_for(mu, &k1).run(vn, vx, 0.0, 200000);
  const double e1 = std::abs(k1.out.vx - r.vx), e4 = std::abs(k4.out.vx - r.vx);
  std::printf("sticking vx' error: %.3e at dt = 1e-4, %.3e at dt = 2.5e-5 (ratio %.2f)\n", e1, e4, e1 / e4);
  EXPECT_GT(e1 / e4, 2.5);
}

}  // namespace
