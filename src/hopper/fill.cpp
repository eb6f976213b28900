// The hopper's particles: the frozen base with its centred opening and the
// random fill with sequential overlap deletion, reproducible from the seed.
#include <algorithm>
#include <cmath>
#include <random>

#include "hopper/detail.hpp"

namespace kdem {

namespace hopper_detail {

// The z of each row of base spheres: one row at depth / 2 while a second would
// not fit base_spacing apart (the quasi-2D slot: a sphere cannot pass between
// that row and a wall), else rows from r to depth - r at most base_spacing
// apart, so that a deep hopper's base is a plate with no gap at its walls.
std::vector<double> base_rows(const HopperConfig& h) {
  const double r = 0.5 * h.diameter, span = h.depth - h.diameter;
  if (span <= h.base_spacing) return {0.5 * h.depth};
  const int gaps = static_cast<int>(std::ceil(span / h.base_spacing - 1e-9));
  std::vector<double> zs;
  for (int k = 0; k <= gaps; ++k) zs.push_back(k == gaps ? h.depth - r : r + span * k / gaps);
  return zs;
}

// Frozen base spheres (type 2) at y = 0, in the rows of base_rows, spaced
// base_spacing outwards from the opening; the spheres flanking the opening are
// centred at xc +- (a/2 + r), so the clear gap between them is exactly a.
int add_base(HostParticles& p, const HopperConfig& h, std::int64_t next_id) {
  const double r = 0.5 * h.diameter, xc = 0.5 * h.width;
  std::vector<double> xs;
  for (double off = 0.5 * h.opening + r; xc + off <= h.width + 1e-12; off += h.base_spacing) {
    xs.push_back(xc - off);
    xs.push_back(xc + off);
  }
  std::sort(xs.begin(), xs.end());
  const std::vector<double> zs = base_rows(h);
  for (double z : zs)
    for (double x : xs) p.push(next_id++, kBaseType, h.diameter, h.density, {x, 0.0, z});
  return static_cast<int>(xs.size() * zs.size());
}

// The box (for dumps and LAMMPS data files) encloses every sphere with a margin:
// LAMMPS rejects atoms on its upper bounds.
void set_hopper_box(HostParticles& p, const HopperConfig& h) {
  const double d = h.diameter;
  p.box_lo = {-d, -h.outlet_drop - 2 * d, -d};
  p.box_hi = {h.width + d, h.height + d, h.depth + d};
}

}  // namespace hopper_detail

using namespace hopper_detail;

namespace {

// Uniform double in [0, 1) from the raw 64-bit output of mt19937_64, whose
// sequence the C++ standard fixes, so fills are the same on every platform.
double uniform01(std::mt19937_64& rng) { return static_cast<double>(rng() >> 11) * 0x1.0p-53; }

// `fill` uniform random centres in the box above the temporary floor; a sphere is
// kept only if it overlaps no sphere kept before it (sequential deletion in
// insertion order).
void add_fill(HostParticles& p, const HopperConfig& h, std::uint64_t seed, std::int64_t next_id) {
  const double d = h.diameter, r = 0.5 * d;
  std::mt19937_64 rng(seed);
  const double x_lo = r, x_hi = h.width - r;
  const double y_lo = r + r, y_hi = h.height - r;  // resting on the floor at y = r
  const double z_lo = r, z_hi = h.depth - r;
  const int ncx = std::max(1, static_cast<int>(h.width / d)),
            ncy = std::max(1, static_cast<int>(h.height / d));
  std::vector<std::vector<int>> cells(static_cast<std::size_t>(ncx) * ncy);
  std::vector<std::array<double, 3>> kept;
  auto cell_of = [&](double x, double y, int& cx, int& cy) {
    cx = std::min(ncx - 1, std::max(0, static_cast<int>(x / d)));
    cy = std::min(ncy - 1, std::max(0, static_cast<int>(y / d)));
  };
  auto overlaps_kept = [&](const std::array<double, 3>& c, int cx, int cy) {
    for (int dy = -1; dy <= 1; ++dy)
      for (int dx = -1; dx <= 1; ++dx) {
        const int x = cx + dx, y = cy + dy;
        if (x < 0 || y < 0 || x >= ncx || y >= ncy) continue;
        for (int j : cells[static_cast<std::size_t>(y) * ncx + x]) {
          const auto& q = kept[j];
          const double dd =
              (c[0] - q[0]) * (c[0] - q[0]) + (c[1] - q[1]) * (c[1] - q[1]) + (c[2] - q[2]) * (c[2] - q[2]);
          if (dd < d * d) return true;
        }
      }
    return false;
  };
  for (std::int64_t k = 0; k < h.fill; ++k) {
    const std::array<double, 3> c = {x_lo + (x_hi - x_lo) * uniform01(rng),
                                     y_lo + (y_hi - y_lo) * uniform01(rng),
                                     z_lo + (z_hi - z_lo) * uniform01(rng)};
    int cx, cy;
    cell_of(c[0], c[1], cx, cy);
    if (overlaps_kept(c, cx, cy)) continue;
    cells[static_cast<std::size_t>(cy) * ncx + cx].push_back(static_cast<int>(kept.size()));
    kept.push_back(c);
  }
  for (const auto& c : kept) p.push(next_id++, kMobileType, d, h.density, c);
}

}  // namespace

HopperBuild build_hopper(const HopperConfig& h, std::uint64_t seed) {
  HopperBuild b;
  set_hopper_box(b.particles, h);
  b.base_count = add_base(b.particles, h, 1);
  add_fill(b.particles, h, seed, b.base_count + 1);
  b.inserted = static_cast<int>(h.fill);
  return b;
}

int hopper_base_count(const HopperConfig& h) {
  HostParticles p;
  return add_base(p, h, 1);
}

HopperBuild build_pile(const HopperConfig& h, std::uint64_t seed) {
  HopperBuild b;
  set_hopper_box(b.particles, h);
  add_fill(b.particles, h, seed, 1);
  b.inserted = static_cast<int>(h.fill);
  return b;
}

}  // namespace kdem
