// Cell grids, bin storage, scans and the CSR row sort of the list builds
// (count-scan-fill; the builds themselves: kernels/segments.hpp).
//
// Particles are sorted by cell at every list build of their replica, so each
// cell's particles form one contiguous row range in ascending order of their
// previous row. The half list of particle i then holds partners j > i from its own
// cell and the cells with a larger key, visited in a fixed order: its content and
// order depend only on the particle state, never on thread scheduling.
#pragma once

#include <Kokkos_Core.hpp>
#include <algorithm>
#include <cmath>

#include "core/kernels/reducers.hpp"
#include "kdem/particles.hpp"

namespace kdem {
namespace kernels {

// A spatial grid of cells. A list build gives each member replica a grid of its
// own (replicas = 1); the set-up check of the initial spread uses one grid over a
// whole batch, its keys replica-major (each replica's cells one block of keys).
struct BinGrid {
  double lo[3];
  double inv_width[3];
  int n[3];
  int replicas = 1;

  KOKKOS_INLINE_FUNCTION int cell_1d(double x, int d) const {
    int c = static_cast<int>((x - lo[d]) * inv_width[d]);
    return c < 0 ? 0 : (c >= n[d] ? n[d] - 1 : c);
  }
  KOKKOS_INLINE_FUNCTION int key(int r, int cx, int cy, int cz) const {
    return ((r * n[2] + cz) * n[1] + cy) * n[0] + cx;
  }
  KOKKOS_INLINE_FUNCTION int key_of(int r, double x, double y, double z) const {
    return key(r, cell_1d(x, 0), cell_1d(y, 1), cell_1d(z, 2));
  }
  KOKKOS_INLINE_FUNCTION int cells() const { return n[0] * n[1] * n[2]; }  // per replica
  KOKKOS_INLINE_FUNCTION int bins() const { return cells() * replicas; }
};

// The bins a list build may use for `particles` (over the replicas of a batch):
// a batch's bins scale with its particles, not with particles x replicas.
inline long bin_budget(int particles) { return std::max<long>(8L * particles, 1L << 16); }

// Cells at least `min_width` wide covering `box`, one block per replica; widened
// if the count (over all replicas) would exceed `max_bins` (a few particles flying
// far away must not blow up memory).
inline BinGrid make_grid(const Box& box, double min_width, long max_bins, int replicas = 1) {
  BinGrid g;
  g.replicas = replicas;
  double width = min_width;
  for (int attempt = 0; attempt < 200; ++attempt) {
    double total = replicas;  // in double, and each count capped before the cast: far-flung
                              // particles must not overflow int or long
    for (int d = 0; d < 3; ++d) {
      const double extent = std::max(box.hi[d] - box.lo[d], 0.0);
      g.n[d] = std::max(1, static_cast<int>(std::min(std::floor(extent / width), 1e9)));
      total *= g.n[d];
    }
    if (total <= static_cast<double>(max_bins)) break;
    width *= 1.25;
  }
  for (int d = 0; d < 3; ++d) {
    g.lo[d] = box.lo[d];
    const double extent = std::max(box.hi[d] - box.lo[d], 0.0);
    g.inv_width[d] = extent > 0 ? g.n[d] / extent : 0.0;
  }
  return g;
}

template <class MemorySpace>
struct BinStorage {
  Kokkos::View<int*, MemorySpace> count, offset, cursor, order;
  void reserve(int bins, int particles) {
    if (static_cast<int>(count.extent(0)) < bins) {
      count = Kokkos::View<int*, MemorySpace>("kdem::bin_count", bins);
      cursor = Kokkos::View<int*, MemorySpace>(
          Kokkos::view_alloc(Kokkos::WithoutInitializing, "kdem::bin_cursor"), bins);
      offset = Kokkos::View<int*, MemorySpace>(
          Kokkos::view_alloc(Kokkos::WithoutInitializing, "kdem::bin_offset"), bins + 1);
    }
    if (static_cast<int>(order.extent(0)) < particles)
      order = Kokkos::View<int*, MemorySpace>(
          Kokkos::view_alloc(Kokkos::WithoutInitializing, "kdem::sort_order"), particles);
  }
};

// Exclusive scan of `values` in place over [0, n]; values(n) is treated as 0 and
// receives the total. Nothing comes back to the host (on a GPU a scan that
// returns its total waits for it): read values(n) where the host needs it.
template <class ExecSpace, class View>
void exclusive_scan_in_place(const ExecSpace& space, const char* label, View values, int n) {
  Kokkos::parallel_scan(
      label, Kokkos::RangePolicy<ExecSpace>(space, 0, n + 1),
      KOKKOS_LAMBDA(const int i, int& update, const bool final) {
        const int c = i < n ? values(i) : 0;
        if (final) values(i) = update;
        update += c;
      });
}

// The same, with the total read back (one round trip: only where the host sizes
// something by it).
template <class ExecSpace, class View>
int exclusive_scan_total(const ExecSpace& space, const char* label, View values, int n) {
  exclusive_scan_in_place<ExecSpace>(space, label, values, n);
  int total = 0;
  Kokkos::deep_copy(space, total, Kokkos::subview(values, n));
  space.fence();
  return total;
}

// Insertion sort of entries [b, e) (a CSR row: short, a few entries).
template <class EntryView>
KOKKOS_INLINE_FUNCTION void insertion_sort_row(const EntryView& entries, int b, int e) {
  for (int a = b + 1; a < e; ++a) {
    const auto v = entries(a);
    int k = a - 1;
    while (k >= b && entries(k) > v) {
      entries(k + 1) = entries(k);
      --k;
    }
    entries(k + 1) = v;
  }
}

// Sorts each CSR row.
template <class ExecSpace, class OffsetView, class EntryView>
void sort_rows(const ExecSpace& space, const char* label, OffsetView offsets, EntryView entries, int rows) {
  Kokkos::parallel_for(
      label, Kokkos::RangePolicy<ExecSpace>(space, 0, rows),
      KOKKOS_LAMBDA(const int r) { insertion_sort_row(entries, offsets(r), offsets(r + 1)); });
}

// Gather-list entry: sorts by partner id; decodes to the pair and the side.
KOKKOS_INLINE_FUNCTION std::uint64_t gather_entry(int partner_id, int pair, int side) {
  return (static_cast<std::uint64_t>(partner_id) << 32) | static_cast<std::uint64_t>(2 * pair + side);
}

}  // namespace kernels
}  // namespace kdem
