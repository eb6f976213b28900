// The hopper's measurement kernels (docs/hopper.md): the opening box's exit
// profile and packing volume, the velocity field, the centre line and the slab
// stress, accumulated in fixed point (core/kernels/sums.hpp) so every output is
// bit-identical for any thread count.
#pragma once

#include <Kokkos_Core.hpp>
#include <cstdint>
#include <vector>

#include "core/kernels/sums.hpp"
#include "kdem/compat.hpp"
#include "kdem/particles.hpp"

namespace kdem {
namespace kernels {

// Geometry of the hopper measurements (docs/hopper.md).
struct HopperProbe {
  double xc;                      // centre of the opening
  double zc;                      // ... in z (the circular orifice's axis)
  double half_open;               // a / 2 (the orifice: D / 2)
  int circle;                     // 1: a circular orifice on the axis (xc, zc); 0: the slot
  double box_lo_y, box_hi_y;      // the opening box in y
  double above_lo_y, above_hi_y;  // the packing box one diameter high on the base's top
  double exit_bin;                // bin width of exit profiles (x across the slot, radius in the orifice)
  int exit_bins;
  double cell;             // velocity-field cell side
  int field_nx, field_ny;  // cells over 0 <= x < width, 0 <= y < field_height
  int centre_ny;           // 1x1 cells along the centre line, 0 <= y < centre_ny
  double g;                // |gravity|
};

// Whether a sphere centred at (px, pz) is over the outlet, and where across it:
// u = x from the slot's left edge (0 <= u < a), or the distance from the
// orifice's axis (0 <= u < D/2).
KOKKOS_INLINE_FUNCTION bool over_outlet(const HopperProbe& pr, double px, double pz, double& u) {
  if (pr.circle) {
    const double dx = px - pr.xc, dz = pz - pr.zc;
    u = compat::sqrt(dx * dx + dz * dz);
    return u < pr.half_open;
  }
  u = px - (pr.xc - pr.half_open);
  return u >= 0 && u < 2 * pr.half_open;
}

// The centre line's column: |x - xc| < 1/2 (through the slot's whole depth),
// and |z - zc| < 1/2 about the orifice's axis.
KOKKOS_INLINE_FUNCTION bool in_centre_column(const HopperProbe& pr, double px, double pz) {
  return (px - pr.xc) * (px - pr.xc) < 0.25 && (!pr.circle || (pz - pr.zc) * (pz - pr.zc) < 0.25);
}

// The velocity field's cells span the slot's whole depth; in a silo, the slab
// |z - zc| < 1/2 through the axis (a vertical section of the axisymmetric flow).
KOKKOS_INLINE_FUNCTION bool in_field_section(const HopperProbe& pr, double pz) {
  return !pr.circle || (pz - pr.zc) * (pz - pr.zc) < 0.25;
}

template <class MemorySpace>
struct FlowAccumulators {
  using acc_view = Kokkos::View<long long*, MemorySpace>;
  acc_view exit_count, exit_h, exit_speed;   // per x-bin at the opening (exit_speed: sum of |v|)
  acc_view field_count, field_vx, field_vy;  // per cell (row-major, x fastest)
  acc_view centre_count, centre_vy;          // per 1x1 cell along the centre line
  acc_view centre_lag_count, centre_lag_ay;  // ... tracked spheres' a_y (track_centre_line)
  void allocate(const HopperProbe& p) {
    exit_count = acc_view("kdem::exit_count", p.exit_bins);
    exit_h = acc_view("kdem::exit_h", p.exit_bins);
    exit_speed = acc_view("kdem::exit_speed", p.exit_bins);
    const int cells = p.field_nx * p.field_ny;
    field_count = acc_view("kdem::field_count", cells);
    field_vx = acc_view("kdem::field_vx", cells);
    field_vy = acc_view("kdem::field_vy", cells);
    centre_count = acc_view("kdem::centre_count", p.centre_ny);
    centre_vy = acc_view("kdem::centre_vy", p.centre_ny);
    centre_lag_count = acc_view("kdem::centre_lag_count", p.centre_ny);
    centre_lag_ay = acc_view("kdem::centre_lag_ay", p.centre_ny);
  }
};

// Adds one sample of the exit profile, the velocity field and the centre line,
// over particles [begin, end) (one replica's range in a batch).
template <class ExecSpace, class MemorySpace>
void accumulate_flow(const ExecSpace& space, const ParticleViews<MemorySpace>& p, int begin, int end,
                     const HopperProbe& probe, const FlowAccumulators<MemorySpace>& acc) {
  auto x = p.x, v = p.v;
  auto flags = p.flags;
  const FlowAccumulators<MemorySpace> a = acc;
  const HopperProbe pr = probe;
  Kokkos::parallel_for(
      "kdem::accumulate_flow", Kokkos::RangePolicy<ExecSpace>(space, begin, end), KOKKOS_LAMBDA(const int i) {
        if (flags(i) & kFrozen) return;
        const double px = x(i, 0), py = x(i, 1), pz = x(i, 2);
        const double vx = v(i, 0), vy = v(i, 1), vz = v(i, 2);
        double rel;
        if (py >= pr.box_lo_y && py < pr.box_hi_y && over_outlet(pr, px, pz, rel)) {
          int b = static_cast<int>(rel / pr.exit_bin);
          if (b >= pr.exit_bins) b = pr.exit_bins - 1;
          const double v2 = vx * vx + vy * vy + vz * vz;
          Kokkos::atomic_add(&a.exit_count(b), 1LL);
          Kokkos::atomic_add(&a.exit_h(b), to_fixed(v2 / (2.0 * pr.g)));
          Kokkos::atomic_add(&a.exit_speed(b), to_fixed(compat::sqrt(v2)));
        }
        if (px >= 0 && py >= 0 && in_field_section(pr, pz)) {
          const int cx = static_cast<int>(px / pr.cell), cy = static_cast<int>(py / pr.cell);
          if (cx < pr.field_nx && cy < pr.field_ny) {
            const int c = cy * pr.field_nx + cx;
            Kokkos::atomic_add(&a.field_count(c), 1LL);
            Kokkos::atomic_add(&a.field_vx(c), to_fixed(vx));
            Kokkos::atomic_add(&a.field_vy(c), to_fixed(vy));
          }
        }
        if (py >= 0 && in_centre_column(pr, px, pz)) {
          const int cy = static_cast<int>(py);
          if (cy < pr.centre_ny) {
            Kokkos::atomic_add(&a.centre_count(cy), 1LL);
            Kokkos::atomic_add(&a.centre_vy(cy), to_fixed(vy));
          }
        }
      });
}

// The exit samples: every mobile sphere in the opening box now, as (x from the
// opening's centre, or the distance from the orifice's axis; h = v^2 / 2g), written to out in particle order
// by one count-scan-fill pass over particles [begin, end). Returns how many spheres are in the box; those
// past out's extent are counted but not written.
template <class ExecSpace, class MemorySpace>
int collect_exit_samples(const ExecSpace& space, const ParticleViews<MemorySpace>& p, int begin, int end,
                         const HopperProbe& probe, const Kokkos::View<double* [2], MemorySpace>& out) {
  auto x = p.x, v = p.v;
  auto flags = p.flags;
  const HopperProbe pr = probe;
  const Kokkos::View<double* [2], MemorySpace> rec = out;
  const int capacity = static_cast<int>(out.extent(0));
  int total = 0;
  Kokkos::parallel_scan(
      "kdem::collect_exit_samples", Kokkos::RangePolicy<ExecSpace>(space, begin, end),
      KOKKOS_LAMBDA(const int i, int& offset, const bool final) {
        if (flags(i) & kFrozen) return;
        double rel;
        if (!(x(i, 1) >= pr.box_lo_y && x(i, 1) < pr.box_hi_y && over_outlet(pr, x(i, 0), x(i, 2), rel)))
          return;
        if (final && offset < capacity) {
          const double vx = v(i, 0), vy = v(i, 1), vz = v(i, 2);
          rec(offset, 0) = pr.circle ? rel : rel - pr.half_open;
          rec(offset, 1) = (vx * vx + vy * vy + vz * vz) / (2.0 * pr.g);
        }
        offset += 1;
      },
      total);
  return total;
}

// Volume of mobile spheres inside a box of the opening's width (the orifice: a
// disc of its diameter) between heights lo_y and hi_y (centre within the box's
// width or disc; the part of each sphere inside the box's height exactly),
// fixed point, over particles [begin, end).
template <class ExecSpace, class MemorySpace>
long long opening_volume_fixed(const ExecSpace& space, const ParticleViews<MemorySpace>& p, int begin,
                               int end, const HopperProbe& probe, double lo_y, double hi_y) {
  auto x = p.x;
  auto radius = p.radius;
  auto flags = p.flags;
  const HopperProbe pr = probe;
  long long total = 0;
  Kokkos::parallel_reduce(
      "kdem::opening_volume", Kokkos::RangePolicy<ExecSpace>(space, begin, end),
      KOKKOS_LAMBDA(const int i, long long& sum) {
        if (flags(i) & kFrozen) return;
        const double dx = x(i, 0) - pr.xc, dz = pr.circle ? x(i, 2) - pr.zc : 0.0;
        if (dx * dx + dz * dz >= pr.half_open * pr.half_open) return;
        const double r = radius(i);
        const double u0 = (lo_y - x(i, 1)) > -r ? (lo_y - x(i, 1)) : -r;
        const double u1 = (hi_y - x(i, 1)) < r ? (hi_y - x(i, 1)) : r;
        if (u1 <= u0) return;
        const double pi = 3.14159265358979323846;
        const double vol = pi * (r * r * (u1 - u0) - (u1 * u1 * u1 - u0 * u0 * u0) / 3.0);
        sum += to_fixed(vol);
      },
      total);
  return total;
}

// --- the Lagrangian centre line: tracked positions track_every steps apart ------

// The last three position samples of every particle of a replica, by file id
// (so that a particle is found again after list builds reorder the views): x, y,
// z (only for the orifice, whose column is bounded in z) and the sample number
// that wrote them (-1: none), row id, column sample % 3.
template <class MemorySpace>
struct TrackRing {
  Kokkos::View<double*[3], Kokkos::LayoutRight, MemorySpace> x, y, z;
  Kokkos::View<std::int64_t* [3], Kokkos::LayoutRight, MemorySpace> stamp;
  void allocate(int slots, bool with_z) {
    x = decltype(x)(Kokkos::view_alloc(Kokkos::WithoutInitializing, "kdem::track_x"), slots);
    y = decltype(y)(Kokkos::view_alloc(Kokkos::WithoutInitializing, "kdem::track_y"), slots);
    z = decltype(z)(Kokkos::view_alloc(Kokkos::WithoutInitializing, "kdem::track_z"), with_z ? slots : 0);
    stamp = decltype(stamp)(Kokkos::view_alloc(Kokkos::WithoutInitializing, "kdem::track_stamp"), slots);
    Kokkos::deep_copy(stamp, std::int64_t(-1));
  }
};

// Sample number k of the tracked positions over particles [begin, end): each
// mobile particle present at samples k - 2, k - 1 and k whose middle position lies
// in the centre column (in_centre_column), 0 <= y < centre_ny adds
// a_y = (y_k - 2 y_(k-1) + y_(k-2)) / dt_sample^2 to the cell of y_(k-1) (the
// paper's finite differences of positions) in acc.centre_lag_*; then sample k is
// recorded. Each particle touches only its own id's row, and the sums are
// integer atomics: the same for any thread count and particle order.
template <class ExecSpace, class MemorySpace>
void track_centre_line(const ExecSpace& space, const ParticleViews<MemorySpace>& p, int begin, int end,
                       int id_offset, const HopperProbe& probe, const TrackRing<MemorySpace>& ring,
                       const FlowAccumulators<MemorySpace>& acc, std::int64_t k, double dt_sample) {
  auto x = p.x;
  auto id = p.id;
  auto flags = p.flags;
  const TrackRing<MemorySpace> t = ring;
  const FlowAccumulators<MemorySpace> a = acc;
  const HopperProbe pr = probe;
  const int slots = static_cast<int>(ring.stamp.extent(0));
  const int now = static_cast<int>(k % 3), mid = static_cast<int>((k + 2) % 3),
            old = static_cast<int>((k + 1) % 3);
  const double inv_dt2 = 1.0 / (dt_sample * dt_sample);
  Kokkos::parallel_for(
      "kdem::track_centre_line", Kokkos::RangePolicy<ExecSpace>(space, begin, end),
      KOKKOS_LAMBDA(const int i) {
        if (flags(i) & kFrozen) return;
        const int row = id(i) - id_offset;
        if (row < 0 || row >= slots) return;
        // k >= 2: "no sample" is stamp -1, which is k - 2 at k = 1.
        if (k >= 2 && t.stamp(row, mid) == k - 1 && t.stamp(row, old) == k - 2) {
          const double ym = t.y(row, mid), xm = t.x(row, mid), zm = pr.circle ? t.z(row, mid) : 0.0;
          if (in_centre_column(pr, xm, zm) && ym >= 0 && ym < pr.centre_ny) {
            const int cy = static_cast<int>(ym);
            Kokkos::atomic_add(&a.centre_lag_count(cy), 1LL);
            Kokkos::atomic_add(&a.centre_lag_ay(cy),
                               to_fixed((x(i, 1) - 2.0 * ym + t.y(row, old)) * inv_dt2));
          }
        }
        t.x(row, now) = x(i, 0);
        t.y(row, now) = x(i, 1);
        if (pr.circle) t.z(row, now) = x(i, 2);
        t.stamp(row, now) = k;
      });
}

// --- coarse-grained stress in horizontal slabs (docs/hopper.md, "Stress") ------

// Slabs y in [y0 + k h, y0 + (k + 1) h), k < slabs, spanning the whole width and
// depth (volume = h * area).
struct StressProbe {
  double y0;
  double h;
  int slabs;
  double area;  // width * depth
};

// Components of each slab's tensor, row-major sigma_ab (a: force or velocity
// component, b: branch or velocity component).
constexpr int kStressComponents = 9;
// Per-sample slab sums of pass 1: mass, then momentum x, y, z.
constexpr int kSlabMoments = 4;

template <class MemorySpace>
struct StressAccumulators {
  using acc_view = Kokkos::View<long long*, MemorySpace>;
  // Sums over samples, fixed point: stresses (already divided by the slab volume)
  // and the mass of the mobile spheres whose centre is in the slab.
  acc_view contact, kinetic, mass;
  // One sample's pass-1 moments (slab * kSlabMoments + c); scratch, reset per sample.
  acc_view moments;
  void allocate(const StressProbe& p) {
    contact = acc_view("kdem::stress_contact", static_cast<std::size_t>(p.slabs) * kStressComponents);
    kinetic = acc_view("kdem::stress_kinetic", static_cast<std::size_t>(p.slabs) * kStressComponents);
    mass = acc_view("kdem::stress_mass", p.slabs);
    moments = acc_view("kdem::stress_moments", static_cast<std::size_t>(p.slabs) * kSlabMoments);
  }
};

// Slab of height y (may be out of range: < 0 or >= slabs).
KOKKOS_INLINE_FUNCTION int slab_of(const StressProbe& pr, double y) {
  const double u = (y - pr.y0) / pr.h;
  return u < 0 ? -1 : (u >= pr.slabs ? pr.slabs : static_cast<int>(u));
}

// Slab of a sphere's centre for the kinetic part: -1 for frozen spheres and out of range.
KOKKOS_INLINE_FUNCTION int mobile_slab(const StressProbe& pr, std::uint32_t flags, double y) {
  const int s = slab_of(pr, y);
  return ((flags & kFrozen) || s >= pr.slabs) ? -1 : s;
}

// Adds one sample of the slab stresses, compressive positive:
//   contact: (1/V) sum over touching pairs of f_a r_b w, f the force on i, r = x_i - x_j,
//            w the fraction of the branch's vertical extent inside the slab;
//   kinetic: (1/V) sum over mobile spheres with centre in the slab of m v'_a v'_b,
//            v' = v - (the slab's mass-weighted mean velocity in this sample).
// Both f r and the bounds of the branch are symmetric in i <-> j (IEEE negation is
// exact), so a contribution does not depend on which particle owns the pair; all
// sums are integer atomics, so the result is the same for any thread count and
// any particle order (a resumed run sorts its particles differently).
// Leaves this sample's per-slab mass and momentum in acc.moments. Only particles
// [begin, end) and the pairs they own count (pairs never cross replicas).
template <class ExecSpace, class MemorySpace>
void accumulate_stress(const ExecSpace& space, const ParticleViews<MemorySpace>& p, int begin, int end,
                       const PairList<MemorySpace>& list, const StressProbe& probe,
                       const StressAccumulators<MemorySpace>& acc) {
  auto x = p.x, v = p.v;
  auto mass = p.mass;
  auto flags = p.flags;
  auto owner = list.owner, partner = list.partner;
  auto force_terms = list.force_terms;
  auto touch = list.touch;
  const StressAccumulators<MemorySpace> a = acc;
  const StressProbe pr = probe;
  const double inv_volume = 1.0 / (pr.h * pr.area);
  Kokkos::deep_copy(space, a.moments, 0LL);
  // Contacts: the branch is split between the slabs it crosses in proportion to its
  // vertical extent inside each, so that a thin slab sees the force carried across
  // it (with the midpoint rule a 1 d slab would hold 0, 1 or 2 contacts per sphere).
  Kokkos::parallel_for(
      "kdem::stress_contacts", Kokkos::RangePolicy<ExecSpace>(space, 0, list.pairs),
      KOKKOS_LAMBDA(const int k) {
        if (!touch(k)) return;
        const int i = owner(k), j = partner(k);
        if (i < begin || i >= end) return;
        const double r[3] = {x(i, 0) - x(j, 0), x(i, 1) - x(j, 1), x(i, 2) - x(j, 2)};
        const double f[3] = {force_terms(k, 0), force_terms(k, 1), force_terms(k, 2)};
        const double ylo = x(i, 1) < x(j, 1) ? x(i, 1) : x(j, 1);
        const double yhi = x(i, 1) < x(j, 1) ? x(j, 1) : x(i, 1);
        const double extent = yhi - ylo;
        int k0 = slab_of(pr, ylo), k1 = slab_of(pr, yhi);
        if (k1 < 0 || k0 >= pr.slabs) return;
        if (k0 < 0) k0 = 0;
        if (k1 >= pr.slabs) k1 = pr.slabs - 1;
        for (int s = k0; s <= k1; ++s) {
          double w = 1.0;  // a horizontal branch lies in one slab
          if (extent > 0) {
            const double lo = pr.y0 + s * pr.h, hi = lo + pr.h;
            const double seg = (yhi < hi ? yhi : hi) - (ylo > lo ? ylo : lo);
            w = seg / extent;
          }
          if (!(w > 0)) continue;
          const double scale = w * inv_volume;
          for (int c = 0; c < 3; ++c)
            for (int b = 0; b < 3; ++b)
              Kokkos::atomic_add(&a.contact(s * kStressComponents + 3 * c + b),
                                 to_fixed(f[c] * r[b] * scale));
        }
      });
  // Pass 1: each slab's mass and momentum in this sample (mobile spheres, by centre).
  Kokkos::parallel_for(
      "kdem::stress_moments", Kokkos::RangePolicy<ExecSpace>(space, begin, end), KOKKOS_LAMBDA(const int i) {
        const int s = mobile_slab(pr, flags(i), x(i, 1));
        if (s < 0) return;
        const double m = mass(i);
        Kokkos::atomic_add(&a.moments(s * kSlabMoments), to_fixed(m));
        for (int c = 0; c < 3; ++c)
          Kokkos::atomic_add(&a.moments(s * kSlabMoments + 1 + c), to_fixed(m * v(i, c)));
      });
  // Pass 2: velocity fluctuations about the slab's mean (the mean from the integer
  // sums of pass 1, so it too is independent of the thread count).
  Kokkos::parallel_for(
      "kdem::stress_kinetic", Kokkos::RangePolicy<ExecSpace>(space, begin, end), KOKKOS_LAMBDA(const int i) {
        const int s = mobile_slab(pr, flags(i), x(i, 1));
        if (s < 0) return;
        const double m = mass(i);
        const double ms = static_cast<double>(a.moments(s * kSlabMoments));
        double dv[3];
        for (int c = 0; c < 3; ++c)
          dv[c] = v(i, c) - static_cast<double>(a.moments(s * kSlabMoments + 1 + c)) / ms;
        Kokkos::atomic_add(&a.mass(s), to_fixed(m));
        for (int c = 0; c < 3; ++c)
          for (int b = 0; b < 3; ++b)
            Kokkos::atomic_add(&a.kinetic(s * kStressComponents + 3 * c + b),
                               to_fixed(m * dv[c] * dv[b] * inv_volume));
      });
}

}  // namespace kernels
}  // namespace kdem
