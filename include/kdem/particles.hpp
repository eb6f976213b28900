// Particle state as structure-of-arrays Kokkos views, and the neighbour-list storage.
#pragma once

#include <Kokkos_Core.hpp>
#include <string>

#include "kdem/exec_space.hpp"
#include "kdem/types.hpp"

namespace kdem {

template <class MemorySpace>
struct ParticleViews {
  // LayoutLeft: each component is contiguous (x of all particles, then y, then z).
  using vec3_view = Kokkos::View<double* [3], Kokkos::LayoutLeft, MemorySpace>;
  using real_view = Kokkos::View<double*, MemorySpace>;
  using int_view = Kokkos::View<int*, MemorySpace>;
  using flag_view = Kokkos::View<std::uint32_t*, MemorySpace>;
  // Wall history is read particle by particle (all walls at once): LayoutRight.
  using history_view = Kokkos::View<double**, Kokkos::LayoutRight, MemorySpace>;

  vec3_view x, v, omega, force, torque, x_at_build;  // torque: empty when no torque can arise
  real_view radius, mass;
  int_view id, type;
  int_view replica;  // batch member of each particle; empty in a single run
  flag_view flags;
  history_view wall_shear;  // (particle, wall.history_column + component)
  int count = 0;            // particles in use; views hold `capacity()`

  int capacity() const { return static_cast<int>(x.extent(0)); }

  // wall_columns: kWallShearColumns per wall that keeps history; rotation: whether torques exist;
  // batch: several replicas share the views (a single run stores no replica index).
  void allocate(int n, int wall_columns, bool rotation, const std::string& prefix, bool batch = false) {
    auto alloc = [&](const char* name) {
      return Kokkos::view_alloc(Kokkos::WithoutInitializing, prefix + name);
    };
    x = vec3_view(alloc("x"), n);
    v = vec3_view(alloc("v"), n);
    omega = vec3_view(alloc("omega"), n);
    force = vec3_view(alloc("force"), n);
    torque = vec3_view(alloc("torque"), rotation ? n : 0);
    x_at_build = vec3_view(alloc("x_at_build"), n);
    radius = real_view(alloc("radius"), n);
    mass = real_view(alloc("mass"), n);
    id = int_view(alloc("id"), n);
    type = int_view(alloc("type"), n);
    replica = int_view(alloc("replica"), batch ? n : 0);
    flags = flag_view(alloc("flags"), n);
    wall_shear = history_view(alloc("wall_shear"), wall_columns > 0 ? n : 0, wall_columns);
  }
};

// Half neighbour list (j > i in the current particle order) in CSR form, with the
// per-pair shear history and force terms, plus a per-particle "gather" list.
//
// Determinism: each contact is evaluated once (the pair kernel), and every
// particle then sums the terms of its contacts in ascending order of the partner's
// global id. Swapping the roles of i and j negates every term exactly in IEEE
// arithmetic, so a particle's force depends only on the physical state: not on the
// thread count, the list build schedule, the spatial sort, or which other particles
// share the views (ensembles).
template <class MemorySpace>
struct PairList {
  using int_view = Kokkos::View<int*, MemorySpace>;
  // Pair data is read one pair at a time (not streamed across pairs), so each
  // pair's values sit together (LayoutRight): one cache line instead of six.
  using vec3_view = Kokkos::View<double* [3], Kokkos::LayoutRight, MemorySpace>;
  int_view offsets;  // n + 1: row ranges
  int_view owner;    // pair -> i (row owner)
  int_view partner;  // pair -> j
  vec3_view shear;   // pair -> stored tangential displacement (orientation i->j)
  // pair -> (Ri Rj / (Ri + Rj), effective mass): fixed while the list lives, so
  // computed at the build instead of in every step (two divisions per contact).
  Kokkos::View<double* [2], Kokkos::LayoutRight, MemorySpace> reduced;
  // Contact terms per pair, written once per pair in pair order: the force on i
  // (j gets its exact negation), and n x F_t (each side's torque is -R times
  // this; not allocated for frictionless pairs). Zero while touch(k) is 0.
  vec3_view force_terms, torque_terms;
  // pair -> 1 while in contact; a pair with touch 0 has zero shear and zero terms
  // (after a history restore, a pair marked 1 gets its terms from the next pair
  // pass, which always precedes the gather).
  Kokkos::View<std::uint8_t*, MemorySpace> touch;
  // Per particle: its pairs (as i or j) sorted by partner id; built with the list.
  // Sort key: (partner id << 32) | (2 * pair + side), side 1 when the particle is
  // j; gather_code keeps the low half (2 * pair + side) for the force pass.
  int_view gather_offsets;  // n + 1
  Kokkos::View<std::uint64_t*, MemorySpace> gather;
  int_view gather_code;
  int_view gather_cursor;  // scratch for filling
  int pairs = 0;

  int pair_capacity() const { return static_cast<int>(partner.extent(0)); }
};

}  // namespace kdem
