// Time integration: the first half of LAMMPS' fix nve/sphere step. The second half
// is fused into kernels::finish_forces.
#pragma once

#include <Kokkos_Core.hpp>

#include "core/kernels/policy.hpp"
#include "core/kernels/reducers.hpp"
#include "core/kernels/replicas.hpp"
#include "kdem/particles.hpp"

namespace kdem {
namespace kernels {

// First half of the LAMMPS nve/sphere step (v, x, omega) fused with the status the
// host needs once per step: displacement since the list build, particles below the
// outlet, non-finite values, and the overlap left by the previous force pass.
// Rotation = false: no torque can arise, so spins stay as they are.
// The outlet is the particle's replica's (Scene: kernels/replicas.hpp); the status
// is batch-wide.
// Each replica's own list-build triggers go to plan(r) (kernels/segments.hpp:
// kRebuild once a particle moved more than sqrt(trigger2) since the replica's
// last build, kRemoveOutlet with a particle below its outlet), written only when
// set, so a step without a trigger stores nothing.
template <class ExecSpace, bool Rotation, class Scene, class MemorySpace>
StepStatus initial_integrate(const ExecSpace& space, const ParticleViews<MemorySpace>& p, double dt,
                             const Scene& scene, Kokkos::View<double, MemorySpace> pair_overlap,
                             Kokkos::View<double, MemorySpace> wall_overlap, double trigger2,
                             Kokkos::View<int*, MemorySpace> plan) {
  auto x = p.x, v = p.v, omega = p.omega, force = p.force, torque = p.torque;
  auto x_at_build = p.x_at_build;
  auto radius = p.radius, mass = p.mass;
  auto flags = p.flags;
  StepStatus status;
  Kokkos::parallel_reduce(
      "kdem::initial_integrate", step_range(space, p.count),
      KOKKOS_LAMBDA(const int i, StepStatus& s) {
        if (i == 0) {
          const double o = pair_overlap() > wall_overlap() ? pair_overlap() : wall_overlap();
          if (o > s.max_overlap) s.max_overlap = o;
        }
        if (flags(i) & kFrozen) return;
        const double mi = mass(i), ri = radius(i);
        const double dtfm = 0.5 * dt / mi;
        double d2 = 0.0;
        for (int c = 0; c < 3; ++c) {
          v(i, c) += dtfm * force(i, c);
          x(i, c) += dt * v(i, c);
          const double dd = x(i, c) - x_at_build(i, c);
          d2 += dd * dd;
        }
        if (Rotation) {
          const double dtirot = 0.5 * dt / (0.4 * mi * ri * ri);
          for (int c = 0; c < 3; ++c) omega(i, c) += dtirot * torque(i, c);
        }
        // A NaN/Inf in a force or velocity reaches the position within two steps,
        // and so this displacement; the spin is added for free-flying spheres.
        const double w2 = omega(i, 0) * omega(i, 0) + omega(i, 1) * omega(i, 1) + omega(i, 2) * omega(i, 2);
        if (!compat::isfinite(d2 + w2)) {
          s.non_finite += 1;
          return;
        }
        if (d2 > s.max_disp2) s.max_disp2 = d2;
        if (d2 > trigger2) Kokkos::atomic_fetch_or(&plan(scene.replica(i)), 5);  // kRebuild | kRemoveLost
        const ReplicaParams& rp = scene(i);
        if (rp.outlet && x(i, 1) < rp.outlet_below_y) {
          s.below_outlet += 1;
          Kokkos::atomic_fetch_or(&plan(scene.replica(i)), 7);  // kRebuild | kRemoveOutlet | kRemoveLost
        }
        // LAMMPS' fix evaporate (every 1) forces a reneighbouring at every step, so
        // with an outlet an atom outside the box is lost at the step it leaves.
        if (rp.outlet && rp.lost && outside_lost_box(rp, x, i)) {
          s.outside_box += 1;
          Kokkos::atomic_fetch_or(&plan(scene.replica(i)), 5);  // kRebuild | kRemoveLost
        }
      },
      StepStatusReducer(status));
  return status;
}

// Rows [begin, end): every mobile particle's velocity and spin set to zero (the
// hopper's settle_quench). Positions, forces and shear history are kept.
template <class ExecSpace, class MemorySpace>
void zero_motion(const ExecSpace& space, const ParticleViews<MemorySpace>& p, int begin, int end) {
  auto v = p.v, omega = p.omega;
  auto flags = p.flags;
  Kokkos::parallel_for(
      "kdem::zero_motion", Kokkos::RangePolicy<ExecSpace>(space, begin, end), KOKKOS_LAMBDA(const int i) {
        if (flags(i) & kFrozen) return;
        for (int c = 0; c < 3; ++c) {
          v(i, c) = 0.0;
          omega(i, c) = 0.0;
        }
      });
}

}  // namespace kernels
}  // namespace kdem
