// Contact history across list rebuilds: before a rebuild the shear of every
// touching pair goes into a hash map keyed by the two global ids; after it, each
// new pair looks its shear up. So history survives rebuilds, sorting and removal.
#pragma once

#include <Kokkos_Core.hpp>
#include <Kokkos_UnorderedMap.hpp>
#include <cstdint>

#include "core/kernels/replicas.hpp"
#include "core/kernels/segments.hpp"
#include "kdem/particles.hpp"

namespace kdem {
namespace kernels {

struct Shear3 {
  double s[3];
};

template <class ExecSpace, class MemorySpace>
using HistoryMap = Kokkos::UnorderedMap<std::uint64_t, Shear3, Kokkos::Device<ExecSpace, MemorySpace>>;

// Key of an unordered pair; the shear is stored oriented from the lower id to the
// higher, so a pair whose row owner changes after sorting gets the sign right.
KOKKOS_INLINE_FUNCTION std::uint64_t pair_key(int id_a, int id_b) {
  const std::uint64_t lo = static_cast<std::uint64_t>(id_a < id_b ? id_a : id_b);
  const std::uint64_t hi = static_cast<std::uint64_t>(id_a < id_b ? id_b : id_a);
  return (lo << 32) | hi;
}

// Stores the shear (non-zero) of every pair of the live rows of a build's
// members in `map` (the other replicas keep their lists, and their shear in
// them). Grows the map and retries when an insert fails (failed_insert()).
template <class ExecSpace, class MemorySpace>
void save_history(const ExecSpace& space, const ParticleViews<MemorySpace>& p,
                  const PairList<MemorySpace>& list, const RebuildSet<MemorySpace>& set,
                  HistoryMap<ExecSpace, MemorySpace>& map) {
  auto id = p.id;
  auto offsets = list.offsets, partner = list.partner;
  auto shear = list.shear;
  const RebuildSet<MemorySpace> s = set;
  for (;;) {  // until every insert fits
    map.clear();
    auto m = map;
    Kokkos::parallel_for(
        "kdem::history_save", Kokkos::RangePolicy<ExecSpace>(space, set.lo, set.hi),
        KOKKOS_LAMBDA(const int i) {
          if (s.live_member(i) < 0) return;
          for (int k = offsets(i); k < offsets(i + 1); ++k) {
            const double s0 = shear(k, 0), s1 = shear(k, 1), s2 = shear(k, 2);
            if (s0 == 0.0 && s1 == 0.0 && s2 == 0.0) continue;
            const int j = partner(k);
            const double sign = id(i) < id(j) ? 1.0 : -1.0;
            Shear3 value;
            value.s[0] = sign * s0;
            value.s[1] = sign * s1;
            value.s[2] = sign * s2;
            m.insert(pair_key(id(i), id(j)), value);
          }
        });
    if (!map.failed_insert()) return;
    map.rehash(2 * map.capacity() + 1024);
  }
}

// Each pair of the members' live rows gets its shear from `map` (oriented to
// its row owner) and touch 1, or zero shear and touch 0 when the map has none.
template <class ExecSpace, class MemorySpace>
void restore_history(const ExecSpace& space, const ParticleViews<MemorySpace>& p,
                     const PairList<MemorySpace>& list, const RebuildSet<MemorySpace>& set,
                     const HistoryMap<ExecSpace, MemorySpace>& map) {
  auto id = p.id;
  auto offsets = list.offsets, partner = list.partner;
  auto shear = list.shear;
  auto touch = list.touch;
  auto m = map;
  const RebuildSet<MemorySpace> s = set;
  Kokkos::parallel_for(
      "kdem::history_restore", Kokkos::RangePolicy<ExecSpace>(space, set.lo, set.hi),
      KOKKOS_LAMBDA(const int i) {
        if (s.live_member(i) < 0) return;
        for (int k = offsets(i); k < offsets(i + 1); ++k) {
          const int j = partner(k);
          const auto slot = m.find(pair_key(id(i), id(j)));
          if (m.valid_at(slot)) {
            const double sign = id(i) < id(j) ? 1.0 : -1.0;
            const Shear3 value = m.value_at(slot);
            for (int c = 0; c < 3; ++c) shear(k, c) = sign * value.s[c];
            touch(k) = 1;
          } else {
            for (int c = 0; c < 3; ++c) shear(k, c) = 0.0;
            touch(k) = 0;
          }
        }
      });
}

// Inserts (keys(k), values(k)) for k < n into `map` (cleared first); false when
// the map ran out of room (the caller rehashes and calls again).
template <class ExecSpace, class MemorySpace, class ValuesView>
bool load_history(const ExecSpace& space, HistoryMap<ExecSpace, MemorySpace>& map,
                  Kokkos::View<std::uint64_t*, MemorySpace> keys, ValuesView values, int n) {
  map.clear();
  auto m = map;
  Kokkos::parallel_for(
      "kdem::history_load", Kokkos::RangePolicy<ExecSpace>(space, 0, n), KOKKOS_LAMBDA(const int k) {
        Shear3 s;
        for (int c = 0; c < 3; ++c) s.s[c] = values(k, c);
        m.insert(keys(k), s);
      });
  return !map.failed_insert();
}

}  // namespace kernels
}  // namespace kdem
