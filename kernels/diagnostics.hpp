// Measurement kernels. Every sum whose result is written out is deterministic:
// integer fixed-point atomics for histograms, fixed-size blocks summed in order for
// floating-point totals, so outputs are bit-identical for any thread count.
#pragma once

#include "kdem/particles.hpp"

#include <Kokkos_Core.hpp>
#include <cstdint>
#include <vector>

namespace kdem {
namespace kernels {

// Fixed-point scale of histogram accumulators (2^28: resolution 3.7e-9).
constexpr double kFixedScale = 268435456.0;

KOKKOS_INLINE_FUNCTION long long to_fixed(double v) {
  return static_cast<long long>(v * kFixedScale + (v >= 0 ? 0.5 : -0.5));
}

// Sum of value(i) for i < n: blocks of 256 summed in order on the device, block
// sums in order on the host. Independent of the thread count.
template <class ExecSpace, class MemorySpace, class Value>
double deterministic_sum(const char* label, int n, const Value& value, Kokkos::View<double*, MemorySpace>& blocks) {
  constexpr int kBlock = 256;
  const int nb = (n + kBlock - 1) / kBlock;
  if (static_cast<int>(blocks.extent(0)) < nb)
    blocks = Kokkos::View<double*, MemorySpace>(Kokkos::view_alloc(Kokkos::WithoutInitializing, std::string("kdem::sum_blocks")), nb);
  auto b = blocks;
  Kokkos::parallel_for(
      label, Kokkos::RangePolicy<ExecSpace>(0, nb), KOKKOS_LAMBDA(const int blk) {
        double s = 0.0;
        const int end = (blk + 1) * kBlock < n ? (blk + 1) * kBlock : n;
        for (int i = blk * kBlock; i < end; ++i) s += value(i);
        b(blk) = s;
      });
  auto host = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), Kokkos::subview(b, Kokkos::make_pair(0, nb)));
  double total = 0.0;
  for (int k = 0; k < nb; ++k) total += host(k);
  return total;
}

// Geometry of the hopper measurements (docs/hopper.md).
struct HopperProbe {
  double xc;          // centre of the opening
  double half_open;   // a / 2
  double box_lo_y, box_hi_y;  // the opening box in y
  double exit_bin;    // x-bin width of exit profiles
  int exit_bins;
  double cell;        // velocity-field cell side
  int field_nx, field_ny;  // cells over 0 <= x < width, 0 <= y < field_height
  int centre_ny;      // 1x1 cells along the centre line, 0 <= y < centre_ny
  double g;           // |gravity|
};

template <class MemorySpace>
struct FlowAccumulators {
  using acc_view = Kokkos::View<long long*, MemorySpace>;
  acc_view exit_count, exit_h;                      // per x-bin at the opening
  acc_view field_count, field_vx, field_vy;         // per cell (row-major, x fastest)
  acc_view centre_count, centre_vy;                 // per 1x1 cell along the centre line
  void allocate(const HopperProbe& p) {
    exit_count = acc_view("kdem::exit_count", p.exit_bins);
    exit_h = acc_view("kdem::exit_h", p.exit_bins);
    const int cells = p.field_nx * p.field_ny;
    field_count = acc_view("kdem::field_count", cells);
    field_vx = acc_view("kdem::field_vx", cells);
    field_vy = acc_view("kdem::field_vy", cells);
    centre_count = acc_view("kdem::centre_count", p.centre_ny);
    centre_vy = acc_view("kdem::centre_vy", p.centre_ny);
  }
};

// Adds one sample of the exit profile, the velocity field and the centre line.
template <class ExecSpace, class MemorySpace>
void accumulate_flow(const ParticleViews<MemorySpace>& p, const HopperProbe& probe,
                     const FlowAccumulators<MemorySpace>& acc) {
  auto x = p.x, v = p.v;
  auto flags = p.flags;
  const FlowAccumulators<MemorySpace> a = acc;
  const HopperProbe pr = probe;
  Kokkos::parallel_for(
      "kdem::accumulate_flow", Kokkos::RangePolicy<ExecSpace>(0, p.count), KOKKOS_LAMBDA(const int i) {
        if (flags(i) & kFrozen) return;
        const double px = x(i, 0), py = x(i, 1);
        const double vx = v(i, 0), vy = v(i, 1), vz = v(i, 2);
        const double rel = px - (pr.xc - pr.half_open);
        if (py >= pr.box_lo_y && py < pr.box_hi_y && rel >= 0 && rel < 2 * pr.half_open) {
          int b = static_cast<int>(rel / pr.exit_bin);
          if (b >= pr.exit_bins) b = pr.exit_bins - 1;
          Kokkos::atomic_add(&a.exit_count(b), 1LL);
          Kokkos::atomic_add(&a.exit_h(b), to_fixed((vx * vx + vy * vy + vz * vz) / (2.0 * pr.g)));
        }
        if (px >= 0 && py >= 0) {
          const int cx = static_cast<int>(px / pr.cell), cy = static_cast<int>(py / pr.cell);
          if (cx < pr.field_nx && cy < pr.field_ny) {
            const int c = cy * pr.field_nx + cx;
            Kokkos::atomic_add(&a.field_count(c), 1LL);
            Kokkos::atomic_add(&a.field_vx(c), to_fixed(vx));
            Kokkos::atomic_add(&a.field_vy(c), to_fixed(vy));
          }
        }
        if (py >= 0 && (px - pr.xc) * (px - pr.xc) < 0.25) {
          const int cy = static_cast<int>(py);
          if (cy < pr.centre_ny) {
            Kokkos::atomic_add(&a.centre_count(cy), 1LL);
            Kokkos::atomic_add(&a.centre_vy(cy), to_fixed(vy));
          }
        }
      });
}

// Volume of mobile spheres inside the opening box (centre within the box's
// width; the part of each sphere inside the box's height exactly), fixed point.
template <class ExecSpace, class MemorySpace>
long long opening_volume_fixed(const ParticleViews<MemorySpace>& p, const HopperProbe& probe) {
  auto x = p.x;
  auto radius = p.radius;
  auto flags = p.flags;
  const HopperProbe pr = probe;
  long long total = 0;
  Kokkos::parallel_reduce(
      "kdem::opening_volume", Kokkos::RangePolicy<ExecSpace>(0, p.count),
      KOKKOS_LAMBDA(const int i, long long& sum) {
        if (flags(i) & kFrozen) return;
        const double dx = x(i, 0) - pr.xc;
        if (dx * dx >= pr.half_open * pr.half_open) return;
        const double r = radius(i);
        const double u0 = (pr.box_lo_y - x(i, 1)) > -r ? (pr.box_lo_y - x(i, 1)) : -r;
        const double u1 = (pr.box_hi_y - x(i, 1)) < r ? (pr.box_hi_y - x(i, 1)) : r;
        if (u1 <= u0) return;
        const double pi = 3.14159265358979323846;
        const double vol = pi * (r * r * (u1 - u0) - (u1 * u1 * u1 - u0 * u0 * u0) / 3.0);
        sum += to_fixed(vol);
      },
      total);
  return total;
}

}  // namespace kernels
}  // namespace kdem
