// LAMMPS' own ways of placing and deleting atoms, reproduced so that `kdem
// lammps` (issue 27) starts from the atoms LAMMPS would have: its Park-Miller
// generator, `create_atoms ... random` and `delete_atoms overlap`, on one rank.
// Host code without Kokkos; checked against Debian's lmp (tests/test_lammps_atoms.cpp).
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <vector>

namespace kdem::lammps {

using Point = std::array<double, 3>;

// LAMMPS' RanPark: Park and Miller's minimal standard generator (multiplier
// 16807, modulus 2^31 - 1) by Schrage's method, the seed its whole state.
class ParkMiller {
 public:
  explicit ParkMiller(std::int64_t seed);  // InputError unless 0 < seed < 2^31 - 1
  double uniform();                        // in (0, 1)
  // LAMMPS' RanPark::gaussian: the polar method, a pair of draws per two values
  // (the second kept for the next call).
  double gaussian();
  // LAMMPS' RanPark::reset(seed, coord), which velocity loop geom calls per atom:
  // the seed from a Jenkins one-at-a-time hash of the bytes of `base` and of the
  // three coordinates (as chars, signed as on x86), then 5 warm-up draws.
  void reset(std::int32_t base, const Point& x);

 private:
  std::int32_t seed_;
  bool saved_ = false;
  double second_ = 0.0;
};

// `region ID block xlo xhi ylo yhi zlo zhi [side in|out]`, in box units. A point
// on a face is inside, as LAMMPS' RegBlock::inside has it.
struct Block {
  Point lo{}, hi{};
  bool side_in = true;
};
bool block_match(const Block& block, const Point& x);

// `create_atoms TYPE random N SEED REGION` on one rank: the generator warmed up
// by 30 draws, then per atom trial points x, y, z uniform over the box (the
// region's bounding box where it is an interior block), at most max_tries per
// atom, a trial outside the region drawn again; an atom whose tries all fail is
// skipped. dimension 2 puts z at the box's middle. The points in creation order.
struct RandomAtoms {
  std::int64_t count = 0;
  std::int64_t seed = 0;
  Block box;
  const Block* region = nullptr;  // NULL: the whole box
  int dimension = 3;
  int max_tries = 1000;
  std::function<bool(const Point&)> accept;  // create_atoms ... var: a trial kept only if true (unset: all)
};
std::vector<Point> create_atoms_random(const RandomAtoms& spec);

// `delete_atoms overlap CUTOFF all all` on one rank: atoms taken in their order,
// atom i deleted when some other atom closer than the cutoff (r^2 < cutoff^2)
// is not deleted itself (already kept, or still to come). The flags, in order.
std::vector<char> overlap_deletions(const std::vector<Point>& x, double cutoff);

// `delete_atoms region ID`: the atoms the region matches. The flags, in order.
std::vector<char> region_deletions(const std::vector<Point>& x, const Block& region);

// The atoms that stay after a delete_atoms, in the order LAMMPS keeps them: it
// fills each deleted slot with the last atom, so the order changes, and
// `compress yes` (the default) then numbers the atoms 1, 2, ... in that order.
// The original indices, atom ID k + 1 at position k.
std::vector<std::size_t> kept_in_lammps_order(std::vector<char> deleted);

}  // namespace kdem::lammps
