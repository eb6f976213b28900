// Force kernels: pair contacts over the half list, then one per-particle pass that
// gathers the partner side, adds gravity and walls, and (optionally) finishes the
// velocity-Verlet step. The summation order is fixed, so results do not depend on
// the number of threads.
#pragma once

#include <Kokkos_Core.hpp>

#include "core/kernels/contact_law.hpp"
#include "core/kernels/policy.hpp"
#include "core/kernels/replicas.hpp"
#include "kdem/particles.hpp"

namespace kdem {
namespace kernels {

// Compile-time variants of the force and integration kernels, derived from the
// scene once (Engine::compute_forces is the one place that picks them):
//   PairFriction: tangential pair forces, with their shear history;
//   Rotation: any torque at all (pair or wall friction), so spins evolve.
//   Real: the type of each contact's geometry and force (run.precision: double,
//   or float for "mixed"; contact_law.hpp).
// Without them the kernels neither store, read nor update what cannot change.
template <bool PairFriction, bool Rotation, class Real = double>
struct ForceVariant {
  static_assert(Rotation || !PairFriction, "pair friction makes torques");
  static constexpr bool pair_friction = PairFriction;
  static constexpr bool rotation = Rotation;
  using real = Real;
};
template <class Real>
using AllFeatures = ForceVariant<true, true, Real>;
template <class Real>
using FrictionlessPairs = ForceVariant<false, true, Real>;  // walls may still be frictional
template <class Real>
using NoFriction = ForceVariant<false, false, Real>;

// Batch-wide step parameters (gravity, walls and the contact law are per replica:
// kernels/replicas.hpp).
struct StepParams {
  double dt;
  bool update_history;  // false during run set-up (LAMMPS: shearupdate = 0)
  bool integrate;       // finish the step (second half kick) after the forces
};

// The separation of pair (i, j) and the sum of their radii. The differences of
// the double positions and radii are taken before rounding to Real, so a float
// contact keeps the separation's full relative accuracy.
template <class Real, class Particles>
KOKKOS_FORCEINLINE_FUNCTION ContactGeometry<Real> pair_geometry(const Particles& p, int i, int j) {
  ContactGeometry<Real> g;
  g.d[0] = Real(p.x(i, 0) - p.x(j, 0));
  g.d[1] = Real(p.x(i, 1) - p.x(j, 1));
  g.d[2] = Real(p.x(i, 2) - p.x(j, 2));
  g.rsq = g.d[0] * g.d[0] + g.d[1] * g.d[1] + g.d[2] * g.d[2];
  g.radsum = Real(p.radius(i) + p.radius(j));
  return g;
}

// The law of a touching pair: completes g (reduced radius and mass from the
// list, relative motion), updates the shear s (pair friction) and returns the
// contact.
template <class Variant, class Particles>
KOKKOS_FORCEINLINE_FUNCTION ContactForce<typename Variant::real> pair_contact(
    const Particles& p, int i, int j, double reff, double meff, const ContactParams& contact,
    const StepParams& step, ContactGeometry<typename Variant::real>& g, double s[3]) {
  using Real = typename Variant::real;
  const Real ri = Real(p.radius(i)), rj = Real(p.radius(j));
  g.reff = Real(reff);
  g.meff = Real(meff);
  for (int c = 0; c < 3; ++c) g.vr[c] = Real(p.v(i, c) - p.v(j, c));
  if (Variant::pair_friction) {
    for (int c = 0; c < 3; ++c) g.wsum[c] = ri * Real(p.omega(i, c)) + rj * Real(p.omega(j, c));
    return frictional_contact(contact, step.dt, step.update_history, g, s);
  }
  return frictionless_contact(contact, g);
}

// Pair forces: one work item per listed pair; stores the pair's terms for the
// gather and the largest overlap / smaller radius in max_overlap_out (and per
// replica through scene.record_overlap). Both partners are in one replica.
// (Vectorising this loop over pairs was measured slower on this machine's CPU:
// docs/performance.md.)
template <class ExecSpace, class Variant, class Scene, class MemorySpace>
void pair_forces(const ExecSpace& space, const ParticleViews<MemorySpace>& p,
                 const PairList<MemorySpace>& list, const Scene& scene, const StepParams& step,
                 Kokkos::View<double, MemorySpace> max_overlap_out) {
  const ParticleViews<MemorySpace> pv = p;
  auto owner = list.owner, partner = list.partner;
  auto shear = list.shear;
  auto force_terms = list.force_terms, torque_terms = list.torque_terms;
  auto touch = list.touch;
  auto reduced = list.reduced;
  const StepParams st = step;
  Kokkos::parallel_reduce(
      "kdem::pair_forces", step_range(space, list.pairs),
      KOKKOS_LAMBDA(const int k, double& max_overlap) KDEM_INLINE_BODY {
        const int i = owner(k), j = partner(k);
        using Real = typename Variant::real;
        ContactGeometry<Real> g = pair_geometry<Real>(pv, i, j);
        if (g.rsq >= g.radsum * g.radsum) {
          // Out of contact: the shear and the terms reset (the gather adds the
          // zero terms). Only a pair that was touching writes, so most listed
          // pairs cost one byte.
          if (touch(k)) {
            touch(k) = 0;
            for (int c = 0; c < 3; ++c) force_terms(k, c) = 0.0;
            if (Variant::pair_friction)
              for (int c = 0; c < 3; ++c) {
                shear(k, c) = 0.0;
                torque_terms(k, c) = 0.0;
              }
          }
          return;
        }
        double s[3] = {0.0, 0.0, 0.0};
        if (Variant::pair_friction)
          for (int c = 0; c < 3; ++c) s[c] = shear(k, c);
        const ContactForce<Real> cf =
            pair_contact<Variant>(pv, i, j, reduced(k, 0), reduced(k, 1), scene(i).contact, st, g, s);
        if (Variant::pair_friction)
          for (int c = 0; c < 3; ++c) {
            shear(k, c) = s[c];
            torque_terms(k, c) = static_cast<double>(cf.n_x_ft[c]);
          }
        touch(k) = 1;
        for (int c = 0; c < 3; ++c) force_terms(k, c) = static_cast<double>(cf.f[c]);
        const double ri = pv.radius(i), rj = pv.radius(j);
        const double ratio = static_cast<double>(cf.overlap) / (ri < rj ? ri : rj);
        if (ratio > max_overlap) max_overlap = ratio;
        scene.record_overlap(i, ratio);
      },
      Kokkos::Max<double, MemorySpace>(max_overlap_out));
}

// Per particle: the sum of its contacts in partner-id order, gravity, walls,
// freeze; then the second half kick when step.integrate. Stores the largest wall
// overlap / radius in max_overlap_out. A wall with history_column < 0 is
// frictionless (its own compile-time variant of the law).
template <class ExecSpace, class Variant, class Scene, class MemorySpace>
void finish_forces(const ExecSpace& space, const ParticleViews<MemorySpace>& p,
                   const PairList<MemorySpace>& list, const Scene& scene, const StepParams& step,
                   Kokkos::View<std::uint8_t*, MemorySpace> wall_reach,
                   Kokkos::View<double, MemorySpace> max_overlap_out) {
  auto v = p.v, x = p.x, omega = p.omega, force = p.force, torque = p.torque;
  auto radius = p.radius, mass = p.mass;
  auto flags = p.flags;
  auto wall_shear = p.wall_shear;
  auto g_offsets = list.gather_offsets;
  auto g_code = list.gather_code;
  auto force_terms = list.force_terms, torque_terms = list.torque_terms;
  const StepParams st = step;
  Kokkos::parallel_reduce(
      "kdem::finish_forces", step_range(space, p.count),
      KOKKOS_LAMBDA(const int i, double& max_overlap) KDEM_INLINE_BODY {
        if (flags(i) & kFrozen) {  // LAMMPS fix freeze: no force, no torque, no motion
          for (int c = 0; c < 3; ++c) force(i, c) = 0.0;
          if (Variant::rotation)
            for (int c = 0; c < 3; ++c) torque(i, c) = 0.0;
          return;
        }
        const double ri = radius(i), mi = mass(i);
        // Named scalars, not arrays: an accumulator array spilled to the stack and
        // then read back as one vector stalls on store forwarding (seen in perf).
        double fx = 0.0, fy = 0.0, fz = 0.0, tx = 0.0, ty = 0.0, tz = 0.0;
        for (int q = g_offsets(i); q < g_offsets(i + 1); ++q) {
          const int code = g_code(q), k = code >> 1;
          // A pair out of contact has +0 terms (never read as a branch, which the
          // mix of touching and separated pairs made mispredict). Adding +0 changes
          // no bit: each sum starts at +0 and so is never -0.
          // j's force is the exact negation of i's: f - a == f + (-a) in IEEE.
          if (code & 1) {
            fx -= force_terms(k, 0);
            fy -= force_terms(k, 1);
            fz -= force_terms(k, 2);
          } else {
            fx += force_terms(k, 0);
            fy += force_terms(k, 1);
            fz += force_terms(k, 2);
          }
          if (Variant::pair_friction) {
            tx -= ri * torque_terms(k, 0);
            ty -= ri * torque_terms(k, 1);
            tz -= ri * torque_terms(k, 2);
          }
        }
        const ReplicaParams& rp = scene(i);
        const WallSet& ws = rp.walls;
        fx += mi * rp.gravity[0];
        fy += mi * rp.gravity[1];
        fz += mi * rp.gravity[2];
        const unsigned reach = wall_reach(i);
        for (int w = 0; w < ws.count; ++w) {
          // A wall out of reach since the list build cannot touch, and has no
          // history to reset (mark_wall_reach): skipping it changes no bit.
          if (!(reach & (1u << w))) continue;
          const WallParams& wall = ws.wall[w];
          const double dist = wall_offset(wall, x(i, wall.axis));
          const int col = wall.history_column;
          const bool frictional = Variant::rotation && col >= 0;
          if (dist * dist > ri * ri) {  // LAMMPS 20220106: contact if rsq <= R^2
            // History resets out of contact; write only when there is one to reset.
            if (frictional &&
                (wall_shear(i, col) != 0.0 || wall_shear(i, col + 1) != 0.0 || wall_shear(i, col + 2) != 0.0))
              for (int c = 0; c < 3; ++c) wall_shear(i, col + c) = 0.0;
            continue;
          }
          if (dist == 0.0) continue;  // centre on the plane: normal undefined (LAMMPS divides by 0)
          using Real = typename Variant::real;
          const Real vi[3] = {Real(v(i, 0)), Real(v(i, 1)), Real(v(i, 2))};
          const Real dist_r = Real(dist), ri_r = Real(ri), mi_r = Real(mi);
          ContactForce<Real> cf;
          if (frictional) {
            const Real wsum[3] = {ri_r * Real(omega(i, 0)), ri_r * Real(omega(i, 1)),
                                  ri_r * Real(omega(i, 2))};
            double s[3] = {wall_shear(i, col), wall_shear(i, col + 1), wall_shear(i, col + 2)};
            ContactParams law = wall.contact;
            if (wall.has_band && x(i, 1) < wall.band_below_y) law.mu = wall.band_mu;
            cf =
                wall_contact<true>(law, st.dt, st.update_history, wall.axis, dist_r, ri_r, mi_r, vi, wsum, s);
            for (int c = 0; c < 3; ++c) wall_shear(i, col + c) = s[c];
            tx -= ri * static_cast<double>(cf.n_x_ft[0]);
            ty -= ri * static_cast<double>(cf.n_x_ft[1]);
            tz -= ri * static_cast<double>(cf.n_x_ft[2]);
          } else {
            cf = wall_contact<false>(wall.contact, st.dt, st.update_history, wall.axis, dist_r, ri_r, mi_r,
                                     vi, vi, nullptr);
          }
          fx += static_cast<double>(cf.f[0]);
          fy += static_cast<double>(cf.f[1]);
          fz += static_cast<double>(cf.f[2]);
          const double ratio = static_cast<double>(cf.overlap) / ri;
          if (ratio > max_overlap) max_overlap = ratio;
          scene.record_overlap(i, ratio);
        }
        force(i, 0) = fx;
        force(i, 1) = fy;
        force(i, 2) = fz;
        if (Variant::rotation) {
          torque(i, 0) = tx;
          torque(i, 1) = ty;
          torque(i, 2) = tz;
        }
        if (st.integrate) {
          const double dtfm = 0.5 * st.dt / mi;
          v(i, 0) += dtfm * fx;
          v(i, 1) += dtfm * fy;
          v(i, 2) += dtfm * fz;
          if (Variant::rotation) {
            const double dtirot = 0.5 * st.dt / (0.4 * mi * ri * ri);
            omega(i, 0) += dtirot * tx;
            omega(i, 1) += dtirot * ty;
            omega(i, 2) += dtirot * tz;
          }
        }
      },
      Kokkos::Max<double, MemorySpace>(max_overlap_out));
}

}  // namespace kernels
}  // namespace kdem
