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

// The arithmetic of each contact's geometry and force (run.precision):
// double everywhere, or "mixed": float contact geometry and forces, double
// positions, velocities, force sums and shear history (docs/performance.md).
enum class Precision { Double, Mixed };
inline const char* precision_name(Precision p) { return p == Precision::Mixed ? "mixed" : "double"; }

// The contact laws of LAMMPS' classic granular styles (pair gran/... and fix
// wall/gran ...), with their semantics:
//   HertzHistory: gran/hertz/history, normal and tangential forces scaled by
//     sqrt(overlap Reff), tangential from the stored shear;
//   HookeHistory: gran/hooke/history, the same without the sqrt scaling;
//   Hooke: gran/hooke, no shear history: the tangential force is velocity
//     damping meff gamma_t |vt| capped at mu |Fn|.
enum class ContactLaw : int { HertzHistory = 0, HookeHistory = 1, Hooke = 2 };
// LAMMPS' style name of each law (the scene's contact.law values).
inline const char* contact_law_name(ContactLaw l) {
  return l == ContactLaw::Hooke ? "hooke" : l == ContactLaw::HookeHistory ? "hooke/history" : "hertz/history";
}

// "Hertz" or "Hooke": the normal law, for messages about contact times.
inline const char* normal_law_name(ContactLaw l) { return l == ContactLaw::HertzHistory ? "Hertz" : "Hooke"; }

// Contact law parameters (LAMMPS' kn kt gamma_n gamma_t xmu, dampflag folded
// into gamma_t).
struct ContactParams {
  ContactLaw law = ContactLaw::HertzHistory;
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

// Whether a contact law can exert a tangential force with friction mu: gran/hooke's
// is gamma_t's damping alone, so without gamma_t it is frictionless.
inline bool law_is_frictional(const ContactParams& c, double mu) {
  return mu > 0.0 && (c.law != ContactLaw::Hooke || c.gamma_t > 0.0);
}

// Whether a wall can exert a tangential force (so needs history columns and spin).
inline bool wall_is_frictional(const WallParams& w) {
  return law_is_frictional(w.contact, w.contact.mu) ||
         (w.has_band && law_is_frictional(w.contact, w.band_mu));
}

// Most walls a scene may have; wall parameters live in a fixed-size array so
// kernels capture them by value (no device allocation, no host pointer).
constexpr int kMaxWalls = 8;

struct WallSet {
  int count = 0;
  WallParams wall[kMaxWalls];
};

}  // namespace kdem
