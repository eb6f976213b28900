// Cell binning, spatial sorting and the half Verlet list (count-scan-fill).
//
// Particles are sorted by cell at every list build, so each cell's particles form
// one contiguous index range in ascending order of their previous index. The half
// list of particle i then holds partners j > i from its own cell and the cells
// with a larger key, visited in a fixed order: its content and order depend only on
// the particle state, never on thread scheduling.
#pragma once

#include <Kokkos_Core.hpp>
#include <algorithm>
#include <cmath>

#include "core/kernels/reducers.hpp"
#include "kdem/particles.hpp"

namespace kdem {
namespace kernels {

// One spatial grid for every replica of a batch; keys are replica-major (each
// replica's cells form one block of keys), so a particle's stencil only meets
// its own replica and sorting by key groups the replicas in memory.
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
  int cells() const { return n[0] * n[1] * n[2]; }  // per replica
  int bins() const { return cells() * replicas; }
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

template <class ExecSpace, class MemorySpace>
Box particle_bounds(const ExecSpace& space, const ParticleViews<MemorySpace>& p) {
  Box box;
  auto x = p.x;
  Kokkos::parallel_reduce(
      "kdem::particle_bounds", Kokkos::RangePolicy<ExecSpace>(space, 0, p.count),
      KOKKOS_LAMBDA(const int i, Box& b) {
        for (int d = 0; d < 3; ++d) {
          if (x(i, d) < b.lo[d]) b.lo[d] = x(i, d);
          if (x(i, d) > b.hi[d]) b.hi[d] = x(i, d);
        }
      },
      BoxReducer(box));
  if (p.count == 0)
    for (int d = 0; d < 3; ++d) box.lo[d] = box.hi[d] = 0.0;
  return box;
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

// Insertion sort of each CSR row (rows are short: a few entries).
template <class ExecSpace, class OffsetView, class EntryView>
void sort_rows(const ExecSpace& space, const char* label, OffsetView offsets, EntryView entries, int rows) {
  Kokkos::parallel_for(
      label, Kokkos::RangePolicy<ExecSpace>(space, 0, rows), KOKKOS_LAMBDA(const int r) {
        const int b = offsets(r), e = offsets(r + 1);
        for (int a = b + 1; a < e; ++a) {
          const auto v = entries(a);
          int k = a - 1;
          while (k >= b && entries(k) > v) {
            entries(k + 1) = entries(k);
            --k;
          }
          entries(k + 1) = v;
        }
      });
}

// Fills bins.order with the particle indices in cell order (ascending index within
// a cell) and bins.offset with each cell's range in that order.
template <class ExecSpace, class MemorySpace>
void bin_sort_order(const ExecSpace& space, const ParticleViews<MemorySpace>& p, const BinGrid& grid,
                    BinStorage<MemorySpace>& bins) {
  const int n = p.count;
  const int nbins = grid.bins();
  bins.reserve(nbins, n);
  auto x = p.x;
  auto replica = p.replica;
  const bool batch = replica.extent(0) > 0;
  auto count = bins.count, offset = bins.offset, cursor = bins.cursor, order = bins.order;
  Kokkos::deep_copy(space, Kokkos::subview(count, Kokkos::make_pair(0, nbins)), 0);
  Kokkos::parallel_for(
      "kdem::bin_count", Kokkos::RangePolicy<ExecSpace>(space, 0, n), KOKKOS_LAMBDA(const int i) {
        const int r = batch ? replica(i) : 0;
        Kokkos::atomic_add(&count(grid.key_of(r, x(i, 0), x(i, 1), x(i, 2))), 1);
      });
  Kokkos::parallel_for(
      "kdem::bin_copy_count", Kokkos::RangePolicy<ExecSpace>(space, 0, nbins),
      KOKKOS_LAMBDA(const int b) { offset(b) = count(b); });
  exclusive_scan_in_place<ExecSpace>(space, "kdem::bin_scan", offset, nbins);
  Kokkos::parallel_for(
      "kdem::bin_cursor", Kokkos::RangePolicy<ExecSpace>(space, 0, nbins),
      KOKKOS_LAMBDA(const int b) { cursor(b) = offset(b); });
  Kokkos::parallel_for(
      "kdem::bin_fill", Kokkos::RangePolicy<ExecSpace>(space, 0, n), KOKKOS_LAMBDA(const int i) {
        const int r = batch ? replica(i) : 0;
        const int slot = Kokkos::atomic_fetch_add(&cursor(grid.key_of(r, x(i, 0), x(i, 1), x(i, 2))), 1);
        order(slot) = i;
      });
  sort_rows<ExecSpace>(space, "kdem::bin_sort_within", offset, order, nbins);
}

// dst[k] = src[order[k]] for every per-particle field, k < n_new.
template <class ExecSpace, class MemorySpace, class OrderView>
void gather_particles(const ExecSpace& space, const ParticleViews<MemorySpace>& src,
                      ParticleViews<MemorySpace>& dst, OrderView order, int n_new) {
  const int hist_cols = src.wall_shear.extent(0) > 0 ? static_cast<int>(src.wall_shear.extent(1)) : 0;
  const bool has_torque = src.torque.extent(0) > 0;
  const bool batch = src.replica.extent(0) > 0;
  auto s = src;
  auto d = dst;
  Kokkos::parallel_for(
      "kdem::gather_particles", Kokkos::RangePolicy<ExecSpace>(space, 0, n_new), KOKKOS_LAMBDA(const int k) {
        const int o = order(k);
        for (int c = 0; c < 3; ++c) {
          d.x(k, c) = s.x(o, c);
          d.v(k, c) = s.v(o, c);
          d.omega(k, c) = s.omega(o, c);
          d.force(k, c) = s.force(o, c);
          d.x_at_build(k, c) = s.x_at_build(o, c);
        }
        if (has_torque)
          for (int c = 0; c < 3; ++c) d.torque(k, c) = s.torque(o, c);
        d.radius(k) = s.radius(o);
        d.mass(k) = s.mass(o);
        d.id(k) = s.id(o);
        d.type(k) = s.type(o);
        if (batch) d.replica(k) = s.replica(o);
        d.flags(k) = s.flags(o);
        for (int c = 0; c < hist_cols; ++c) d.wall_shear(k, c) = s.wall_shear(o, c);
      });
  dst.count = n_new;
}

// Gather-list entry: sorts by partner id; decodes to the pair and the side.
KOKKOS_INLINE_FUNCTION std::uint64_t gather_entry(int partner_id, int pair, int side) {
  return (static_cast<std::uint64_t>(partner_id) << 32) | static_cast<std::uint64_t>(2 * pair + side);
}

// Visits the candidate partners j > i of particle i in a fixed order (a functor,
// not a generic lambda, so it stays valid device code for every backend).
template <class MemorySpace>
struct PairStencil {
  typename ParticleViews<MemorySpace>::vec3_view x;
  typename ParticleViews<MemorySpace>::real_view radius;
  typename ParticleViews<MemorySpace>::flag_view flags;
  typename ParticleViews<MemorySpace>::int_view replica;  // empty: a single run
  Kokkos::View<int*, MemorySpace> bin_offset;
  BinGrid grid;
  double skin;

  template <class Visit>
  KOKKOS_INLINE_FUNCTION void operator()(const int i, Visit&& visit) const {
    const int cx = grid.cell_1d(x(i, 0), 0), cy = grid.cell_1d(x(i, 1), 1), cz = grid.cell_1d(x(i, 2), 2);
    const int r = replica.extent(0) > 0 ? replica(i) : 0;
    const int own = grid.key(r, cx, cy, cz);
    const bool frozen_i = (flags(i) & kFrozen) != 0;
    for (int dz = -1; dz <= 1; ++dz) {
      const int z = cz + dz;
      if (z < 0 || z >= grid.n[2]) continue;
      for (int dy = -1; dy <= 1; ++dy) {
        const int y = cy + dy;
        if (y < 0 || y >= grid.n[1]) continue;
        for (int dx = -1; dx <= 1; ++dx) {
          const int xx = cx + dx;
          if (xx < 0 || xx >= grid.n[0]) continue;
          const int key = grid.key(r, xx, y, z);
          if (key < own) continue;  // those cells hold only j < i
          for (int j = bin_offset(key); j < bin_offset(key + 1); ++j) {
            if (j <= i) continue;
            if (frozen_i && (flags(j) & kFrozen)) continue;
            const double ddx = x(i, 0) - x(j, 0), ddy = x(i, 1) - x(j, 1), ddz = x(i, 2) - x(j, 2);
            const double cut = radius(i) + radius(j) + skin;
            if (ddx * ddx + ddy * ddy + ddz * ddz <= cut * cut) visit(j);
          }
        }
      }
    }
  }
};

// Builds the half list of sorted particles `p` (cells as in bins.offset):
// pairs with r^2 <= (Ri + Rj + skin)^2, frozen-frozen pairs excluded; then the
// per-particle gather list sorted by partner id. Grows the pair storage when
// needed (only on list builds).
template <class ExecSpace, class MemorySpace>
void build_pair_list(const ExecSpace& space, const ParticleViews<MemorySpace>& p, const BinGrid& grid,
                     const BinStorage<MemorySpace>& bins, double skin, bool pair_friction,
                     PairList<MemorySpace>& list) {
  using int_view = Kokkos::View<int*, MemorySpace>;
  using vec3_view = typename PairList<MemorySpace>::vec3_view;
  const int n = p.count;
  auto alloc = [](const char* label) {
    return Kokkos::view_alloc(Kokkos::WithoutInitializing, std::string(label));
  };
  if (static_cast<int>(list.offsets.extent(0)) < n + 1) {
    list.offsets = int_view(alloc("kdem::pair_offsets"), n + 1);
    list.gather_offsets = int_view(alloc("kdem::gather_offsets"), n + 1);
    list.gather_cursor = int_view(alloc("kdem::gather_cursor"), n + 1);
  }
  auto x = p.x;
  auto radius = p.radius;
  auto flags = p.flags;
  auto id = p.id;
  auto bin_offset = bins.offset;
  auto offsets = list.offsets;
  const PairStencil<MemorySpace> for_each_partner{x, radius, flags, p.replica, bin_offset, grid, skin};

  Kokkos::parallel_for(
      "kdem::pair_count", Kokkos::RangePolicy<ExecSpace>(space, 0, n), KOKKOS_LAMBDA(const int i) {
        int c = 0;
        for_each_partner(i, [&](int) { ++c; });
        offsets(i) = c;
      });
  const int pairs = exclusive_scan_total<ExecSpace>(space, "kdem::pair_scan", offsets, n);
  if (list.pair_capacity() < pairs) {
    const int cap = pairs + pairs / 2 + 64;
    list.owner = int_view(alloc("kdem::pair_owner"), cap);
    list.partner = int_view(alloc("kdem::pair_partner"), cap);
    // Frictionless pairs keep no shear and make no torque: those views stay empty.
    const int friction_cap = pair_friction ? cap : 0;
    list.shear = vec3_view(alloc("kdem::pair_shear"), friction_cap);
    list.force_terms = vec3_view(alloc("kdem::pair_force_terms"), cap);
    list.torque_terms = vec3_view(alloc("kdem::pair_torque_terms"), friction_cap);
    list.touch = Kokkos::View<std::uint8_t*, MemorySpace>(alloc("kdem::pair_touch"), cap);
    list.reduced =
        Kokkos::View<double* [2], Kokkos::LayoutRight, MemorySpace>(alloc("kdem::pair_reduced"), cap);
    list.gather = Kokkos::View<std::uint64_t*, MemorySpace>(alloc("kdem::gather"), 2 * cap);
    list.gather_code = int_view(alloc("kdem::gather_code"), 2 * cap);
  }
  list.pairs = pairs;
  auto owner = list.owner;
  auto partner = list.partner;
  auto touch = list.touch;
  auto reduced = list.reduced;
  auto force_terms = list.force_terms, torque_terms = list.torque_terms;
  auto mass = p.mass;
  Kokkos::parallel_for(
      "kdem::pair_fill", Kokkos::RangePolicy<ExecSpace>(space, 0, n), KOKKOS_LAMBDA(const int i) {
        int slot = offsets(i);
        for_each_partner(i, [&](int j) {
          owner(slot) = i;
          touch(slot) = 0;  // history restore marks the pairs that were touching
          partner(slot) = j;
          // A pair out of contact has zero terms: the force gather adds them unread.
          for (int c = 0; c < 3; ++c) force_terms(slot, c) = 0.0;
          if (pair_friction)
            for (int c = 0; c < 3; ++c) torque_terms(slot, c) = 0.0;
          // The operations the law performed per contact before (and LAMMPS does).
          const double ri = radius(i), rj = radius(j), mi = mass(i), mj = mass(j);
          reduced(slot, 0) = ri * rj / (ri + rj);
          reduced(slot, 1) = (flags(i) & kFrozen) ? mj : ((flags(j) & kFrozen) ? mi : mi * mj / (mi + mj));
          ++slot;
        });
      });

  // Gather list: own row entries first, partner entries through a cursor, then
  // each particle's entries sorted by partner id.
  auto g_offsets = list.gather_offsets;
  auto g_cursor = list.gather_cursor;
  auto gather = list.gather;
  Kokkos::parallel_for(
      "kdem::gather_init", Kokkos::RangePolicy<ExecSpace>(space, 0, n + 1),
      KOKKOS_LAMBDA(const int i) { g_offsets(i) = i < n ? offsets(i + 1) - offsets(i) : 0; });
  Kokkos::parallel_for(
      "kdem::gather_count", Kokkos::RangePolicy<ExecSpace>(space, 0, pairs),
      KOKKOS_LAMBDA(const int k) { Kokkos::atomic_add(&g_offsets(partner(k)), 1); });
  exclusive_scan_in_place<ExecSpace>(space, "kdem::gather_scan", g_offsets, n);
  Kokkos::parallel_for(
      "kdem::gather_own", Kokkos::RangePolicy<ExecSpace>(space, 0, n), KOKKOS_LAMBDA(const int i) {
        int slot = g_offsets(i);
        for (int k = offsets(i); k < offsets(i + 1); ++k) gather(slot++) = gather_entry(id(partner(k)), k, 0);
        g_cursor(i) = slot;
      });
  Kokkos::parallel_for(
      "kdem::gather_partner", Kokkos::RangePolicy<ExecSpace>(space, 0, pairs), KOKKOS_LAMBDA(const int k) {
        gather(Kokkos::atomic_fetch_add(&g_cursor(partner(k)), 1)) = gather_entry(id(owner(k)), k, 1);
      });
  sort_rows<ExecSpace>(space, "kdem::gather_sort", g_offsets, gather, n);
  auto code = list.gather_code;
  Kokkos::parallel_for(
      "kdem::gather_codes", Kokkos::RangePolicy<ExecSpace>(space, 0, 2 * pairs),
      KOKKOS_LAMBDA(const int q) { code(q) = static_cast<int>(gather(q) & 0xffffffffu); });
}

// x_at_build = x: the reference for the skin/2 rebuild trigger.
template <class ExecSpace, class MemorySpace>
void mark_build_positions(const ExecSpace& space, const ParticleViews<MemorySpace>& p) {
  auto x = p.x, x_at_build = p.x_at_build;
  Kokkos::parallel_for(
      "kdem::mark_build_position", Kokkos::RangePolicy<ExecSpace>(space, 0, p.count),
      KOKKOS_LAMBDA(const int i) {
        for (int c = 0; c < 3; ++c) x_at_build(i, c) = x(i, c);
      });
}

}  // namespace kernels
}  // namespace kdem
