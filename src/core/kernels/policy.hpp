// The iteration policy of the step's per-contact and per-particle kernels.
#pragma once

#include <Kokkos_Core.hpp>

namespace kdem {
namespace kernels {

// Work per item varies across a scene: a sphere in free fall below a hopper's
// outlet has no contact, one in the pile has several, and the spatial sort puts
// each kind together. Split evenly (the static default), one host thread then
// waits for the other at the end of each kernel; dynamic chunks by work stealing
// balance them. No result depends on which thread runs an item (each item writes
// only its own outputs, and the kernels' reductions are max and counts), so the
// schedule changes no bit. Device backends ignore the schedule.
template <class ExecSpace>
Kokkos::RangePolicy<ExecSpace, Kokkos::Schedule<Kokkos::Dynamic>> step_range(const ExecSpace& space, int n) {
  constexpr int chunk = 512;  // items per steal: small enough to balance, large enough to stream
  return Kokkos::RangePolicy<ExecSpace, Kokkos::Schedule<Kokkos::Dynamic>>(space, 0, n,
                                                                           Kokkos::ChunkSize(chunk));
}

}  // namespace kernels
}  // namespace kdem
