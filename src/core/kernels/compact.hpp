// Outlet compaction: the particles a list build keeps (the rest leave through an
// open outlet or with a retired replica), in memory order.
#pragma once

#include <Kokkos_Core.hpp>

#include "core/kernels/replicas.hpp"
#include "kdem/particles.hpp"

namespace kdem {
namespace kernels {

// Marks the particles to keep and writes their indices, in order, to `order`;
// returns how many are kept. A retired replica loses all its particles; with
// `outlet`, every replica with an open outlet loses its mobile particles below it
// (frozen ones always stay).
template <class ExecSpace, class Scene, class MemorySpace>
int keep_order(const ExecSpace& space, const ParticleViews<MemorySpace>& p, const Scene& scene, bool outlet,
               Kokkos::View<int*, MemorySpace> order) {
  auto x = p.x;
  auto flags = p.flags;
  int kept = 0;
  Kokkos::parallel_scan(
      "kdem::outlet_compact", Kokkos::RangePolicy<ExecSpace>(space, 0, p.count),
      KOKKOS_LAMBDA(const int i, int& update, const bool final) {
        const ReplicaParams& rp = scene(i);
        const bool below = outlet && rp.outlet && x(i, 1) < rp.outlet_below_y;
        const bool keep = !rp.retired && ((flags(i) & kFrozen) || !below);
        if (keep) {
          if (final) order(update) = i;
          update += 1;
        }
      },
      kept);
  return kept;
}

}  // namespace kernels
}  // namespace kdem
