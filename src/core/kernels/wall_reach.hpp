// The walls each particle may meet before the next list build: the walls' own
// neighbour list, made at every list build (Engine) and read by finish_forces,
// which skips every wall out of reach.
#pragma once

#include <Kokkos_Core.hpp>
#include <cstdint>

#include "core/kernels/contact_law.hpp"
#include "core/kernels/replicas.hpp"
#include "core/kernels/segments.hpp"
#include "kdem/compat.hpp"
#include "kdem/particles.hpp"

namespace kdem {
namespace kernels {

// Per particle, bit w set when wall w of its replica may touch it before the next
// list build: its offset from the wall at the build is within R + skin/2 (the
// rebuild trigger bounds the motion since the build by skin/2; the margin covers
// rounding), or its shear history with that wall is not zero (finish_forces
// then resets it, as it always did). finish_forces skips every other wall: such a
// wall is out of contact with nothing to reset, so skipping it changes no bit.
// The side walls of a hopper are near a few per cent of its spheres.
static_assert(kMaxWalls <= 8, "the wall reach is a byte per particle");

// Rows: the live rows of the set's members.
template <class ExecSpace, class Scene, class MemorySpace>
void mark_wall_reach(const ExecSpace& space, const ParticleViews<MemorySpace>& p, const Scene& scene,
                     const RebuildSet<MemorySpace>& set, double skin,
                     Kokkos::View<std::uint8_t*, MemorySpace> wall_reach) {
  const RebuildSet<MemorySpace> rows = set;
  auto x_at_build = p.x_at_build;
  auto radius = p.radius;
  auto wall_shear = p.wall_shear;
  const double slack = 0.5 * skin * (1.0 + 1e-6) + 1e-9;
  Kokkos::parallel_for(
      "kdem::wall_reach", Kokkos::RangePolicy<ExecSpace>(space, set.lo, set.hi), KOKKOS_LAMBDA(const int i) {
        if (rows.live_member(i) < 0) return;
        const WallSet& ws = scene(i).walls;
        unsigned bits = 0;
        for (int w = 0; w < ws.count; ++w) {
          const WallParams& wall = ws.wall[w];
          bool near = compat::fabs(wall_offset(wall, x_at_build(i, wall.axis))) <= radius(i) + slack;
          const int col = wall.history_column;
          if (col >= 0 && wall_shear.extent(0) > 0)
            near = near || wall_shear(i, col) != 0.0 || wall_shear(i, col + 1) != 0.0 ||
                   wall_shear(i, col + 2) != 0.0;
          if (near) bits |= 1u << w;
        }
        wall_reach(i) = static_cast<std::uint8_t>(bits);
      });
}

}  // namespace kernels
}  // namespace kdem
