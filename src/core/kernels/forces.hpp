// Force kernels: pair contacts over the half list, then one per-particle pass that
// gathers the partner side, adds gravity and walls, and (optionally) finishes the
// velocity-Verlet step. The summation order is fixed, so results do not depend on
// the number of threads.
#pragma once

#include <Kokkos_Core.hpp>

#include "core/kernels/contact_law.hpp"
#include "core/kernels/replicas.hpp"
#include "kdem/particles.hpp"

namespace kdem {
namespace kernels {

// Compile-time variants of the force and integration kernels, derived from the
// scene once (Engine::compute_forces is the one place that picks them):
//   PairFriction: tangential pair forces, with their shear history;
//   Rotation: any torque at all (pair or wall friction), so spins evolve.
// Without them the kernels neither store, read nor update what cannot change.
template <bool PairFriction, bool Rotation>
struct ForceVariant {
  static_assert(Rotation || !PairFriction, "pair friction makes torques");
  static constexpr bool pair_friction = PairFriction;
  static constexpr bool rotation = Rotation;
};
using AllFeatures = ForceVariant<true, true>;
using FrictionlessPairs = ForceVariant<false, true>;  // walls may still be frictional
using NoFriction = ForceVariant<false, false>;

// Batch-wide step parameters (gravity, walls and the contact law are per replica:
// kernels/replicas.hpp).
struct StepParams {
  double dt;
  bool update_history;  // false during run set-up (LAMMPS: shearupdate = 0)
  bool integrate;       // finish the step (second half kick) after the forces
};

// Pair forces: one work item per listed pair; stores the pair's terms for the
// gather and the largest overlap / smaller radius in max_overlap_out (and per
// replica through scene.record_overlap). Both partners are in one replica.
template <class ExecSpace, class Variant, class Scene, class MemorySpace>
void pair_forces(const ExecSpace& space, const ParticleViews<MemorySpace>& p,
                 const PairList<MemorySpace>& list, const Scene& scene, const StepParams& step,
                 Kokkos::View<double, MemorySpace> max_overlap_out) {
  auto x = p.x, v = p.v, omega = p.omega;
  auto radius = p.radius, mass = p.mass;
  auto flags = p.flags;
  auto owner = list.owner, partner = list.partner;
  auto shear = list.shear;
  auto force_terms = list.force_terms, torque_terms = list.torque_terms;
  auto touch = list.touch;
  const double dt = step.dt;
  const bool update = step.update_history;
  Kokkos::parallel_reduce(
      "kdem::pair_forces", Kokkos::RangePolicy<ExecSpace>(space, 0, list.pairs),
      KOKKOS_LAMBDA(const int k, double& max_overlap) KDEM_INLINE_BODY {
        const int i = owner(k), j = partner(k);
        const ContactParams& contact = scene(i).contact;
        ContactGeometry g;
        g.d[0] = x(i, 0) - x(j, 0);
        g.d[1] = x(i, 1) - x(j, 1);
        g.d[2] = x(i, 2) - x(j, 2);
        g.rsq = g.d[0] * g.d[0] + g.d[1] * g.d[1] + g.d[2] * g.d[2];
        const double ri = radius(i), rj = radius(j);
        g.radsum = ri + rj;
        if (g.rsq >= g.radsum * g.radsum) {
          // Out of contact: the shear resets and the gather skips the pair. Only
          // a pair that was touching writes, so most listed pairs cost one byte.
          if (touch(k)) {
            touch(k) = 0;
            if (Variant::pair_friction)
              for (int c = 0; c < 3; ++c) shear(k, c) = 0.0;
          }
          return;
        }
        const double mi = mass(i), mj = mass(j);
        g.reff = ri * rj / g.radsum;
        g.meff = (flags(i) & kFrozen) ? mj : ((flags(j) & kFrozen) ? mi : mi * mj / (mi + mj));
        for (int c = 0; c < 3; ++c) g.vr[c] = v(i, c) - v(j, c);
        ContactForce cf;
        if (Variant::pair_friction) {
          for (int c = 0; c < 3; ++c) g.wsum[c] = ri * omega(i, c) + rj * omega(j, c);
          double s[3] = {shear(k, 0), shear(k, 1), shear(k, 2)};
          cf = hertz_history(contact, dt, update, g, s);
          for (int c = 0; c < 3; ++c) {
            shear(k, c) = s[c];
            torque_terms(k, c) = cf.n_x_ft[c];
          }
        } else {
          cf = hertz_frictionless(contact, g);
        }
        touch(k) = 1;
        for (int c = 0; c < 3; ++c) force_terms(k, c) = cf.f[c];
        const double ratio = cf.overlap / (ri < rj ? ri : rj);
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
                   Kokkos::View<double, MemorySpace> max_overlap_out) {
  auto v = p.v, x = p.x, omega = p.omega, force = p.force, torque = p.torque;
  auto radius = p.radius, mass = p.mass;
  auto flags = p.flags;
  auto wall_shear = p.wall_shear;
  auto g_offsets = list.gather_offsets;
  auto g_code = list.gather_code;
  auto touch = list.touch;
  auto force_terms = list.force_terms, torque_terms = list.torque_terms;
  const StepParams st = step;
  Kokkos::parallel_reduce(
      "kdem::finish_forces", Kokkos::RangePolicy<ExecSpace>(space, 0, p.count),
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
          if (!touch(k)) continue;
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
        for (int w = 0; w < ws.count; ++w) {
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
          const double vi[3] = {v(i, 0), v(i, 1), v(i, 2)};
          ContactForce cf;
          if (frictional) {
            const double wsum[3] = {ri * omega(i, 0), ri * omega(i, 1), ri * omega(i, 2)};
            double s[3] = {wall_shear(i, col), wall_shear(i, col + 1), wall_shear(i, col + 2)};
            ContactParams law = wall.contact;
            if (wall.has_band && x(i, 1) < wall.band_below_y) law.mu = wall.band_mu;
            cf = hertz_plane<true>(law, st.dt, st.update_history, wall.axis, dist, ri, mi, vi, wsum, s);
            for (int c = 0; c < 3; ++c) wall_shear(i, col + c) = s[c];
            tx -= ri * cf.n_x_ft[0];
            ty -= ri * cf.n_x_ft[1];
            tz -= ri * cf.n_x_ft[2];
          } else {
            cf = hertz_plane<false>(wall.contact, st.dt, st.update_history, wall.axis, dist, ri, mi, vi, vi,
                                    nullptr);
          }
          fx += cf.f[0];
          fy += cf.f[1];
          fz += cf.f[2];
          const double ratio = cf.overlap / ri;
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
