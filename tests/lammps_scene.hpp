// Small LAMMPS-comparable scenes shared by the parity and history tests: atoms,
// data files, kdem scene text and the equivalent LAMMPS input.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "test_util.hpp"

namespace kdem_test {
namespace lammps_scene {

constexpr double kPi = 3.14159265358979323846;

inline std::string num(double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}

struct Atom {
  int id = 0;
  int type = 1;  // 1 mobile, 2 frozen
  double diameter = 1.0;
  double density = 1.0;
  std::array<double, 3> x{0, 0, 0}, v{0, 0, 0}, w{0, 0, 0};
  double mass() const { return density * kPi * diameter * diameter * diameter / 6.0; }
};

struct Wall {
  char plane = 'x';
  std::optional<double> lo, hi;
  double mu = 0.5;
  // Per-wall overrides of the [contact] values (unset: inherit).
  std::optional<double> kn, kt, gamma_n, gamma_t;
  std::optional<std::string> law;  // unset: the pair's law
  Wall(char plane_, std::optional<double> lo_, std::optional<double> hi_, double mu_)
      : plane(plane_), lo(lo_), hi(hi_), mu(mu_) {}
};

struct Spec {
  std::vector<Atom> atoms;
  std::array<double, 3> box_lo{-10, -10, -10}, box_hi{10, 10, 10};
  double dt = 1e-4;
  long steps = 1000;
  long dump_every = 100;
  std::string law = "hertz/history";  // LAMMPS' gran/LAW: hertz/history, hooke/history, hooke
  double kn = 2.0e5;
  std::optional<double> kt;  // unset: LAMMPS NULL / kdem default (2/7 kn)
  double gamma_n = 50.0;
  double gamma_t = 0.0;
  double mu = 0.5;
  std::array<double, 3> g{0, 0, 0};
  std::vector<Wall> walls;
  bool frozen_base = false;  // type 2 is frozen
  std::optional<double> outlet_below_y;
  bool lost = false;  // atoms leaving the box are deleted (LAMMPS: thermo_modify lost ignore)
  double skin = 0.2;
  long rebuild_every = 0;
};

inline std::string data_file(const Spec& s) {
  std::ostringstream os;
  int ntypes = 1;
  for (const Atom& a : s.atoms) ntypes = std::max(ntypes, a.type);
  os << "kdem parity scene\n\n" << s.atoms.size() << " atoms\n" << ntypes << " atom types\n\n";
  const char* names[3] = {"xlo xhi", "ylo yhi", "zlo zhi"};
  for (int d = 0; d < 3; ++d) os << num(s.box_lo[d]) << " " << num(s.box_hi[d]) << " " << names[d] << "\n";
  os << "\nAtoms # sphere\n\n";
  for (const Atom& a : s.atoms)
    os << a.id << " " << a.type << " " << num(a.diameter) << " " << num(a.density) << " " << num(a.x[0])
       << " " << num(a.x[1]) << " " << num(a.x[2]) << "\n";
  os << "\nVelocities\n\n";
  for (const Atom& a : s.atoms)
    os << a.id << " " << num(a.v[0]) << " " << num(a.v[1]) << " " << num(a.v[2]) << " " << num(a.w[0]) << " "
       << num(a.w[1]) << " " << num(a.w[2]) << "\n";
  return os.str();
}

inline std::string kdem_scene(const Spec& s) {
  std::ostringstream os;
  os << "[run]\ndt = " << num(s.dt) << "\nsteps = " << s.steps << "\nseed = 1\n\n";
  os << "[particles]\ndata = \"scene.data\"\n";
  if (s.frozen_base) os << "frozen_types = [2]\n";
  os << "\n[contact]\nlaw = \"" << s.law << "\"\nkn = " << num(s.kn) << "\n";
  if (s.kt) os << "kt = " << num(*s.kt) << "\n";
  os << "gamma_n = " << num(s.gamma_n) << "\ngamma_t = " << num(s.gamma_t) << "\nmu = " << num(s.mu)
     << "\n\n";
  os << "[gravity]\ng = [" << num(s.g[0]) << ", " << num(s.g[1]) << ", " << num(s.g[2]) << "]\n\n";
  for (const Wall& w : s.walls) {
    os << "[[walls]]\nplane = \"" << w.plane << "\"\n";
    if (w.law) os << "law = \"" << *w.law << "\"\n";
    if (w.lo) os << "lo = " << num(*w.lo) << "\n";
    if (w.hi) os << "hi = " << num(*w.hi) << "\n";
    os << "mu = " << num(w.mu) << "\n";
    if (w.kn) os << "kn = " << num(*w.kn) << "\n";
    if (w.kt) os << "kt = " << num(*w.kt) << "\n";
    if (w.gamma_n) os << "gamma_n = " << num(*w.gamma_n) << "\n";
    if (w.gamma_t) os << "gamma_t = " << num(*w.gamma_t) << "\n";
    os << "\n";
  }
  if (s.outlet_below_y || s.lost) {
    os << "[outlet]\n";
    if (s.outlet_below_y) os << "below_y = " << num(*s.outlet_below_y) << "\n";
    if (s.lost) os << "lost = true\n";
    os << "\n";
  }
  os << "[neighbor]\nskin = " << num(s.skin) << "\nrebuild_every = " << s.rebuild_every << "\n\n";
  os << "[output]\ndir = \"out\"\ndump = \"traj.dump\"\ndump_every = " << s.dump_every << "\n";
  return os.str();
}

// The gran/hertz/history coefficients "kn kt gamma_n gamma_t mu dampflag" as LAMMPS
// reads them (kt NULL: LAMMPS' own 2/7 kn default).
inline std::string lammps_coeffs(double kn, const std::optional<double>& kt, double gamma_n, double gamma_t,
                                 double mu) {
  return num(kn) + " " + (kt ? num(*kt) : std::string("NULL")) + " " + num(gamma_n) + " " + num(gamma_t) +
         " " + num(mu) + " " + (gamma_t > 0 ? "1" : "0");
}

inline std::string lammps_input(const Spec& s) {
  std::ostringstream os;
  os << "units lj\natom_style sphere\nboundary f f f\nnewton off\ncomm_modify vel yes\n"
     << "read_data scene.data\n"
     << "group mobile type 1\n";
  if (s.frozen_base) os << "group base type 2\n";
  os << "neighbor " << num(s.skin) << " bin\n"
     << "neigh_modify delay 0 every 1 check yes" << (s.frozen_base ? " exclude group base base" : "") << "\n"
     << "pair_style gran/" << s.law << " " << lammps_coeffs(s.kn, s.kt, s.gamma_n, s.gamma_t, s.mu) << "\n"
     << "pair_coeff * *\n"
     << "timestep " << num(s.dt) << "\n";
  if (s.frozen_base) os << "fix freeze base freeze\n";
  os << "fix integ mobile nve/sphere\n";
  const double gmag = std::sqrt(s.g[0] * s.g[0] + s.g[1] * s.g[1] + s.g[2] * s.g[2]);
  if (gmag > 0)
    os << "fix grav mobile gravity " << num(gmag) << " vector " << num(s.g[0]) << " " << num(s.g[1]) << " "
       << num(s.g[2]) << "\n";
  int k = 0;
  for (const Wall& w : s.walls) {
    const double kn = w.kn.value_or(s.kn);
    // kdem's wall kt: the wall's own, else [contact].kt when given, else 2/7 of the
    // wall's kn (LAMMPS NULL).
    std::optional<double> kt = w.kt ? w.kt : s.kt;
    os << "fix wall" << k++ << " mobile wall/gran " << w.law.value_or(s.law) << " "
       << lammps_coeffs(kn, kt, w.gamma_n.value_or(s.gamma_n), w.gamma_t.value_or(s.gamma_t), w.mu) << " "
       << w.plane << "plane " << (w.lo ? num(*w.lo) : "NULL") << " " << (w.hi ? num(*w.hi) : "NULL") << "\n";
  }
  if (s.outlet_below_y) {
    os << "region outlet block INF INF INF " << num(*s.outlet_below_y) << " INF INF units box\n"
       << "fix evap mobile evaporate 1 100000 outlet 1234\n";
  }
  if (s.outlet_below_y || s.lost) os << "thermo_modify lost ignore\n";
  os << "thermo " << s.steps << "\n"
     << "dump d all custom " << s.dump_every << " lmp.dump id type x y z vx vy vz omegax omegay omegaz\n"
     << "dump_modify d sort id format float %.17g\n"
     << "run " << s.steps << "\n";
  return os.str();
}

}  // namespace lammps_scene
}  // namespace kdem_test
