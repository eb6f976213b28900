// The contact laws of LAMMPS' classic granular styles (version 20220106):
// gran/hertz/history, gran/hooke/history and gran/hooke, and fix wall/gran with
// the same three styles, shared by pairs and walls. The law is a run-time field
// of ContactParams (one predictable branch per contact, the same for every
// contact of a replica) rather than a compile-time variant: it would multiply the
// force kernels' instantiations by three for a choice that costs nothing here.
#pragma once

#include "kdem/compat.hpp"
#include "kdem/types.hpp"

namespace kdem {
namespace kernels {

// Every function here is force-inlined: they run once per contact in the force
// kernels, and GCC stopped inlining them (and the kernels' bodies) once the
// compile-time variants multiplied the instantiations, costing ~25% (perf).

// The law is a template on Real, the type of the contact's geometry and forces:
// double (run.precision = "double": every operation as LAMMPS performs it) or
// float ("mixed"). The shear history s is double in both, and so are its
// increment and projection, so that small increments over many steps are not
// lost; in double every cast below is the identity and changes no bit.

template <class Real>
struct ContactGeometry {
  Real d[3];     // separation vector, from partner (or wall) to particle i
  Real rsq;      // |d|^2, strictly positive and below radsum^2
  Real radsum;   // Ri + Rj (pair) or R (wall)
  Real reff;     // Ri Rj / (Ri + Rj) (pair) or R (wall)
  Real meff;     // effective mass (mobile mass against frozen or wall)
  Real vr[3];    // vi - vj (pair) or v (wall at rest)
  Real wsum[3];  // Ri wi + Rj wj (pair) or R w (wall)
};

template <class Real>
struct ContactForce {
  Real overlap;    // radsum - r
  Real f[3];       // force on i (the partner receives -f)
  Real n_x_ft[3];  // n x F_t: torque on i is -Ri times this, on j -Rj times this
};

// 1 / r^2 given r^2 and 1 / r. Double divides, as LAMMPS does (bit for bit); the
// mixed precision's float squares 1 / r instead: one division fewer per contact,
// with an error within float's own rounding.
KOKKOS_FORCEINLINE_FUNCTION double inverse_square(double rsq, double) { return 1.0 / rsq; }
KOKKOS_FORCEINLINE_FUNCTION float inverse_square(float, float rinv) { return rinv * rinv; }

// The Coulomb limit |Ft| <= mu |Fn| with LAMMPS' rescale of the stored shear.
// Compared squared so that sticking contacts need no sqrt.
template <class Real>
KOKKOS_FORCEINLINE_FUNCTION void coulomb_limit(const ContactParams& c, Real damp_t, double shr2, Real fn_abs,
                                               const Real vtr[3], double s[3], Real fs[3]) {
  const Real fs2 = fs[0] * fs[0] + fs[1] * fs[1] + fs[2] * fs[2];
  const Real fn = Real(c.mu) * fn_abs;
  if (fs2 > fn * fn) {
    if (shr2 != 0.0) {
      const Real scale = fn / compat::sqrt(fs2);
      // LAMMPS' meff * gammat * vtr / kt, in its order; with no tangential damping
      // the term is zero, and kdem keeps it zero (not 0/0) when kt = 0.
      const bool lag = c.gamma_t > 0.0;
      for (int k = 0; k < 3; ++k) {
        const double lag_v = lag ? static_cast<double>(damp_t * vtr[k] / Real(c.kt)) : 0.0;
        s[k] = static_cast<double>(scale) * (s[k] + lag_v) - lag_v;
        fs[k] *= scale;
      }
    } else {
      fs[0] = fs[1] = fs[2] = Real(0);
    }
  }
}

// gran/hooke's tangential force (no history): velocity damping meff gamma_t
// |vtr| capped at the Coulomb limit, along -vtr (LAMMPS' ft = MIN(fn, fs) / vrel).
template <class Real>
KOKKOS_FORCEINLINE_FUNCTION void damping_tangential(const ContactParams& c, Real damp_t, Real fn_abs,
                                                    const Real vtr[3], Real fs[3]) {
  const Real vrel = compat::sqrt(vtr[0] * vtr[0] + vtr[1] * vtr[1] + vtr[2] * vtr[2]);
  const Real fn = Real(c.mu) * fn_abs;
  const Real fdamp = damp_t * vrel;
  const Real ft = vrel != Real(0) ? (fn < fdamp ? fn : fdamp) / vrel : Real(0);
  for (int k = 0; k < 3; ++k) fs[k] = -ft * vtr[k];
}

// The scaling of Hertz' law, sqrt(overlap Reff); Hooke's laws have none (their
// forces are then LAMMPS' to the bit: multiplying by 1 is exact).
template <class Real>
KOKKOS_FORCEINLINE_FUNCTION Real hertz_scale(const ContactParams& c, Real overlap, Real reff) {
  return c.law == ContactLaw::HertzHistory ? compat::sqrt(overlap * reff) : Real(1);
}

// The shear's projection onto the tangent plane of a pair (separation dd): s
// loses its part along dd, as LAMMPS' rsht.
struct PairProjection {
  double dd[3], rsqinv;
  KOKKOS_FORCEINLINE_FUNCTION void operator()(double s[3]) const {
    const double rsht = (s[0] * dd[0] + s[1] * dd[1] + s[2] * dd[2]) * rsqinv;
    for (int k = 0; k < 3; ++k) s[k] -= rsht * dd[k];
  }
};

// The same against a plane normal to axis a (separation dist e_a).
template <int a>
struct PlaneProjection {
  double dist, rsqinv;
  KOKKOS_FORCEINLINE_FUNCTION void operator()(double s[3]) const {
    const double rsht = s[a] * dist * rsqinv;
    s[a] -= rsht * dist;
  }
};

// The tangential force fs of a touching contact, pair or wall: gran/hooke's
// damping, or the shear law (increment, projection, kt s + damping scaled by
// polyhertz, Coulomb rescale) updating s. fn_abs = |Fn| as LAMMPS' |ccel r|.
template <class Real, class Projection>
KOKKOS_FORCEINLINE_FUNCTION void tangential_force(const ContactParams& c, double dt, bool update_history,
                                                  Real polyhertz, Real damp_t, Real fn_abs, const Real vtr[3],
                                                  const Projection& project, double s[3], Real fs[3]) {
  if (c.law == ContactLaw::Hooke) {
    damping_tangential(c, damp_t, fn_abs, vtr, fs);
    return;
  }
  if (update_history)
    for (int k = 0; k < 3; ++k) s[k] += static_cast<double>(vtr[k]) * dt;
  // LAMMPS tests |s| != 0 before the projection; the square serves, without a sqrt.
  const double shr2 = s[0] * s[0] + s[1] * s[1] + s[2] * s[2];
  if (update_history) project(s);
  for (int k = 0; k < 3; ++k) fs[k] = -polyhertz * (Real(c.kt) * Real(s[k]) + damp_t * vtr[k]);
  coulomb_limit(c, damp_t, shr2, fn_abs, vtr, s, fs);
}

// The normal part of the law (shared by the frictional and frictionless pair
// variants, so both compute the normal force with the same operations).
template <class Real>
struct PairNormal {
  Real r, rinv, rsqinv, vnnr, overlap, polyhertz, ccel;
};

template <class Real>
KOKKOS_FORCEINLINE_FUNCTION PairNormal<Real> pair_normal(const ContactParams& c,
                                                         const ContactGeometry<Real>& g) {
  PairNormal<Real> n;
  n.r = compat::sqrt(g.rsq);
  n.rinv = Real(1) / n.r;
  n.rsqinv = inverse_square(g.rsq, n.rinv);
  n.vnnr = g.vr[0] * g.d[0] + g.vr[1] * g.d[1] + g.vr[2] * g.d[2];
  // Normal force, stiffness and damping both scaled by sqrt(delta Reff).
  const Real damp = g.meff * Real(c.gamma_n) * n.vnnr * n.rsqinv;
  n.overlap = g.radsum - n.r;
  n.polyhertz = hertz_scale(c, n.overlap, g.reff);
  n.ccel = (Real(c.kn) * n.overlap * n.rinv - damp) * n.polyhertz;
  return n;
}

// Frictionless contact (mu = 0 everywhere, or gran/hooke without gamma_t):
// LAMMPS' tangential force is then exactly zero (the Coulomb limit rescales it to
// 0), so only the normal part is evaluated and no history is kept. The force
// equals frictional_contact's with mu = 0.
template <class Real>
KOKKOS_FORCEINLINE_FUNCTION ContactForce<Real> frictionless_contact(const ContactParams& c,
                                                                    const ContactGeometry<Real>& g) {
  const PairNormal<Real> n = pair_normal(c, g);
  ContactForce<Real> out;
  out.overlap = n.overlap;
  for (int k = 0; k < 3; ++k) {
    out.f[k] = g.d[k] * n.ccel;
    out.n_x_ft[k] = Real(0);
  }
  return out;
}

// Evaluates the contact and updates the stored shear `s` (orientation i relative
// to its partner) exactly as LAMMPS does: increment, projection onto the tangent
// plane, Coulomb rescale (gran/hooke: no shear, s untouched). `update_history` is
// false during run set-up.
template <class Real>
KOKKOS_FORCEINLINE_FUNCTION ContactForce<Real> frictional_contact(const ContactParams& c, double dt,
                                                                  bool update_history,
                                                                  const ContactGeometry<Real>& g,
                                                                  double s[3]) {
  const PairNormal<Real> n = pair_normal(c, g);
  const Real r = n.r, rinv = n.rinv, rsqinv = n.rsqinv, vnnr = n.vnnr;
  const Real overlap = n.overlap, polyhertz = n.polyhertz, ccel = n.ccel;
  const Real* d = g.d;
  Real vt[3];
  for (int k = 0; k < 3; ++k) vt[k] = g.vr[k] - d[k] * vnnr * rsqinv;
  Real wr[3];
  for (int k = 0; k < 3; ++k) wr[k] = g.wsum[k] * rinv;

  // Relative tangential velocity at the contact point.
  Real vtr[3];
  vtr[0] = vt[0] - (d[2] * wr[1] - d[1] * wr[2]);
  vtr[1] = vt[1] - (d[0] * wr[2] - d[2] * wr[0]);
  vtr[2] = vt[2] - (d[1] * wr[0] - d[0] * wr[1]);

  const Real damp_t = g.meff * Real(c.gamma_t);
  const PairProjection project{
      {static_cast<double>(d[0]), static_cast<double>(d[1]), static_cast<double>(d[2])},
      static_cast<double>(rsqinv)};
  Real fs[3];
  tangential_force(c, dt, update_history, polyhertz, damp_t, compat::fabs(ccel * r), vtr, project, s, fs);

  ContactForce<Real> out;
  out.overlap = overlap;
  for (int k = 0; k < 3; ++k) out.f[k] = d[k] * ccel + fs[k];
  out.n_x_ft[0] = rinv * (d[1] * fs[2] - d[2] * fs[1]);
  out.n_x_ft[1] = rinv * (d[2] * fs[0] - d[0] * fs[2]);
  out.n_x_ft[2] = rinv * (d[0] * fs[1] - d[1] * fs[0]);
  return out;
}

// LAMMPS' r = sqrt(rsq) for rsq = dist^2, without the sqrt: in binary floating
// point with rounding to nearest, sqrt(fl(x * x)) is |x| exactly while x * x is a
// normal number (the bounds below keep it one in float and double; a test checks
// the identity). Saves one of the three square roots of a wall contact.
template <class Real>
KOKKOS_FORCEINLINE_FUNCTION Real plane_distance(Real dist, Real rsq) {
  const Real a = compat::fabs(dist);
  return (a > Real(1e-18) && a < Real(1e18)) ? a : compat::sqrt(rsq);
}

// The same law against a plane normal to axis `a` (separation dist along it),
// with the zero components of the separation left out: every operation that
// remains is the one frictional_contact performs, so the result is the same to the bit
// (up to the sign of zeros), at about half the cost. Walls touch nearly every
// sphere of a quasi-2D hopper at every step. The axis is a template parameter so
// that every index is a constant and the small arrays stay in registers.
// Friction = false is a frictionless wall (mu = 0, band included): the tangential
// force is exactly zero, so neither the spin nor the history `s` is used.
template <int a, bool Friction, class Real>
KOKKOS_FORCEINLINE_FUNCTION ContactForce<Real> plane_contact(const ContactParams& c, double dt,
                                                             bool update_history, Real dist, Real radius,
                                                             Real mass, const Real v[3], const Real wsum[3],
                                                             double s[3]) {
  constexpr int b = a == 2 ? 0 : a + 1;  // (a, b, cc) cyclic
  constexpr int cc = b == 2 ? 0 : b + 1;
  const Real rsq = dist * dist;
  const Real r = plane_distance(dist, rsq);
  const Real rinv = Real(1) / r;
  const Real rsqinv = inverse_square(rsq, rinv);
  const Real vnnr = v[a] * dist;
  Real vt[3];
  vt[a] = v[a] - dist * vnnr * rsqinv;
  vt[b] = v[b];
  vt[cc] = v[cc];
  Real wr[3];
  for (int k = 0; k < 3; ++k) wr[k] = wsum[k] * rinv;
  const Real damp = mass * Real(c.gamma_n) * vnnr * rsqinv;
  const Real overlap = radius - r;
  const Real polyhertz = hertz_scale(c, overlap, radius);
  const Real ccel = (Real(c.kn) * overlap * rinv - damp) * polyhertz;
  ContactForce<Real> out;
  out.overlap = overlap;
  if (!Friction) {
    out.f[a] = dist * ccel;
    out.f[b] = out.f[cc] = Real(0);
    out.n_x_ft[0] = out.n_x_ft[1] = out.n_x_ft[2] = Real(0);
    return out;
  }
  Real vtr[3];  // vt + d x wr with d = dist e_a
  vtr[a] = vt[a];
  vtr[b] = vt[b] - dist * wr[cc];
  vtr[cc] = vt[cc] + dist * wr[b];
  const Real damp_t = mass * Real(c.gamma_t);
  const PlaneProjection<a> project{static_cast<double>(dist), static_cast<double>(rsqinv)};
  Real fs[3];
  tangential_force(c, dt, update_history, polyhertz, damp_t, compat::fabs(ccel * r), vtr, project, s, fs);
  out.f[a] = dist * ccel + fs[a];
  out.f[b] = fs[b];
  out.f[cc] = fs[cc];
  out.n_x_ft[a] = Real(0);
  out.n_x_ft[b] = -(rinv * (dist * fs[cc]));
  out.n_x_ft[cc] = rinv * (dist * fs[b]);
  return out;
}

// Runtime-axis entry point: one switch, then the constant-axis kernel above.
template <bool Friction, class Real>
KOKKOS_FORCEINLINE_FUNCTION ContactForce<Real> wall_contact(const ContactParams& c, double dt,
                                                            bool update_history, int axis, Real dist,
                                                            Real radius, Real mass, const Real v[3],
                                                            const Real wsum[3], double s[3]) {
  switch (axis) {
    case 0:
      return plane_contact<0, Friction>(c, dt, update_history, dist, radius, mass, v, wsum, s);
    case 1:
      return plane_contact<1, Friction>(c, dt, update_history, dist, radius, mass, v, wsum, s);
    default:
      return plane_contact<2, Friction>(c, dt, update_history, dist, radius, mass, v, wsum, s);
  }
}

// Signed distance vector component from the nearer plane of a lo/hi pair to the
// coordinate `c` (LAMMPS: dx = c - lo if (c - lo) < (hi - c), else -(hi - c)).
KOKKOS_FORCEINLINE_FUNCTION double wall_offset(const WallParams& w, double c) {
  const double big = 1e300;
  const double del_lo = w.has_lo ? c - w.lo : big;
  const double del_hi = w.has_hi ? w.hi - c : big;
  return del_lo < del_hi ? del_lo : -del_hi;
}

}  // namespace kernels
}  // namespace kdem
