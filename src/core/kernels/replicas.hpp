// Per-replica scene parameters, and the two ways the kernels read them.
//
// A batch runs several independent scenes ("replicas") in one set of views. The
// kernels are templated on a Scene accessor, picked once in Engine: OneScene (a
// single run) captures the one parameter set by value, exactly as the kernels did
// before batches existed, so the single-replica path neither reads a replica
// index nor touches extra memory; BatchScene looks the parameters up by the
// particle's replica.
#pragma once

#include <Kokkos_Core.hpp>

#include "kdem/types.hpp"

namespace kdem {
namespace kernels {

// What may differ between the replicas of a batch, as the kernels need it.
struct ReplicaParams {
  ContactParams contact;
  WallSet walls;
  double gravity[3];
  int outlet;  // 1: particles below outlet_below_y leave at the next list build
  double outlet_below_y;
  int retired;  // 1: every particle of the replica leaves at the next list build
  // Bit d set: a particle whose centre is outside [lost_lo[d], lost_hi[d]) leaves at
  // the next list build (LAMMPS' atoms lost through a fixed face, deleted at the
  // reneighbouring that finds them: comm.cpp exchange).
  int lost;
  double lost_lo[3], lost_hi[3];
};

// Whether particle i's centre x is outside the replica's box along a losing axis.
template <class Vec3>
KOKKOS_INLINE_FUNCTION bool outside_lost_box(const ReplicaParams& rp, const Vec3& x, int i) {
  for (int d = 0; d < 3; ++d)
    if (((rp.lost >> d) & 1) && !(x(i, d) >= rp.lost_lo[d] && x(i, d) < rp.lost_hi[d])) return true;
  return false;
}

struct OneScene {
  ReplicaParams params;
  KOKKOS_INLINE_FUNCTION const ReplicaParams& operator()(int) const { return params; }
  // scene.replica(i): particle i's replica (in a BatchScene, its per-particle view).
  KOKKOS_INLINE_FUNCTION int replica(int) const { return 0; }
  // A single run reads its overlap from the kernels' own max reductions.
  KOKKOS_INLINE_FUNCTION void record_overlap(int, double) const {}
};

template <class MemorySpace>
struct BatchScene {
  Kokkos::View<const ReplicaParams*, MemorySpace> params;
  Kokkos::View<const int*, MemorySpace> replica;  // per particle
  // Per replica: largest overlap / radius of this force pass (pairs and walls),
  // so each replica's safety limits are checked against its own contacts.
  Kokkos::View<double*, MemorySpace> overlap;

  KOKKOS_INLINE_FUNCTION const ReplicaParams& operator()(int i) const { return params(replica(i)); }
  KOKKOS_INLINE_FUNCTION void record_overlap(int i, double ratio) const {
    double* slot = &overlap(replica(i));
    // The plain read skips the atomic for nearly every contact (a replica's
    // maximum is set by a few of them), so contention stays low on a GPU; a
    // stale read only costs an atomic that turns out unnecessary.
    if (ratio > *slot) Kokkos::atomic_fetch_max(slot, ratio);
  }
};

// Sets every replica's overlap slot to zero before a force pass (a labelled
// kernel, not a deep_copy: a fill is counted as a copy by Kokkos Tools on some
// backends, and the per-step counts are guarded by tests/step_counts_check.sh).
template <class ExecSpace, class MemorySpace>
void reset_replica_overlap(const ExecSpace& space, Kokkos::View<double*, MemorySpace> overlap) {
  Kokkos::parallel_for(
      "kdem::replica_overlap_reset", Kokkos::RangePolicy<ExecSpace>(space, 0, overlap.extent(0)),
      KOKKOS_LAMBDA(const int r) { overlap(r) = 0.0; });
}

}  // namespace kernels
}  // namespace kdem
