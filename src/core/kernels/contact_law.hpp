// The Hertz-history contact law of LAMMPS gran/hertz/history and
// fix wall/gran hertz/history (version 20220106), shared by pairs and walls.
#pragma once

#include "kdem/compat.hpp"
#include "kdem/types.hpp"

namespace kdem {
namespace kernels {

// Every function here is force-inlined: they run once per contact in the force
// kernels, and GCC stopped inlining them (and the kernels' bodies) once the
// compile-time variants multiplied the instantiations, costing ~25% (perf).

struct ContactGeometry {
  double d[3];     // separation vector, from partner (or wall) to particle i
  double rsq;      // |d|^2, strictly positive and below radsum^2
  double radsum;   // Ri + Rj (pair) or R (wall)
  double reff;     // Ri Rj / (Ri + Rj) (pair) or R (wall)
  double meff;     // effective mass (mobile mass against frozen or wall)
  double vr[3];    // vi - vj (pair) or v (wall at rest)
  double wsum[3];  // Ri wi + Rj wj (pair) or R w (wall)
};

struct ContactForce {
  double overlap;    // radsum - r
  double f[3];       // force on i (the partner receives -f)
  double n_x_ft[3];  // n x F_t: torque on i is -Ri times this, on j -Rj times this
};

// The Coulomb limit |Ft| <= mu |Fn| with LAMMPS' rescale of the stored shear.
// Compared squared so that sticking contacts need no sqrt.
KOKKOS_FORCEINLINE_FUNCTION void coulomb_limit(const ContactParams& c, double damp_t, double shr2,
                                               double fn_abs, const double vtr[3], double s[3],
                                               double fs[3]) {
  const double fs2 = fs[0] * fs[0] + fs[1] * fs[1] + fs[2] * fs[2];
  const double fn = c.mu * fn_abs;
  if (fs2 > fn * fn) {
    if (shr2 != 0.0) {
      const double scale = fn / compat::sqrt(fs2);
      // LAMMPS divides by kt here; with no tangential damping the term is zero, and
      // kdem keeps it zero (not 0/0) when kt = 0.
      const double lag = c.gamma_t > 0.0 ? damp_t / c.kt : 0.0;
      for (int k = 0; k < 3; ++k) {
        s[k] = scale * (s[k] + lag * vtr[k]) - lag * vtr[k];
        fs[k] *= scale;
      }
    } else {
      fs[0] = fs[1] = fs[2] = 0.0;
    }
  }
}

// The normal part of the law (shared by the frictional and frictionless pair
// variants, so both compute the normal force with the same operations).
struct PairNormal {
  double r, rinv, rsqinv, vnnr, overlap, polyhertz, ccel;
};

KOKKOS_FORCEINLINE_FUNCTION PairNormal hertz_pair_normal(const ContactParams& c, const ContactGeometry& g) {
  PairNormal n;
  n.r = compat::sqrt(g.rsq);
  n.rinv = 1.0 / n.r;
  n.rsqinv = 1.0 / g.rsq;
  n.vnnr = g.vr[0] * g.d[0] + g.vr[1] * g.d[1] + g.vr[2] * g.d[2];
  // Normal force, stiffness and damping both scaled by sqrt(delta Reff).
  const double damp = g.meff * c.gamma_n * n.vnnr * n.rsqinv;
  n.overlap = g.radsum - n.r;
  n.polyhertz = compat::sqrt(n.overlap * g.reff);
  n.ccel = (c.kn * n.overlap * n.rinv - damp) * n.polyhertz;
  return n;
}

// Frictionless contact (mu = 0 everywhere): LAMMPS' tangential force is then
// exactly zero (the Coulomb limit rescales it to 0), so only the normal part is
// evaluated and no history is kept. The force equals hertz_history's with mu = 0.
KOKKOS_FORCEINLINE_FUNCTION ContactForce hertz_frictionless(const ContactParams& c,
                                                            const ContactGeometry& g) {
  const PairNormal n = hertz_pair_normal(c, g);
  ContactForce out;
  out.overlap = n.overlap;
  for (int k = 0; k < 3; ++k) {
    out.f[k] = g.d[k] * n.ccel;
    out.n_x_ft[k] = 0.0;
  }
  return out;
}

// Evaluates the contact and updates the stored shear `s` (orientation i relative
// to its partner) exactly as LAMMPS does: increment, projection onto the tangent
// plane, Coulomb rescale. `update_history` is false during run set-up.
KOKKOS_FORCEINLINE_FUNCTION ContactForce hertz_history(const ContactParams& c, double dt, bool update_history,
                                                       const ContactGeometry& g, double s[3]) {
  const PairNormal n = hertz_pair_normal(c, g);
  const double r = n.r, rinv = n.rinv, rsqinv = n.rsqinv, vnnr = n.vnnr;
  const double overlap = n.overlap, polyhertz = n.polyhertz, ccel = n.ccel;
  const double* d = g.d;
  double vt[3];
  for (int k = 0; k < 3; ++k) vt[k] = g.vr[k] - d[k] * vnnr * rsqinv;
  double wr[3];
  for (int k = 0; k < 3; ++k) wr[k] = g.wsum[k] * rinv;

  // Relative tangential velocity at the contact point.
  double vtr[3];
  vtr[0] = vt[0] - (d[2] * wr[1] - d[1] * wr[2]);
  vtr[1] = vt[1] - (d[0] * wr[2] - d[2] * wr[0]);
  vtr[2] = vt[2] - (d[1] * wr[0] - d[0] * wr[1]);

  if (update_history)
    for (int k = 0; k < 3; ++k) s[k] += vtr[k] * dt;
  // LAMMPS tests |s| != 0 before the projection; the square serves, without a sqrt.
  const double shr2 = s[0] * s[0] + s[1] * s[1] + s[2] * s[2];
  const double rsht = (s[0] * d[0] + s[1] * d[1] + s[2] * d[2]) * rsqinv;
  if (update_history)
    for (int k = 0; k < 3; ++k) s[k] -= rsht * d[k];

  const double damp_t = g.meff * c.gamma_t;
  double fs[3];
  for (int k = 0; k < 3; ++k) fs[k] = -polyhertz * (c.kt * s[k] + damp_t * vtr[k]);

  coulomb_limit(c, damp_t, shr2, compat::fabs(ccel * r), vtr, s, fs);

  ContactForce out;
  out.overlap = overlap;
  for (int k = 0; k < 3; ++k) out.f[k] = d[k] * ccel + fs[k];
  out.n_x_ft[0] = rinv * (d[1] * fs[2] - d[2] * fs[1]);
  out.n_x_ft[1] = rinv * (d[2] * fs[0] - d[0] * fs[2]);
  out.n_x_ft[2] = rinv * (d[0] * fs[1] - d[1] * fs[0]);
  return out;
}

// The same law against a plane normal to axis `a` (separation dist along it),
// with the zero components of the separation left out: every operation that
// remains is the one hertz_history performs, so the result is the same to the bit
// (up to the sign of zeros), at about half the cost. Walls touch nearly every
// sphere of a quasi-2D hopper at every step. The axis is a template parameter so
// that every index is a constant and the small arrays stay in registers.
// Friction = false is a frictionless wall (mu = 0, band included): the tangential
// force is exactly zero, so neither the spin nor the history `s` is used.
template <int a, bool Friction>
KOKKOS_FORCEINLINE_FUNCTION ContactForce hertz_history_plane(const ContactParams& c, double dt,
                                                             bool update_history, double dist, double radius,
                                                             double mass, const double v[3],
                                                             const double wsum[3], double s[3]) {
  constexpr int b = a == 2 ? 0 : a + 1;  // (a, b, cc) cyclic
  constexpr int cc = b == 2 ? 0 : b + 1;
  const double rsq = dist * dist;
  const double r = compat::sqrt(rsq);
  const double rinv = 1.0 / r;
  const double rsqinv = 1.0 / rsq;
  const double vnnr = v[a] * dist;
  double vt[3];
  vt[a] = v[a] - dist * vnnr * rsqinv;
  vt[b] = v[b];
  vt[cc] = v[cc];
  double wr[3];
  for (int k = 0; k < 3; ++k) wr[k] = wsum[k] * rinv;
  const double damp = mass * c.gamma_n * vnnr * rsqinv;
  const double overlap = radius - r;
  const double polyhertz = compat::sqrt(overlap * radius);
  const double ccel = (c.kn * overlap * rinv - damp) * polyhertz;
  ContactForce out;
  out.overlap = overlap;
  if (!Friction) {
    out.f[a] = dist * ccel;
    out.f[b] = out.f[cc] = 0.0;
    out.n_x_ft[0] = out.n_x_ft[1] = out.n_x_ft[2] = 0.0;
    return out;
  }
  double vtr[3];  // vt + d x wr with d = dist e_a
  vtr[a] = vt[a];
  vtr[b] = vt[b] - dist * wr[cc];
  vtr[cc] = vt[cc] + dist * wr[b];
  if (update_history)
    for (int k = 0; k < 3; ++k) s[k] += vtr[k] * dt;
  const double shr2 = s[0] * s[0] + s[1] * s[1] + s[2] * s[2];
  const double rsht = s[a] * dist * rsqinv;
  if (update_history) s[a] -= rsht * dist;
  const double damp_t = mass * c.gamma_t;
  double fs[3];
  for (int k = 0; k < 3; ++k) fs[k] = -polyhertz * (c.kt * s[k] + damp_t * vtr[k]);
  coulomb_limit(c, damp_t, shr2, compat::fabs(ccel * r), vtr, s, fs);
  out.f[a] = dist * ccel + fs[a];
  out.f[b] = fs[b];
  out.f[cc] = fs[cc];
  out.n_x_ft[a] = 0.0;
  out.n_x_ft[b] = -(rinv * (dist * fs[cc]));
  out.n_x_ft[cc] = rinv * (dist * fs[b]);
  return out;
}

// Runtime-axis entry point: one switch, then the constant-axis kernel above.
template <bool Friction>
KOKKOS_FORCEINLINE_FUNCTION ContactForce hertz_plane(const ContactParams& c, double dt, bool update_history,
                                                     int axis, double dist, double radius, double mass,
                                                     const double v[3], const double wsum[3], double s[3]) {
  switch (axis) {
    case 0:
      return hertz_history_plane<0, Friction>(c, dt, update_history, dist, radius, mass, v, wsum, s);
    case 1:
      return hertz_history_plane<1, Friction>(c, dt, update_history, dist, radius, mass, v, wsum, s);
    default:
      return hertz_history_plane<2, Friction>(c, dt, update_history, dist, radius, mass, v, wsum, s);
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
