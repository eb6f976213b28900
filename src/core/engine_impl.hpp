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
#include "core/kernels/segments.hpp"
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

  // Row blocks and pair segments per replica (kernels/segments.hpp); the host
  // keeps the same numbers in Engine::reps_ and pair_base_host.
  Kokkos::View<int*, MemSpace> plan;      // the next build's members (kRebuild, kRemoveOutlet)
  Kokkos::View<int*, MemSpace> all_plan;  // every replica a member: the whole engine
  Kokkos::View<int*, MemSpace> row_base;  // nrep + 1
  Kokkos::View<int*, MemSpace> row_end, row_end_next;
  Kokkos::View<int*, MemSpace> pair_base;  // nrep + 1
  std::vector<int> pair_base_host;
  Kokkos::View<int*, MemSpace> seg_pairs;  // per replica: live pairs
  Kokkos::View<int*, MemSpace> members;    // scratch: the build's members
  Kokkos::View<double* [6], Kokkos::LayoutRight, MemSpace> member_box;
  Kokkos::View<kernels::BinGrid*, MemSpace> grids;
  Kokkos::View<int*, MemSpace> key_base;
  Kokkos::View<int*, MemSpace> row_scan;  // rows + 1
  Kokkos::View<int* [3], Kokkos::LayoutRight, MemSpace> report;
  kernels::MemberGrids<MemSpace> member_grids;  // of the build in progress
  // Their host copies (allocated with them).
  Kokkos::View<int*, MemSpace>::HostMirror plan_host, members_host, key_base_host;
  Kokkos::View<kernels::BinGrid*, MemSpace>::HostMirror grids_host;
  Kokkos::View<double* [6], Kokkos::LayoutRight, MemSpace>::HostMirror member_box_host;
  Kokkos::View<int* [3], Kokkos::LayoutRight, MemSpace>::HostMirror report_host;

  kernels::BatchScene<MemSpace> batch_scene() const { return {params, p.replica, replica_overlap}; }
  kernels::RebuildSet<MemSpace> rebuild_set(const Kokkos::View<int*, MemSpace>& which, int lo, int hi) const {
    kernels::RebuildSet<MemSpace> s;
    s.plan = which;
    s.base = row_base;
    s.end = row_end;
    s.pair_base = pair_base;
    s.pairs = seg_pairs;
    s.replica = p.replica;
    s.lo = lo;
    s.hi = hi;
    s.replicas = static_cast<int>(row_end.extent(0));
    return s;
  }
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
