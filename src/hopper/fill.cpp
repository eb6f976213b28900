// The hopper's particles: the frozen base with its centred opening and the
// random fill with sequential overlap deletion, reproducible from the seed.
#include <algorithm>
#include <cmath>
#include <random>

#include "hopper/detail.hpp"

namespace kdem {

namespace hopper_detail {

namespace {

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

// The slot's base: frozen spheres (type 2) at y = 0, in the rows of base_rows,
// spaced base_spacing outwards from the opening; the spheres flanking the
// opening are centred at xc +- (a/2 + r), so the clear gap between them is
// exactly a.
int add_slot_base(HostParticles& p, const HopperConfig& h, std::int64_t next_id) {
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

// Offsets k * s from a centre c that stay within [lo, hi], in increasing order.
std::vector<double> lattice_line(double c, double s, double lo, double hi) {
  std::vector<double> out;
  for (int k = -static_cast<int>(std::floor((c - lo) / s + 1e-9)); c + k * s <= hi + 1e-12; ++k)
    out.push_back(c + k * s);
  return out;
}

// The circular orifice's base: a ring of spheres centred at radius D/2 + r about
// the axis (so the clear diameter is exactly D), at most base_spacing apart
// along the ring, then a square lattice of spacing base_spacing anchored on the
// axis over x in [0, width], z in [r, depth - r], keeping the centres at least
// D/2 + r from the axis (no sphere of the base reaches into the orifice).
int add_circle_base(HostParticles& p, const HopperConfig& h, std::int64_t next_id) {
  const double r = 0.5 * h.diameter, xc = 0.5 * h.width, zc = 0.5 * h.depth;
  const double ring = 0.5 * h.opening + r;
  const int around = std::max(8, static_cast<int>(std::ceil(2 * kPi * ring / h.base_spacing - 1e-9)));
  int count = 0;
  for (int k = 0; k < around; ++k) {
    const double phi = 2 * kPi * k / around;
    p.push(next_id++, kBaseType, h.diameter, h.density,
           {xc + ring * std::cos(phi), 0.0, zc + ring * std::sin(phi)});
    ++count;
  }
  const std::vector<double> xs = lattice_line(xc, h.base_spacing, 0.0, h.width);
  const std::vector<double> zs = lattice_line(zc, h.base_spacing, r, h.depth - r);
  for (double z : zs)
    for (double x : xs) {
      if ((x - xc) * (x - xc) + (z - zc) * (z - zc) < ring * ring * (1 - 1e-12)) continue;
      p.push(next_id++, kBaseType, h.diameter, h.density, {x, 0.0, z});
      ++count;
    }
  return count;
}

}  // namespace

// The frozen base with its centred outlet (hopper.orifice).
int add_base(HostParticles& p, const HopperConfig& h, std::int64_t next_id) {
  return h.orifice == Orifice::Circle ? add_circle_base(p, h, next_id) : add_slot_base(p, h, next_id);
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
  // Cells of side d (the last of each axis takes the remainder): a kept sphere
  // that overlaps a new centre lies in its cell or a neighbour. z cells only
  // matter for deep scenes; the result does not depend on the cells.
  const int ncx = std::max(1, static_cast<int>(h.width / d)),
            ncy = std::max(1, static_cast<int>(h.height / d)),
            ncz = std::max(1, static_cast<int>(h.depth / d));
  std::vector<std::vector<int>> cells(static_cast<std::size_t>(ncx) * ncy * ncz);
  std::vector<std::array<double, 3>> kept;
  auto axis_cell = [&](double u, int n) { return std::min(n - 1, std::max(0, static_cast<int>(u / d))); };
  auto cell_index = [&](int cx, int cy, int cz) {
    return (static_cast<std::size_t>(cz) * ncy + cy) * ncx + cx;
  };
  auto overlaps_kept = [&](const std::array<double, 3>& c, int cx, int cy, int cz) {
    for (int dz = -1; dz <= 1; ++dz)
      for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx) {
          const int x = cx + dx, y = cy + dy, z = cz + dz;
          if (x < 0 || y < 0 || z < 0 || x >= ncx || y >= ncy || z >= ncz) continue;
          for (int j : cells[cell_index(x, y, z)]) {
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
    const int cx = axis_cell(c[0], ncx), cy = axis_cell(c[1], ncy), cz = axis_cell(c[2], ncz);
    if (overlaps_kept(c, cx, cy, cz)) continue;
    cells[cell_index(cx, cy, cz)].push_back(static_cast<int>(kept.size()));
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
