// The Engine's device state, shared by its source files (engine.cpp: set-up,
// the step and queries; engine_state.cpp: save/restore; engine_checks.cpp: the
// overlap and finiteness checks and their messages). Not a public header.
#pragma once

#include <Kokkos_Core.hpp>
#include <map>
#include <vector>

#include "core/kernels/history.hpp"
#include "core/kernels/neighbors.hpp"
#include "core/kernels/replicas.hpp"
#include "kdem/engine.hpp"

namespace kdem {

struct Engine::Impl {
  ExecSpace space;  // the instance every kernel of this engine runs on
  ParticleViews<MemSpace> p;
  ParticleViews<MemSpace> scratch;  // target of sorting / compaction gathers
  PairList<MemSpace> list;
  kernels::BinStorage<MemSpace> bins;
  kernels::HistoryMap<ExecSpace, MemSpace> history;
  Kokkos::View<double, MemSpace> pair_overlap{"kdem::pair_overlap"};
  Kokkos::View<double, MemSpace> wall_overlap{"kdem::wall_overlap"};
  Kokkos::View<double*, MemSpace> sum_blocks;
  Kokkos::View<double*, MemSpace> ke_by_id;  // scratch: per-id energies
  // Engine::energy's groups: per type list, 1 at each type summed (empty: all).
  std::map<std::vector<int>, Kokkos::View<std::uint8_t*, MemSpace>> energy_groups;
  // Per particle (current order): bit w set while wall w can touch it before the
  // next list build (kernels::mark_wall_reach).
  Kokkos::View<std::uint8_t*, MemSpace> wall_reach;
  int id_slots = 0;  // max id + 1 (over the batch)
  double cell_width = 1.0;
  // Batches only: per-replica parameters (and their host copy) and overlaps.
  Kokkos::View<kernels::ReplicaParams*, MemSpace> params;
  Kokkos::View<kernels::ReplicaParams*, MemSpace>::HostMirror params_host;
  Kokkos::View<double*, MemSpace> replica_overlap;
  Kokkos::View<int*, MemSpace> replica_begin;  // scratch: R + 1 range starts

  kernels::BatchScene<MemSpace> batch_scene() const { return {params, p.replica, replica_overlap}; }
};

// A named Kokkos profiling region for its lifetime (a phase of the step, seen
// by Kokkos tools such as the space-time stack; free without a tool loaded).
class ProfilingRegion {
 public:
  explicit ProfilingRegion(const char* name) { Kokkos::Profiling::pushRegion(name); }
  ~ProfilingRegion() { Kokkos::Profiling::popRegion(); }
  ProfilingRegion(const ProfilingRegion&) = delete;
  ProfilingRegion& operator=(const ProfilingRegion&) = delete;
};

// Host copy of rows [begin, end) of a device view (contiguous per component).
template <class View>
inline auto host_rows(const View& v, int begin, int end) {
  return Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(),
                                             Kokkos::subview(v, Kokkos::make_pair(begin, end)));
}
template <class View>
inline auto host_rows(const View& v, int begin, int end, int c) {
  return Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(),
                                             Kokkos::subview(v, Kokkos::make_pair(begin, end), c));
}

}  // namespace kdem
