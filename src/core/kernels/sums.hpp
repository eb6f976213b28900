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

// What an energy sum covers. The settle test sums both parts of the mobile
// particles; LAMMPS' computes (ke, erotate/sphere) one part of a group's atoms,
// frozen ones included.
template <class MemorySpace>
struct EnergyParts {
  bool translational = true, rotational = true, frozen = false;
  Kokkos::View<const std::uint8_t*, MemorySpace> in_group;  // by type, 1 if summed; empty: every type
};

// The energy of particle i that `parts` covers (0 if it covers none of i).
template <class MemorySpace>
struct ParticleEnergy {
  ParticleViews<MemorySpace> p;
  EnergyParts<MemorySpace> parts;
  KOKKOS_INLINE_FUNCTION double operator()(int i) const {
    if ((p.flags(i) & kFrozen) && !parts.frozen) return 0.0;
    const int ngroup = static_cast<int>(parts.in_group.extent(0));
    if (ngroup > 0 && (p.type(i) < 0 || p.type(i) >= ngroup || !parts.in_group(p.type(i)))) return 0.0;
    const double m = p.mass(i), inertia = 0.4 * m * p.radius(i) * p.radius(i);
    double e = 0.0;
    for (int c = 0; c < 3; ++c) {
      const double t = parts.translational ? m * p.v(i, c) * p.v(i, c) : 0.0;
      const double r = parts.rotational ? inertia * p.omega(i, c) * p.omega(i, c) : 0.0;
      e += t + r;
    }
    return 0.5 * e;
  }
};

// The energy `parts` covers of the particles in rows [begin, end) whose ids lie
// in [id_offset, id_offset + slots). Settling stops on this value, so it must
// depend neither on the thread count nor on the particles' memory order (which
// follows list rebuilds, and so differs after a resume): the energies are placed
// at their ids in `by_id` and summed in id order, in fixed blocks, so a replica's
// sum repeats its single run's exactly. Very sparse ids (slots > 16 capacity +
// 2^20) are summed in memory order instead (still independent of the thread
// count).
template <class ExecSpace, class MemorySpace>
double energy_sum(const ExecSpace& space, const ParticleViews<MemorySpace>& p, int begin, int end,
                  int id_offset, int slots, int capacity, Kokkos::View<double*, MemorySpace> by_id,
                  Kokkos::View<double*, MemorySpace>& sum_blocks,
                  const EnergyParts<MemorySpace>& parts = {}) {
  const ParticleEnergy<MemorySpace> energy{p, parts};
  if (static_cast<long>(slots) > 16L * capacity + (1L << 20))
    return deterministic_sum<ExecSpace>(
        space, "kdem::kinetic_energy", end - begin, KOKKOS_LAMBDA(const int k) { return energy(begin + k); },
        sum_blocks);
  auto id = p.id;
  Kokkos::deep_copy(space, Kokkos::subview(by_id, Kokkos::make_pair(id_offset, id_offset + slots)), 0.0);
  Kokkos::parallel_for(
      "kdem::kinetic_energy_by_id", Kokkos::RangePolicy<ExecSpace>(space, begin, end),
      KOKKOS_LAMBDA(const int i) { by_id(id(i)) = energy(i); });
  return deterministic_sum<ExecSpace>(
      space, "kdem::kinetic_energy", slots, KOKKOS_LAMBDA(const int k) { return by_id(id_offset + k); },
      sum_blocks);
}

}  // namespace kernels
}  // namespace kdem
