// Plain parameter types shared by host orchestration and device kernels. No
// Kokkos here: host-only code (scene parsing, fits, outputs) includes this too.
#pragma once

#include <cstdint>

namespace kdem {

inline constexpr double kPi = 3.14159265358979323846;

// Per-particle flag bits.
// kGone: a dead row of a replica's block (its particle left; kernels/segments.hpp),
// always with kFrozen, so every per-particle kernel passes over it.
enum ParticleFlag : std::uint32_t { kFrozen = 1u, kGone = 2u };

// Hertz-history contact law parameters (LAMMPS gran/hertz/history semantics).
// The arithmetic of each contact's geometry and force (run.precision):
// double everywhere, or "mixed": float contact geometry and forces, double
// positions, velocities, force sums and shear history (docs/performance.md).
enum class Precision { Double, Mixed };
inline const char* precision_name(Precision p) { return p == Precision::Mixed ? "mixed" : "double"; }

struct ContactParams {
  double kn = 2.0e5;
  double kt = 2.0e5 * 2.0 / 7.0;
  double gamma_n = 50.0;
  double gamma_t = 0.0;
  double mu = 0.86;
};

// A pair of parallel planes normal to `axis` (0=x, 1=y, 2=z), as one LAMMPS
// `fix wall/gran hertz/history ... xplane lo hi`: only the nearer plane acts, and
// the two share one shear-history vector per particle.
struct WallParams {
  int axis = 0;
  bool has_lo = false;
  bool has_hi = false;
  double lo = 0.0;
  double hi = 0.0;
  ContactParams contact;
  // Optional friction band (the laboratory's hybrid linings): particles whose
  // centre is below band_below_y meet the wall with mu = band_mu.
  bool has_band = false;
  double band_below_y = 0.0;
  double band_mu = 0.0;
  // First of this wall's kWallShearColumns columns in the per-particle wall
  // history; -1 for a frictionless wall, which keeps no history (set by the engine).
  int history_column = -1;
};

// A wall contact's shear history is a 3-vector: the columns each frictional wall
// takes in the per-particle wall history.
constexpr int kWallShearColumns = 3;

// Whether a wall can exert a tangential force (so needs history and spin).
inline bool wall_is_frictional(const WallParams& w) {
  return w.contact.mu > 0.0 || (w.has_band && w.band_mu > 0.0);
}

// Most walls a scene may have; wall parameters live in a fixed-size array so
// kernels capture them by value (no device allocation, no host pointer).
constexpr int kMaxWalls = 8;

struct WallSet {
  int count = 0;
  WallParams wall[kMaxWalls];
};

}  // namespace kdem
