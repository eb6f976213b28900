// Per-replica list builds (issue 38): each replica of a batch owns a fixed block
// of particle rows and a segment of the pair list, and rebuilds them alone.
//
// Rows. Replica r owns rows [base(r), base(r + 1)): its live particles are
// [base(r), end(r)), the rest are dead (particles that left, and one sentinel row
// that is always dead), flagged kFrozen | kGone so that every per-particle kernel
// skips them as it skips a frozen particle. A list build of r sorts only r's rows
// in place; every other replica's rows, lists and history stay as they are.
//
// Pairs. Replica r's pairs are slots [pair_base(r), pair_base(r) + pairs(r)) of
// the list, followed by its slack up to pair_base(r + 1). A slack slot is inert:
// owner = partner = r's sentinel (radius 0, so the pair is never in contact) and
// touch 0, so the pair pass, the stress and the saved state all pass over it. A
// dead row's pair range is empty at r's segment end, which also ends the range of
// r's last live row. The gather list has the same layout at twice the offsets.
//
// A build of a set of replicas (the plan: kRebuild per member) runs its kernels
// over the span of rows [lo, hi) that covers the members, and each item of a row
// or slot outside a member returns at once: one launch per kernel however many
// replicas rebuild, and the work of a build that of its members.
#pragma once

#include <Kokkos_Core.hpp>
#include <cstdint>

#include "core/kernels/neighbors.hpp"
#include "core/kernels/replicas.hpp"
#include "kdem/particles.hpp"

namespace kdem {
namespace kernels {

// Plan bits, per replica, for the next list build.
constexpr int kRebuild = 1;       // its own particles moved half the skin, or its schedule
constexpr int kRemoveOutlet = 2;  // some of its mobile particles are below its open outlet
// Particles outside its lost box leave (ReplicaParams::lost): a build LAMMPS also
// makes (a trigger's, the run set-up's), not a scheduled one or a restore's.
constexpr int kRemoveLost = 4;

// The replica whose pair segment holds slot k of a list laid out by `pair_base`
// (nrep + 1 starts; scale 2: a gather slot).
template <class BaseView>
KOKKOS_INLINE_FUNCTION int pair_segment(const BaseView& pair_base, int replicas, int k, int scale) {
  int a = 0, b = replicas;  // scale pair_base(a) <= k < scale pair_base(b)
  while (b - a > 1) {
    const int m = (a + b) / 2;
    if (scale * pair_base(m) <= k)
      a = m;
    else
      b = m;
  }
  return a;
}

// Which rows a build touches, as the kernels read it.
template <class MemorySpace>
struct RebuildSet {
  Kokkos::View<const int*, MemorySpace> plan;       // per replica: kRebuild | kRemoveOutlet | kRemoveLost
  Kokkos::View<const int*, MemorySpace> base;       // nrep + 1: row blocks
  Kokkos::View<const int*, MemorySpace> end;        // per replica: one past its last live row
  Kokkos::View<const int*, MemorySpace> pair_base;  // nrep + 1: pair segments
  Kokkos::View<const int*, MemorySpace> pairs;      // per replica: its live pairs
  Kokkos::View<const int*, MemorySpace> replica;    // per row; empty: a single run
  int lo = 0, hi = 0;                               // rows covering every member
  int replicas = 1;

