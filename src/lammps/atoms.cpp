#include <algorithm>
#include <cmath>
#include <cstring>
#include <string>
#include <unordered_map>

#include "kdem/errors.hpp"
#include "kdem/lammps_atoms.hpp"

namespace kdem::lammps {

namespace {
constexpr std::int32_t kMultiplier = 16807, kModulus = 2147483647;
constexpr std::int32_t kQuotient = kModulus / kMultiplier, kRemainder = kModulus % kMultiplier;
}  // namespace

ParkMiller::ParkMiller(std::int64_t seed) {
  if (seed <= 0 || seed >= kModulus)
    throw InputError("random seed " + std::to_string(seed) + ": LAMMPS' generator takes a seed from 1 to " +
                     std::to_string(kModulus - 1));
  seed_ = static_cast<std::int32_t>(seed);
}

double ParkMiller::uniform() {
  // Schrage: multiplier * seed mod modulus without overflowing 32 bits.
  const std::int32_t k = seed_ / kQuotient;
  seed_ = kMultiplier * (seed_ - k * kQuotient) - kRemainder * k;
  if (seed_ < 0) seed_ += kModulus;
  return seed_ * (1.0 / kModulus);
}

double ParkMiller::gaussian() {
  if (saved_) {
    saved_ = false;
    return second_;
  }
  double v1 = 0.0, v2 = 0.0, rsq = 0.0;
  do {
    v1 = 2.0 * uniform() - 1.0;
    v2 = 2.0 * uniform() - 1.0;
    rsq = v1 * v1 + v2 * v2;
  } while (rsq >= 1.0 || rsq == 0.0);
  const double fac = std::sqrt(-2.0 * std::log(rsq) / rsq);
  second_ = v1 * fac;
  saved_ = true;
  return v2 * fac;
}

void ParkMiller::reset(std::int32_t base, const Point& x) {
  unsigned char bytes[sizeof base + sizeof x];
  std::memcpy(bytes, &base, sizeof base);
  std::memcpy(bytes + sizeof base, x.data(), sizeof x);
  std::uint32_t hash = 0;
  for (const unsigned char b : bytes) {
    // LAMMPS adds each byte as a (signed, on x86) char.
    hash += static_cast<std::uint32_t>(static_cast<std::int32_t>(static_cast<signed char>(b)));
    hash += hash << 10;
    hash ^= hash >> 6;
  }
  hash += hash << 3;
  hash ^= hash >> 11;
  hash += hash << 15;
  seed_ = static_cast<std::int32_t>(hash & 0x7ffffffu);  // 27 bits, as LAMMPS keeps them
  if (seed_ == 0) seed_ = 1;
  for (int warm = 0; warm < 5; ++warm) uniform();
  saved_ = false;
}

bool block_match(const Block& block, const Point& x) {
  bool in = true;
  for (int d = 0; d < 3; ++d) in = in && x[d] >= block.lo[d] && x[d] <= block.hi[d];
  return in == block.side_in;
}

std::vector<Point> create_atoms_random(const RandomAtoms& spec) {
  ParkMiller random(spec.seed);
  for (int warm = 0; warm < 30; ++warm) random.uniform();
  Point lo = spec.box.lo, hi = spec.box.hi;
  if (spec.region && spec.region->side_in)
    for (int d = 0; d < 3; ++d) {
      lo[d] = std::max(lo[d], spec.region->lo[d]);
      hi[d] = std::min(hi[d], spec.region->hi[d]);
    }
  for (int d = 0; d < 3; ++d)
    if (lo[d] > hi[d]) throw InputError("create_atoms random: the region does not overlap the box");
  const double zmid = spec.box.lo[2] + 0.5 * (spec.box.hi[2] - spec.box.lo[2]);
  std::vector<Point> atoms;
  atoms.reserve(static_cast<std::size_t>(std::max<std::int64_t>(spec.count, 0)));
  for (std::int64_t i = 0; i < spec.count; ++i) {
    for (int trial = 0; trial < spec.max_tries; ++trial) {
      Point x;
      for (int d = 0; d < 3; ++d) x[d] = lo[d] + random.uniform() * (hi[d] - lo[d]);
      if (spec.dimension == 2) x[2] = zmid;
      if (spec.region && !block_match(*spec.region, x)) continue;
      if (spec.accept && !spec.accept(x)) continue;
      atoms.push_back(x);
      break;
    }
  }
  return atoms;
}

std::vector<char> overlap_deletions(const std::vector<Point>& x, double cutoff) {
  const std::size_t n = x.size();
  std::vector<char> deleted(n, 0);
  if (n == 0 || !(cutoff > 0.0)) return deleted;
  // Cells of side cutoff: every pair closer than the cutoff is in neighbouring cells.
  Point lo = x[0];
  for (const Point& p : x)
    for (int d = 0; d < 3; ++d) lo[d] = std::min(lo[d], p[d]);
  const auto cell_of = [&](const Point& p, int d) {
    return static_cast<std::int64_t>((p[d] - lo[d]) / cutoff);
  };
  const auto key = [](std::int64_t a, std::int64_t b, std::int64_t c) {
    return (a * 1000003 + b) * 1000003 + c;
  };
  std::unordered_map<std::int64_t, std::vector<std::size_t>> cells;
  for (std::size_t i = 0; i < n; ++i)
    cells[key(cell_of(x[i], 0), cell_of(x[i], 1), cell_of(x[i], 2))].push_back(i);
  const double cutsq = cutoff * cutoff;
  for (std::size_t i = 0; i < n; ++i) {
    const std::int64_t c[3] = {cell_of(x[i], 0), cell_of(x[i], 1), cell_of(x[i], 2)};
    bool overlaps_a_kept_atom = false;
    for (int a = -1; a <= 1 && !overlaps_a_kept_atom; ++a)
      for (int b = -1; b <= 1 && !overlaps_a_kept_atom; ++b)
        for (int e = -1; e <= 1 && !overlaps_a_kept_atom; ++e) {
          const auto it = cells.find(key(c[0] + a, c[1] + b, c[2] + e));
          if (it == cells.end()) continue;
          for (const std::size_t j : it->second) {
            if (j == i || deleted[j]) continue;
            double rsq = 0.0;
            for (int d = 0; d < 3; ++d) rsq += (x[i][d] - x[j][d]) * (x[i][d] - x[j][d]);
            if (rsq < cutsq) {
              overlaps_a_kept_atom = true;
              break;
            }
          }
        }
    deleted[i] = overlaps_a_kept_atom;
  }
  return deleted;
}

std::vector<char> region_deletions(const std::vector<Point>& x, const Block& region) {
  std::vector<char> deleted(x.size());
  for (std::size_t i = 0; i < x.size(); ++i) deleted[i] = block_match(region, x[i]);
  return deleted;
}

std::vector<std::size_t> kept_in_lammps_order(std::vector<char> deleted) {
  std::vector<std::size_t> slot(deleted.size());
  for (std::size_t i = 0; i < slot.size(); ++i) slot[i] = i;
  std::size_t n = slot.size(), i = 0;
  while (i < n) {
    if (deleted[i]) {
      slot[i] = slot[n - 1];
      deleted[i] = deleted[n - 1];
      --n;
    } else {
      ++i;
    }
  }
  slot.resize(n);
  return slot;
}

}  // namespace kdem::lammps
