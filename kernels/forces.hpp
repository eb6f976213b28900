// Force kernels: pair contacts over the half list, then one per-particle pass that
// gathers the partner side, adds gravity and walls, and (optionally) finishes the
// velocity-Verlet step. The summation order is fixed, so results do not depend on
// the number of threads.
#pragma once

#include "kdem/particles.hpp"
#include "kernels/contact_law.hpp"

#include <Kokkos_Core.hpp>

namespace kdem {
namespace kernels {

struct StepParams {
  double dt;
  bool update_history;  // false during run set-up (LAMMPS: shearupdate = 0)
  bool integrate;       // finish the step (second half kick) after the forces
  double gravity[3];
};

// Pair forces. Row owner i accumulates its own sum (written to force/torque),
// the pair's terms are stored for the partner's gather. Stores the largest
// overlap / smaller radius in overlap in pair_overlap.
template <class ExecSpace, class MemorySpace>
void pair_forces(const ParticleViews<MemorySpace>& p, const PairList<MemorySpace>& list,
                 const ContactParams& contact, const StepParams& step,
                 Kokkos::View<double, MemorySpace> max_overlap_out) {
  auto x = p.x, v = p.v, omega = p.omega, force = p.force, torque = p.torque;
  auto radius = p.radius, mass = p.mass;
  auto flags = p.flags;
  auto offsets = list.offsets, partner = list.partner;
  auto shear = list.shear, pair_force = list.pair_force, pair_n_x_ft = list.pair_n_x_ft;
  const double dt = step.dt;
  const bool update = step.update_history;
  Kokkos::parallel_reduce(
      "kdem::pair_forces", Kokkos::RangePolicy<ExecSpace>(0, p.count),
      KOKKOS_LAMBDA(const int i, double& max_overlap) {
        double fi[3] = {0, 0, 0}, ti[3] = {0, 0, 0};
        const double ri = radius(i), mi = mass(i);
        const bool frozen_i = (flags(i) & kFrozen) != 0;
        for (int k = offsets(i); k < offsets(i + 1); ++k) {
          const int j = partner(k);
          ContactGeometry g;
          g.d[0] = x(i, 0) - x(j, 0);
          g.d[1] = x(i, 1) - x(j, 1);
          g.d[2] = x(i, 2) - x(j, 2);
          g.rsq = g.d[0] * g.d[0] + g.d[1] * g.d[1] + g.d[2] * g.d[2];
          const double rj = radius(j);
          g.radsum = ri + rj;
          if (g.rsq >= g.radsum * g.radsum) {
            for (int c = 0; c < 3; ++c) {
              shear(k, c) = 0.0;
              pair_force(k, c) = 0.0;
              pair_n_x_ft(k, c) = 0.0;
            }
            continue;
          }
          const double mj = mass(j);
          g.reff = ri * rj / g.radsum;
          g.meff = frozen_i ? mj : ((flags(j) & kFrozen) ? mi : mi * mj / (mi + mj));
          for (int c = 0; c < 3; ++c) {
            g.vr[c] = v(i, c) - v(j, c);
            g.wsum[c] = ri * omega(i, c) + rj * omega(j, c);
          }
          double s[3] = {shear(k, 0), shear(k, 1), shear(k, 2)};
          const ContactForce cf = hertz_history(contact, dt, update, g, s);
          for (int c = 0; c < 3; ++c) {
            shear(k, c) = s[c];
            pair_force(k, c) = cf.f[c];
            pair_n_x_ft(k, c) = cf.n_x_ft[c];
            fi[c] += cf.f[c];
            ti[c] -= ri * cf.n_x_ft[c];
          }
          const double ratio = (g.radsum - compat::sqrt(g.rsq)) / (ri < rj ? ri : rj);
          if (ratio > max_overlap) max_overlap = ratio;
        }
        for (int c = 0; c < 3; ++c) {
          force(i, c) = fi[c];
          torque(i, c) = ti[c];
        }
      },
      Kokkos::Max<double>(max_overlap_out));
}

// Partner-side gather, gravity, walls, freeze; then the second half kick when
// step.integrate. Stores the largest wall overlap / radius in overlap in wall_overlap.
template <class ExecSpace, class MemorySpace>
void finish_forces(const ParticleViews<MemorySpace>& p, const PairList<MemorySpace>& list,
                   const WallSet& walls, const StepParams& step,
                   Kokkos::View<double, MemorySpace> max_overlap_out) {
  auto v = p.v, x = p.x, omega = p.omega, force = p.force, torque = p.torque;
  auto radius = p.radius, mass = p.mass;
  auto flags = p.flags;
  auto wall_shear = p.wall_shear;
  auto t_offsets = list.t_offsets, t_pair = list.t_pair;
  auto pair_force = list.pair_force, pair_n_x_ft = list.pair_n_x_ft;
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
        double f[3] = {force(i, 0), force(i, 1), force(i, 2)};
        double t[3] = {torque(i, 0), torque(i, 1), torque(i, 2)};
        for (int q = t_offsets(i); q < t_offsets(i + 1); ++q) {
          const int k = t_pair(q);
          for (int c = 0; c < 3; ++c) {
            f[c] -= pair_force(k, c);
            t[c] -= ri * pair_n_x_ft(k, c);
          }
        }
        for (int c = 0; c < 3; ++c) f[c] += mi * st.gravity[c];
        for (int w = 0; w < ws.count; ++w) {
          const WallParams& wall = ws.wall[w];
          const double dist = wall_offset(wall, x(i, wall.axis));
          if (dist * dist > ri * ri) {  // LAMMPS 20220106: contact if rsq <= R^2
            for (int c = 0; c < 3; ++c) wall_shear(i, 3 * w + c) = 0.0;
            continue;
          }
          ContactGeometry g;
          g.d[0] = g.d[1] = g.d[2] = 0.0;
          g.d[wall.axis] = dist;
          g.rsq = dist * dist;
          if (g.rsq == 0.0) continue;  // centre on the plane: normal undefined (LAMMPS divides by 0)
          g.radsum = ri;
          g.reff = ri;
          g.meff = mi;
          for (int c = 0; c < 3; ++c) {
            g.vr[c] = v(i, c);
            g.wsum[c] = ri * omega(i, c);
          }
          double s[3] = {wall_shear(i, 3 * w), wall_shear(i, 3 * w + 1), wall_shear(i, 3 * w + 2)};
          const ContactForce cf = hertz_history(wall.contact, st.dt, st.update_history, g, s);
          for (int c = 0; c < 3; ++c) {
            wall_shear(i, 3 * w + c) = s[c];
            f[c] += cf.f[c];
            t[c] -= ri * cf.n_x_ft[c];
          }
          const double ratio = (ri - compat::fabs(dist)) / ri;
          if (ratio > max_overlap) max_overlap = ratio;
        }
        for (int c = 0; c < 3; ++c) {
          force(i, c) = f[c];
          torque(i, c) = t[c];
        }
        if (st.integrate) {
          const double dtfm = 0.5 * st.dt / mi;
          const double dtirot = 0.5 * st.dt / (0.4 * mi * ri * ri);
          for (int c = 0; c < 3; ++c) {
            v(i, c) += dtfm * f[c];
            omega(i, c) += dtirot * t[c];
          }
        }
      },
      Kokkos::Max<double>(max_overlap_out));
}

}  // namespace kernels
}  // namespace kdem