  KOKKOS_INLINE_FUNCTION int replica_of(int i) const { return replica.extent(0) > 0 ? replica(i) : 0; }
  KOKKOS_INLINE_FUNCTION bool member(int r) const { return (plan(r) & kRebuild) != 0; }
  // Row i if it is a live row of a member, else -1 (then the work item returns).
  KOKKOS_INLINE_FUNCTION int live_member(int i) const {
    const int r = replica_of(i);
    return member(r) && i < end(r) ? r : -1;
  }
  KOKKOS_INLINE_FUNCTION int segment_of(int k, int scale = 1) const {
    return pair_segment(pair_base, replicas, k, scale);
  }
  KOKKOS_INLINE_FUNCTION int sentinel(int r) const { return base(r + 1) - 1; }
  // The member whose live pairs hold slot k, or -1.
  KOKKOS_INLINE_FUNCTION int live_slot(int k) const {
    const int r = segment_of(k);
    return member(r) && k < pair_base(r) + pairs(r) ? r : -1;
  }
};

// Every replica's plan bits back to zero after a build.
template <class ExecSpace, class MemorySpace>
void reset_plan(const ExecSpace& space, Kokkos::View<int*, MemorySpace> plan) {
  Kokkos::parallel_for(
      "kdem::rebuild_plan_reset", Kokkos::RangePolicy<ExecSpace>(space, 0, plan.extent(0)),
      KOKKOS_LAMBDA(const int r) { plan(r) = 0; });
}

// Every field of particle row `from` of s into row `to` of d.
template <class MemorySpace>
KOKKOS_INLINE_FUNCTION void copy_particle(const ParticleViews<MemorySpace>& s,
                                          const ParticleViews<MemorySpace>& d, int from, int to) {
  for (int c = 0; c < 3; ++c) {
    d.x(to, c) = s.x(from, c);
    d.v(to, c) = s.v(from, c);
    d.omega(to, c) = s.omega(from, c);
    d.force(to, c) = s.force(from, c);
    d.x_at_build(to, c) = s.x_at_build(from, c);
  }
  if (s.torque.extent(0) > 0)
    for (int c = 0; c < 3; ++c) d.torque(to, c) = s.torque(from, c);
  d.radius(to) = s.radius(from);
  d.mass(to) = s.mass(from);
  d.id(to) = s.id(from);
  d.type(to) = s.type(from);
  if (s.replica.extent(0) > 0) d.replica(to) = s.replica(from);
  d.flags(to) = s.flags(from);
  const int cols = s.wall_shear.extent(0) > 0 ? static_cast<int>(s.wall_shear.extent(1)) : 0;
  for (int c = 0; c < cols; ++c) d.wall_shear(to, c) = s.wall_shear(from, c);
}

// The bounding box of each member's live particles: box(r, 0..2) lo, (r, 3..5) hi
// (members listed in `members`; one team per member).
template <class ExecSpace, class MemorySpace>
void member_bounds(const ExecSpace& space, const ParticleViews<MemorySpace>& p,
                   const RebuildSet<MemorySpace>& set, Kokkos::View<int*, MemorySpace> members, int count,
                   Kokkos::View<double* [6], Kokkos::LayoutRight, MemorySpace> box) {
  using Team = typename Kokkos::TeamPolicy<ExecSpace>::member_type;
  auto x = p.x;
  const RebuildSet<MemorySpace> s = set;
  Kokkos::parallel_for(
      "kdem::replica_bounds", Kokkos::TeamPolicy<ExecSpace>(space, count, Kokkos::AUTO),
      KOKKOS_LAMBDA(const Team& team) {
        const int r = members(team.league_rank());
        const int b = s.base(r), e = s.end(r);
        for (int d = 0; d < 3; ++d) {
          Kokkos::MinMaxScalar<double> mm;
          Kokkos::parallel_reduce(
              Kokkos::TeamThreadRange(team, b, e),
              [&](const int i, Kokkos::MinMaxScalar<double>& v) {
                if (x(i, d) < v.min_val) v.min_val = x(i, d);
                if (x(i, d) > v.max_val) v.max_val = x(i, d);
              },
              Kokkos::MinMax<double>(mm));
          Kokkos::single(Kokkos::PerTeam(team), [&]() {
            box(r, d) = e > b ? mm.min_val : 0.0;
            box(r, 3 + d) = e > b ? mm.max_val : 0.0;
          });
        }
      });
}

// Per-replica grids of a build, and where each member's keys start: member r's
// cells are keys [key_base(r), key_base(r) + cells), then two more keys for the
// particles that leave (they sort to the end of r's rows): through the outlet or
// with a retired replica, then those lost through the box.
template <class MemorySpace>
struct MemberGrids {
  Kokkos::View<const BinGrid*, MemorySpace> grid;  // per replica (members only)
  Kokkos::View<const int*, MemorySpace> key_base;  // per replica (members only)
  int bins = 0;                                    // keys over all members
};

// Which key particle i (a live row of member r) sorts under.
template <class Scene, class MemorySpace>
KOKKOS_INLINE_FUNCTION int member_key(const ParticleViews<MemorySpace>& p, const Scene& scene,
                                      const RebuildSet<MemorySpace>& set, const MemberGrids<MemorySpace>& g,
                                      int i, int r) {
  const ReplicaParams& rp = scene(i);
  const bool below = (set.plan(r) & kRemoveOutlet) && rp.outlet && p.x(i, 1) < rp.outlet_below_y;
  const bool leaves = rp.retired || (!(p.flags(i) & kFrozen) && below);
  const BinGrid& grid = g.grid(r);
  if (leaves) return g.key_base(r) + grid.cells();
  if ((set.plan(r) & kRemoveLost) && rp.lost && outside_lost_box(rp, p.x, i))
    return g.key_base(r) + grid.cells() + 1;
  return g.key_base(r) + grid.key_of(0, p.x(i, 0), p.x(i, 1), p.x(i, 2));
}

// Sorts the members' live particles by cell within each member (the leaving ones
// last; count-scan-fill over the members' keys): bins.order(slot) = row, slots in
// key order, ascending row within a key.
template <class ExecSpace, class Scene, class MemorySpace>
void member_sort_order(const ExecSpace& space, const ParticleViews<MemorySpace>& p, const Scene& scene,
                       const RebuildSet<MemorySpace>& set, const MemberGrids<MemorySpace>& grids,
                       BinStorage<MemorySpace>& bins) {
  const int nbins = grids.bins;
  bins.reserve(nbins, set.hi - set.lo);
  auto count = bins.count, offset = bins.offset, cursor = bins.cursor, order = bins.order;
  const ParticleViews<MemorySpace> pv = p;
  const RebuildSet<MemorySpace> s = set;
  const MemberGrids<MemorySpace> g = grids;
  const Kokkos::RangePolicy<ExecSpace> span(space, set.lo, set.hi);
  Kokkos::deep_copy(space, Kokkos::subview(count, Kokkos::make_pair(0, nbins)), 0);
  Kokkos::parallel_for(
      "kdem::bin_count", span, KOKKOS_LAMBDA(const int i) {
        const int r = s.live_member(i);
        if (r >= 0) Kokkos::atomic_add(&count(member_key(pv, scene, s, g, i, r)), 1);
      });
  Kokkos::parallel_for(
      "kdem::bin_copy_count", Kokkos::RangePolicy<ExecSpace>(space, 0, nbins),
      KOKKOS_LAMBDA(const int b) { offset(b) = count(b); });
  exclusive_scan_in_place<ExecSpace>(space, "kdem::bin_scan", offset, nbins);
  Kokkos::parallel_for(
      "kdem::bin_cursor", Kokkos::RangePolicy<ExecSpace>(space, 0, nbins),
      KOKKOS_LAMBDA(const int b) { cursor(b) = offset(b); });
  Kokkos::parallel_for(
      "kdem::bin_fill", span, KOKKOS_LAMBDA(const int i) {
        const int r = s.live_member(i);
        if (r >= 0) order(Kokkos::atomic_fetch_add(&cursor(member_key(pv, scene, s, g, i, r)), 1)) = i;
      });
  sort_rows<ExecSpace>(space, "kdem::bin_sort_within", offset, order, nbins);
}

// Moves each member's particles into their sorted order within its own rows
// (through `scratch`), flags the rows of those that left dead, and sets new_end.
// The row of sorted slot t of member r is base(r) + t - offset(key_base(r)).
template <class ExecSpace, class MemorySpace>
void member_gather(const ExecSpace& space, const ParticleViews<MemorySpace>& p,
                   const ParticleViews<MemorySpace>& scratch, const RebuildSet<MemorySpace>& set,
                   const MemberGrids<MemorySpace>& grids, const BinStorage<MemorySpace>& bins,
                   Kokkos::View<int*, MemorySpace> new_end) {
  auto order = bins.order, offset = bins.offset;
  const ParticleViews<MemorySpace> src = p, dst = scratch;
  const RebuildSet<MemorySpace> s = set;
  const MemberGrids<MemorySpace> g = grids;
  const int nbins = grids.bins;
  Kokkos::parallel_for(
      "kdem::replica_ends", Kokkos::RangePolicy<ExecSpace>(space, 0, set.replicas),
      KOKKOS_LAMBDA(const int r) {
        if (!s.member(r)) {
          new_end(r) = s.end(r);
          return;
        }
        const int first = offset(g.key_base(r));
        new_end(r) = s.base(r) + offset(g.key_base(r) + g.grid(r).cells()) - first;
      });
  Kokkos::parallel_for(
      "kdem::gather_particles", Kokkos::RangePolicy<ExecSpace>(space, 0, set.hi - set.lo),
      KOKKOS_LAMBDA(const int t) {
        if (t >= offset(nbins)) return;
        const int i = order(t);
        const int r = s.replica_of(i);
        copy_particle(src, dst, i, s.base(r) + t - offset(g.key_base(r)));
      });
  Kokkos::parallel_for(
      "kdem::gather_back", Kokkos::RangePolicy<ExecSpace>(space, set.lo, set.hi), KOKKOS_LAMBDA(const int i) {
        const int r = s.live_member(i);
        if (r < 0) return;
        copy_particle(dst, src, i, i);
        if (i >= new_end(r)) {  // left through the outlet or with its retired replica
          src.flags(i) = kFrozen | kGone;
          for (int c = 0; c < 3; ++c) {
            src.v(i, c) = 0.0;
            src.omega(i, c) = 0.0;
          }
        }
      });
}

// x_at_build = x for the members' live rows: the reference of their rebuild trigger.
template <class ExecSpace, class MemorySpace>
void mark_build_positions(const ExecSpace& space, const ParticleViews<MemorySpace>& p,
                          const RebuildSet<MemorySpace>& set) {
  auto x = p.x, x_at_build = p.x_at_build;
  const RebuildSet<MemorySpace> s = set;
  Kokkos::parallel_for(
      "kdem::mark_build_position", Kokkos::RangePolicy<ExecSpace>(space, set.lo, set.hi),
      KOKKOS_LAMBDA(const int i) {
        if (s.live_member(i) < 0) return;
        for (int c = 0; c < 3; ++c) x_at_build(i, c) = x(i, c);
      });
}

// Visits the candidate partners j > i of live row i of member r in a fixed order,
// in r's own grid (rows of a cell: slot + base(r) - offset(key_base(r))).
template <class MemorySpace>
struct MemberStencil {
  typename ParticleViews<MemorySpace>::vec3_view x;
  typename ParticleViews<MemorySpace>::real_view radius;
  typename ParticleViews<MemorySpace>::flag_view flags;
  Kokkos::View<const int*, MemorySpace> bin_offset;
  RebuildSet<MemorySpace> set;
  MemberGrids<MemorySpace> grids;
  double skin;

