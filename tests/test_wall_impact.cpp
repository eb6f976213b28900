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

#include "kdem/accuracy.hpp"
#include "kdem/reference.hpp"

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kKn = 2.0e5, kKt = 2.0e5 * 2.0 / 7.0, kGammaN = 50.0;

// The reference (fixed-step RK4 on (delta, delta', v_x, w_z, s) with the spring in
// stick or slip mode, and event location for the mode switches, the sign change of
// Fn and the end of the contact) and the engine run live in the library:
// kdem/reference.hpp and kdem/accuracy.hpp.
using Impact = kdem::reference::WallImpact;

struct WallReference {
  kdem::reference::WallLaw law;
  Impact run(double vn, double vx, double wz, int steps) const {
    return kdem::reference::wall_impact(law, vn, vx, wz, steps);
  }
};

// kdem: one sphere, one y wall at 0 (duration: steps in contact times dt).
struct KdemImpact {
  Impact out;
  double mass, radius;
};

KdemImpact kdem_impact(double vn, double vx, double wz, double mu, double dt) {
  kdem::ContactParams c;
  c.kn = kKn;
  c.kt = kKt;
  c.gamma_n = kGammaN;
  c.gamma_t = 0.0;
  c.mu = mu;
  const kdem::EngineWallImpact k = kdem::engine_wall_impact(c, vn, vx, wz, dt);
  EXPECT_EQ(k.out_of_plane, 0.0);  // the motion stays in the x-y plane
  return KdemImpact{Impact{k.vn, k.vx, k.wz, k.duration_steps}, k.mass, k.radius};
}

WallReference reference_for(double mu, const KdemImpact* k = nullptr) {
  return WallReference{{k ? k->mass : 1.0, k ? k->radius : 0.5, kKn, kKt, kGammaN, mu}};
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
