// Deterministic sums: integer fixed-point for histograms (to_fixed), fixed-size
// blocks summed in order for floating-point totals, so every total written out is
// bit-identical for any thread count; and the engine's kinetic-energy sum.
#pragma once

#include <Kokkos_Core.hpp>
#include <cstdint>
#include <vector>

#include "kdem/particles.hpp"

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
double deterministic_sum(const ExecSpace& space, const char* label, int n, const Value& value,
                         Kokkos::View<double*, MemorySpace>& blocks) {
  constexpr int kBlock = 256;
  const int nb = (n + kBlock - 1) / kBlock;
  if (static_cast<int>(blocks.extent(0)) < nb)
    blocks = Kokkos::View<double*, MemorySpace>(
        Kokkos::view_alloc(Kokkos::WithoutInitializing, std::string("kdem::sum_blocks")), nb);
  auto b = blocks;
  Kokkos::parallel_for(
      label, Kokkos::RangePolicy<ExecSpace>(space, 0, nb), KOKKOS_LAMBDA(const int blk) {
        double s = 0.0;
        const int end = (blk + 1) * kBlock < n ? (blk + 1) * kBlock : n;
        for (int i = blk * kBlock; i < end; ++i) s += value(i);
        b(blk) = s;
      });
  auto host =
      Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), Kokkos::subview(b, Kokkos::make_pair(0, nb)));
  double total = 0.0;
  for (int k = 0; k < nb; ++k) total += host(k);
  return total;
}

// Kinetic energy (translational + rotational) of the mobile particles in rows
// [begin, end) whose ids lie in [id_offset, id_offset + slots). Settling stops on
// this value, so it must depend neither on the thread count nor on the particles'
// memory order (which follows list rebuilds, and so differs after a resume): the
// energies are placed at their ids in `by_id` and summed in id order, in fixed
// blocks, so a replica's sum repeats its single run's exactly. Very sparse ids
// (slots > 16 capacity + 2^20) are summed in memory order instead (still
// independent of the thread count).
template <class ExecSpace, class MemorySpace>
double kinetic_energy_sum(const ExecSpace& space, const ParticleViews<MemorySpace>& p, int begin, int end,
                          int id_offset, int slots, int capacity, Kokkos::View<double*, MemorySpace> by_id,
                          Kokkos::View<double*, MemorySpace>& sum_blocks) {
  auto v = p.v, w = p.omega;
  auto mass = p.mass, radius = p.radius;
  auto flags = p.flags;
  auto id = p.id;
  if (static_cast<long>(slots) > 16L * capacity + (1L << 20)) {
    return deterministic_sum<ExecSpace>(
        space, "kdem::kinetic_energy", end - begin,
        KOKKOS_LAMBDA(const int k) {
          const int i = begin + k;
          if (flags(i) & kFrozen) return 0.0;
          const double m = mass(i), inertia = 0.4 * m * radius(i) * radius(i);
          double e = 0.0;
          for (int c = 0; c < 3; ++c) e += m * v(i, c) * v(i, c) + inertia * w(i, c) * w(i, c);
          return 0.5 * e;
        },
        sum_blocks);
  }
  Kokkos::deep_copy(space, Kokkos::subview(by_id, Kokkos::make_pair(id_offset, id_offset + slots)), 0.0);
  Kokkos::parallel_for(
      "kdem::kinetic_energy_by_id", Kokkos::RangePolicy<ExecSpace>(space, begin, end),
      KOKKOS_LAMBDA(const int i) {
        if (flags(i) & kFrozen) return;
        const double m = mass(i), inertia = 0.4 * m * radius(i) * radius(i);
        double e = 0.0;
        for (int c = 0; c < 3; ++c) e += m * v(i, c) * v(i, c) + inertia * w(i, c) * w(i, c);
        by_id(id(i)) = 0.5 * e;
      });
  return deterministic_sum<ExecSpace>(
      space, "kdem::kinetic_energy", slots, KOKKOS_LAMBDA(const int k) { return by_id(id_offset + k); },
      sum_blocks);
}

}  // namespace kernels
}  // namespace kdem