  template <class Visit>
  KOKKOS_INLINE_FUNCTION void operator()(const int i, const int r, Visit&& visit) const {
    const BinGrid& grid = grids.grid(r);
    const int kb = grids.key_base(r);
    const int shift = set.base(r) - bin_offset(kb);
    const int cx = grid.cell_1d(x(i, 0), 0), cy = grid.cell_1d(x(i, 1), 1), cz = grid.cell_1d(x(i, 2), 2);
    const int own = grid.key(0, cx, cy, cz);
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
          const int key = grid.key(0, xx, y, z);
          if (key < own) continue;  // those cells hold only j < i
          for (int slot = bin_offset(kb + key); slot < bin_offset(kb + key + 1); ++slot) {
            const int j = slot + shift;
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

// Pairs per live member row into row_scan(i - lo), scanned over the span; then
// per member its pair total (pairs_out), live end and lost particles into
// report(r) = {end, pairs, lost}.
template <class ExecSpace, class MemorySpace>
void member_pair_count(const ExecSpace& space, const MemberStencil<MemorySpace>& stencil,
                       Kokkos::View<int*, MemorySpace> row_scan, Kokkos::View<int*, MemorySpace> pairs_out,
                       Kokkos::View<int* [3], Kokkos::LayoutRight, MemorySpace> report) {
  const RebuildSet<MemorySpace> s = stencil.set;
  const MemberStencil<MemorySpace> for_each_partner = stencil;
  const int lo = s.lo, span = s.hi - s.lo;
  Kokkos::parallel_for(
      "kdem::pair_count", Kokkos::RangePolicy<ExecSpace>(space, s.lo, s.hi), KOKKOS_LAMBDA(const int i) {
        const int r = s.live_member(i);
        int c = 0;
        if (r >= 0) for_each_partner(i, r, [&](int) { ++c; });
        row_scan(i - lo) = c;
      });
  exclusive_scan_in_place<ExecSpace>(space, "kdem::pair_scan", row_scan, span);
  Kokkos::parallel_for(
      "kdem::pair_totals", Kokkos::RangePolicy<ExecSpace>(space, 0, s.replicas), KOKKOS_LAMBDA(const int r) {
        if (s.member(r)) pairs_out(r) = row_scan(s.end(r) - lo) - row_scan(s.base(r) - lo);
        report(r, 0) = s.end(r);
        report(r, 1) = pairs_out(r);
        const int lost_key = for_each_partner.grids.key_base(r) + for_each_partner.grids.grid(r).cells() + 1;
        report(r, 2) = s.member(r)
                           ? for_each_partner.bin_offset(lost_key + 1) - for_each_partner.bin_offset(lost_key)
                           : 0;
      });
}

// An inert slot of replica r: its sentinel with itself, never in contact.
template <class MemorySpace>
KOKKOS_INLINE_FUNCTION void make_inert(const PairList<MemorySpace>& list, int k, int sentinel) {
  list.owner(k) = sentinel;
  list.partner(k) = sentinel;
  list.touch(k) = 0;
  list.reduced(k, 0) = 0.0;
  list.reduced(k, 1) = 0.0;
  for (int c = 0; c < 3; ++c) list.force_terms(k, c) = 0.0;
  if (list.shear.extent(0) > 0)
    for (int c = 0; c < 3; ++c) {
      list.shear(k, c) = 0.0;
      list.torque_terms(k, c) = 0.0;
    }
}

// The members' pairs into their segments (row ranges from row_scan), dead rows
// at the segment end, and the rest of each member's segment inert.
template <class ExecSpace, class MemorySpace>
void member_pair_fill(const ExecSpace& space, const ParticleViews<MemorySpace>& p,
                      const MemberStencil<MemorySpace>& stencil, Kokkos::View<int*, MemorySpace> row_scan,
                      bool pair_friction, const PairList<MemorySpace>& list) {
  const RebuildSet<MemorySpace> s = stencil.set;
  const MemberStencil<MemorySpace> for_each_partner = stencil;
  const PairList<MemorySpace> l = list;
  auto radius = p.radius, mass = p.mass;
  auto flags = p.flags;
  const int lo = s.lo;
  Kokkos::parallel_for(
      "kdem::pair_fill", Kokkos::RangePolicy<ExecSpace>(space, s.lo, s.hi), KOKKOS_LAMBDA(const int i) {
        const int r = s.replica_of(i);
        if (!s.member(r)) return;
        if (i >= s.end(r)) {
          l.offsets(i) = s.pair_base(r) + s.pairs(r);
          return;
        }
        int slot = s.pair_base(r) + row_scan(i - lo) - row_scan(s.base(r) - lo);
        l.offsets(i) = slot;
        for_each_partner(i, r, [&](int j) {
          l.owner(slot) = i;
          l.touch(slot) = 0;  // history restore marks the pairs that were touching
          l.partner(slot) = j;
          // A pair out of contact has zero terms: the force gather adds them unread.
          for (int c = 0; c < 3; ++c) l.force_terms(slot, c) = 0.0;
          if (pair_friction)
            for (int c = 0; c < 3; ++c) l.torque_terms(slot, c) = 0.0;
          // The operations the law performed per contact before (and LAMMPS does).
          const double ri = radius(i), rj = radius(j), mi = mass(i), mj = mass(j);
          l.reduced(slot, 0) = ri * rj / (ri + rj);
          l.reduced(slot, 1) = (flags(i) & kFrozen) ? mj : ((flags(j) & kFrozen) ? mi : mi * mj / (mi + mj));
          ++slot;
        });
      });
}

// Slots [k_lo, k_hi) of the members' segments past their live pairs: inert.
template <class ExecSpace, class MemorySpace>
void member_slack_inert(const ExecSpace& space, const RebuildSet<MemorySpace>& set,
                        const PairList<MemorySpace>& list, int k_lo, int k_hi) {
  const RebuildSet<MemorySpace> s = set;
  const PairList<MemorySpace> l = list;
  Kokkos::parallel_for(
      "kdem::pair_slack", Kokkos::RangePolicy<ExecSpace>(space, k_lo, k_hi), KOKKOS_LAMBDA(const int k) {
        const int r = s.segment_of(k);
        if (s.member(r) && k >= s.pair_base(r) + s.pairs(r)) make_inert(l, k, s.sentinel(r));
      });
}

// The members' gather lists (each live row's pairs, as i or j, sorted by partner
// id) in their gather segments; dead rows at the segment end. row_scan is scratch.
template <class ExecSpace, class MemorySpace>
void member_gather_list(const ExecSpace& space, const ParticleViews<MemorySpace>& p,
                        const RebuildSet<MemorySpace>& set, Kokkos::View<int*, MemorySpace> row_scan,
                        int k_lo, int k_hi, const PairList<MemorySpace>& list) {
  const RebuildSet<MemorySpace> s = set;
  auto offsets = list.offsets, g_offsets = list.gather_offsets, g_cursor = list.gather_cursor;
  auto owner = list.owner, partner = list.partner;
  auto gather = list.gather;
  auto code = list.gather_code;
  auto id = p.id;
  const int lo = s.lo, span = s.hi - s.lo;
  const Kokkos::RangePolicy<ExecSpace> rows(space, s.lo, s.hi), slots(space, k_lo, k_hi);
  Kokkos::parallel_for(
      "kdem::gather_init", rows, KOKKOS_LAMBDA(const int i) {
        row_scan(i - lo) = s.live_member(i) >= 0 ? offsets(i + 1) - offsets(i) : 0;
      });
  Kokkos::parallel_for(
      "kdem::gather_count", slots, KOKKOS_LAMBDA(const int k) {
        if (s.live_slot(k) >= 0) Kokkos::atomic_add(&row_scan(partner(k) - lo), 1);
      });
  exclusive_scan_in_place<ExecSpace>(space, "kdem::gather_scan", row_scan, span);
  Kokkos::parallel_for(
      "kdem::gather_own", rows, KOKKOS_LAMBDA(const int i) {
        const int r = s.replica_of(i);
        if (!s.member(r)) return;
        if (i >= s.end(r)) {
          g_offsets(i) = 2 * (s.pair_base(r) + s.pairs(r));
          return;
        }
        int slot = 2 * s.pair_base(r) + row_scan(i - lo) - row_scan(s.base(r) - lo);
        g_offsets(i) = slot;
        for (int k = offsets(i); k < offsets(i + 1); ++k) gather(slot++) = gather_entry(id(partner(k)), k, 0);
        g_cursor(i) = slot;
      });
  Kokkos::parallel_for(
      "kdem::gather_partner", slots, KOKKOS_LAMBDA(const int k) {
        if (s.live_slot(k) >= 0)
          gather(Kokkos::atomic_fetch_add(&g_cursor(partner(k)), 1)) = gather_entry(id(owner(k)), k, 1);
      });
  Kokkos::parallel_for(
      "kdem::gather_sort", rows, KOKKOS_LAMBDA(const int i) {
        if (s.live_member(i) >= 0) insertion_sort_row(gather, g_offsets(i), g_offsets(i + 1));
      });
  Kokkos::parallel_for(
      "kdem::gather_codes", Kokkos::RangePolicy<ExecSpace>(space, 2 * k_lo, 2 * k_hi),
      KOKKOS_LAMBDA(const int q) {
        const int r = s.segment_of(q, 2);
        if (s.member(r) && q < 2 * (s.pair_base(r) + s.pairs(r)))
          code(q) = static_cast<int>(gather(q) & 0xffffffffu);
      });
}

// New segment sizes: `to` is allocated for the layout `to_base` (nrep + 1
// starts); every slot of it starts inert, then each non-member's live pairs and
// gather codes move from `from` (laid out by set.pair_base) shifted by its
// segment's move, and its rows' ranges with them. The members' segments are
// filled by the build that follows. Not a list build: nothing is searched.
template <class ExecSpace, class MemorySpace>
void relayout_pairs(const ExecSpace& space, const RebuildSet<MemorySpace>& set,
                    const PairList<MemorySpace>& from, int from_slots,
                    Kokkos::View<int*, MemorySpace> to_base, int to_slots, int rows,
                    const PairList<MemorySpace>& to) {
  const RebuildSet<MemorySpace> s = set;
  const PairList<MemorySpace> a = from, b = to;
  const int nrep = set.replicas;
  Kokkos::parallel_for(
      "kdem::relayout_inert", Kokkos::RangePolicy<ExecSpace>(space, 0, to_slots),
      KOKKOS_LAMBDA(const int k) { make_inert(b, k, s.sentinel(pair_segment(to_base, nrep, k, 1))); });
  Kokkos::parallel_for(
      "kdem::relayout_pairs", Kokkos::RangePolicy<ExecSpace>(space, 0, from_slots),
      KOKKOS_LAMBDA(const int k) {
        const int r = s.segment_of(k);
        if (s.member(r) || k >= s.pair_base(r) + s.pairs(r)) return;
        const int m = k - s.pair_base(r) + to_base(r);
        b.owner(m) = a.owner(k);
        b.partner(m) = a.partner(k);
        b.touch(m) = a.touch(k);
        for (int c = 0; c < 2; ++c) b.reduced(m, c) = a.reduced(k, c);
        for (int c = 0; c < 3; ++c) b.force_terms(m, c) = a.force_terms(k, c);
        if (a.shear.extent(0) > 0)
          for (int c = 0; c < 3; ++c) {
            b.shear(m, c) = a.shear(k, c);
            b.torque_terms(m, c) = a.torque_terms(k, c);
          }
      });
  Kokkos::parallel_for(
      "kdem::relayout_gather", Kokkos::RangePolicy<ExecSpace>(space, 0, 2 * from_slots),
      KOKKOS_LAMBDA(const int q) {
        const int r = s.segment_of(q, 2);
        if (s.member(r) || q >= 2 * (s.pair_base(r) + s.pairs(r))) return;
        const int shift = 2 * (to_base(r) - s.pair_base(r));
        b.gather_code(q + shift) = a.gather_code(q) + shift;
      });
  Kokkos::parallel_for(
      "kdem::relayout_rows", Kokkos::RangePolicy<ExecSpace>(space, 0, rows), KOKKOS_LAMBDA(const int i) {
        const int r = s.replica_of(i);
        if (s.member(r)) return;
        const int shift = to_base(r) - s.pair_base(r);
        b.offsets(i) = a.offsets(i) + shift;
        b.gather_offsets(i) = a.gather_offsets(i) + 2 * shift;
      });
}

}  // namespace kernels
}  // namespace kdem
