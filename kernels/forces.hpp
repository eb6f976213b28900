// Force kernels: pair contacts over the half list, then one per-particle pass that
// gathers the partner side, adds gravity and walls, and (optionally) finishes the
// velocity-Verlet step. The summation order is fixed, so results do not depend on
// the number of threads.
#pragma once

#include <Kokkos_Core.hpp>

#include "kdem/particles.hpp"
#include "kernels/contact_law.hpp"

namespace kdem {
namespace kernels {

struct StepParams {
  double dt;
  bool update_history;  // false during run set-up (LAMMPS: shearupdate = 0)
  bool integrate;       // finish the step (second half kick) after the forces
  double gravity[3];
};

// Pair forces: one work item per listed pair; stores the pair's terms for the
// gather and the largest overlap / smaller radius in max_overlap_out.
template <class ExecSpace, class MemorySpace>
void pair_forces(const ParticleViews<MemorySpace>& p, const PairList<MemorySpace>& list,
                 const ContactParams& contact, const StepParams& step,
                 Kokkos::View<double, MemorySpace> max_overlap_out) {
  auto x = p.x, v = p.v, omega = p.omega;
  auto radius = p.radius, mass = p.mass;
  auto flags = p.flags;
  auto owner = list.owner, partner = list.partner;
  auto shear = list.shear;
  auto terms = list.contact_terms;
  auto touch = list.touch;
  const double dt = step.dt;
  const bool update = step.update_history;
  Kokkos::parallel_reduce(
      "kdem::pair_forces", Kokkos::RangePolicy<ExecSpace>(0, list.pairs),
      KOKKOS_LAMBDA(const int k, double& max_overlap) {
        const int i = owner(k), j = partner(k);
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
            for (int c = 0; c < 3; ++c) shear(k, c) = 0.0;
          }
          return;
        }
        const double mi = mass(i), mj = mass(j);
        g.reff = ri * rj / g.radsum;
        g.meff = (flags(i) & kFrozen) ? mj : ((flags(j) & kFrozen) ? mi : mi * mj / (mi + mj));
        for (int c = 0; c < 3; ++c) {
          g.vr[c] = v(i, c) - v(j, c);
          g.wsum[c] = ri * omega(i, c) + rj * omega(j, c);
        }
        double s[3] = {shear(k, 0), shear(k, 1), shear(k, 2)};
        const ContactForce cf = hertz_history(contact, dt, update, g, s);
        touch(k) = 1;
        for (int c = 0; c < 3; ++c) shear(k, c) = s[c];
        for (int c = 0; c < 3; ++c) {
          terms(k, c) = cf.f[c];
          terms(k, 3 + c) = cf.n_x_ft[c];
        }
        const double ratio = cf.overlap / (ri < rj ? ri : rj);
        if (ratio > max_overlap) max_overlap = ratio;
      },
      Kokkos::Max<double>(max_overlap_out));
}

// Per particle: the sum of its contacts in partner-id order, gravity, walls,
// freeze; then the second half kick when step.integrate. Stores the largest wall overlap / radius in overlap
// in wall_overlap.
template <class ExecSpace, class MemorySpace>
void finish_forces(const ParticleViews<MemorySpace>& p, const PairList<MemorySpace>& list,
                   const WallSet& walls, const StepParams& step,
                   Kokkos::View<double, MemorySpace> max_overlap_out) {
  auto v = p.v, x = p.x, omega = p.omega, force = p.force, torque = p.torque;
  auto radius = p.radius, mass = p.mass;
  auto flags = p.flags;
  auto wall_shear = p.wall_shear;
  auto g_offsets = list.gather_offsets;
  auto g_code = list.gather_code;
  auto touch = list.touch;
  auto terms = list.contact_terms;
  const StepParams st = step;
  const WallSet ws = walls;
  Kokkos::parallel_reduce(
      "kdem::finish_forces", Kokkos::RangePolicy<ExecSpace>(0, p.count),
      KOKKOS_LAMBDA(const int i, double& max_overlap) {
        if (flags(i) & kFrozen) {  // LAMMPS fix freeze: no force, no torque, no motion
          for (int c = 0; c < 3; ++c) force(i, c) = torque(i, c) = 0.0;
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
            fx -= terms(k, 0);
            fy -= terms(k, 1);
            fz -= terms(k, 2);
          } else {
            fx += terms(k, 0);
            fy += terms(k, 1);
            fz += terms(k, 2);
          }
          tx -= ri * terms(k, 3);
          ty -= ri * terms(k, 4);
          tz -= ri * terms(k, 5);
        }
        fx += mi * st.gravity[0];
        fy += mi * st.gravity[1];
        fz += mi * st.gravity[2];
        for (int w = 0; w < ws.count; ++w) {
          const WallParams& wall = ws.wall[w];
          const double dist = wall_offset(wall, x(i, wall.axis));
          if (dist * dist > ri * ri) {  // LAMMPS 20220106: contact if rsq <= R^2
            // History resets out of contact; write only when there is one to reset.
            if (wall_shear(i, 3 * w) != 0.0 || wall_shear(i, 3 * w + 1) != 0.0 ||
                wall_shear(i, 3 * w + 2) != 0.0)
              for (int c = 0; c < 3; ++c) wall_shear(i, 3 * w + c) = 0.0;
            continue;
          }
          if (dist == 0.0) continue;  // centre on the plane: normal undefined (LAMMPS divides by 0)
          const double vi[3] = {v(i, 0), v(i, 1), v(i, 2)};
          const double wsum[3] = {ri * omega(i, 0), ri * omega(i, 1), ri * omega(i, 2)};
          double s[3] = {wall_shear(i, 3 * w), wall_shear(i, 3 * w + 1), wall_shear(i, 3 * w + 2)};
          ContactParams law = wall.contact;
          if (wall.has_band && x(i, 1) < wall.band_below_y) law.mu = wall.band_mu;
          const ContactForce cf =
              hertz_history_plane(law, st.dt, st.update_history, wall.axis, dist, ri, mi, vi, wsum, s);
          for (int c = 0; c < 3; ++c) wall_shear(i, 3 * w + c) = s[c];
          fx += cf.f[0];
          fy += cf.f[1];
          fz += cf.f[2];
          tx -= ri * cf.n_x_ft[0];
          ty -= ri * cf.n_x_ft[1];
          tz -= ri * cf.n_x_ft[2];
          const double ratio = cf.overlap / ri;
          if (ratio > max_overlap) max_overlap = ratio;
        }
        force(i, 0) = fx;
        force(i, 1) = fy;
        force(i, 2) = fz;
        torque(i, 0) = tx;
        torque(i, 1) = ty;
        torque(i, 2) = tz;
        if (st.integrate) {
          const double dtfm = 0.5 * st.dt / mi;
          const double dtirot = 0.5 * st.dt / (0.4 * mi * ri * ri);
          v(i, 0) += dtfm * fx;
          v(i, 1) += dtfm * fy;
          v(i, 2) += dtfm * fz;
          omega(i, 0) += dtirot * tx;
          omega(i, 1) += dtirot * ty;
          omega(i, 2) += dtirot * tz;
        }
      },
      Kokkos::Max<double>(max_overlap_out));
}

}  // namespace kernels
}  // namespace kdem
