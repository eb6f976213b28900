// LAMMPS parity: small scenes written three ways (a LAMMPS data file, a kdem
// scene and the equivalent LAMMPS input), run through both codes, and compared
// frame by frame. kdem follows LAMMPS' gran/hertz/history, fix wall/gran
// hertz/history, fix nve/sphere, fix freeze and fix evaporate step for step, so the
// trajectories must agree to round-off (relative 1e-8 with a scale of 1, so values
// near zero compare absolutely).
//
// Each scene also asserts a few physical facts about kdem's own result (momentum
// conservation, dissipation, rolling, removal through the outlet...), so a scene
// that stopped exercising what it is named after would fail instead of passing
// trivially.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <optional>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "lammps_scene.hpp"
#include "test_util.hpp"

namespace {

using namespace kdem_test;
using namespace kdem_test::lammps_scene;

constexpr double kParityTolerance = 1e-8;
struct Runs {
  std::vector<Frame> kdem, lammps;
  fs::path dir;
};

// Writes the scene into dir/kdem and dir/lammps and runs both codes.
void run_both(const Spec& s, Runs& out) {
  out.dir = scratch_dir();
  const fs::path kd = out.dir / "kdem", ld = out.dir / "lammps";
  fs::create_directories(kd);
  fs::create_directories(ld);
  write_text(kd / "scene.data", data_file(s));
  write_text(kd / "scene.toml", kdem_scene(s));
  write_text(ld / "scene.data", data_file(s));
  write_text(ld / "in.scene", lammps_input(s));
  // One thread: the parity does not depend on it (test_determinism checks that 1
  // and 2 threads give identical bytes), and a busy 2-core machine runs it faster.
  const CommandResult k = run_kdem(kd, "run scene.toml", 1);
  ASSERT_EQ(k.exit_code, 0) << "kdem failed in " << kd << ":\n" << k.output;
  const CommandResult l = run_lammps(ld, "in.scene");
  ASSERT_EQ(l.exit_code, 0) << "LAMMPS failed in " << ld << ":\n" << l.output;
  out.kdem = read_dump(kd / "out" / "traj.dump");
  out.lammps = read_dump(ld / "lmp.dump");
  // The one LAMMPS input run by kdem (`kdem lammps`, docs/lammps.md): the same
  // scene, so the same bytes as kdem's own scene file gives.
  const CommandResult kl = run_kdem(ld, "lammps in.scene --out kdem-out", 1);
  ASSERT_EQ(kl.exit_code, 0) << "kdem lammps failed in " << ld << ":\n" << kl.output;
  EXPECT_EQ(read_text(ld / "kdem-out" / "lmp.dump"), read_text(kd / "out" / "traj.dump"))
      << "kdem lammps in.scene and kdem run scene.toml differ in " << out.dir;
}

// Every frame: same step, same atoms (ids and types), values within tolerance.
void expect_parity(const Spec& s, const Runs& r, double tol = kParityTolerance) {
  const std::size_t expected_frames = static_cast<std::size_t>(s.steps / s.dump_every) + 1;
  ASSERT_EQ(r.lammps.size(), expected_frames) << "LAMMPS dump in " << r.dir << " is incomplete";
  ASSERT_EQ(r.kdem.size(), expected_frames) << "kdem dump in " << r.dir << " is incomplete";
  double worst = 0.0;
  for (std::size_t f = 0; f < expected_frames; ++f) {
    const Frame& a = r.kdem[f];
    const Frame& b = r.lammps[f];
    ASSERT_EQ(a.step, b.step) << "frame " << f;
    ASSERT_EQ(a.atoms.size(), b.atoms.size())
        << "step " << a.step << ": kdem has " << a.atoms.size() << " atoms, LAMMPS " << b.atoms.size();
    for (const auto& [id, type] : b.type) {
      auto it = a.type.find(id);
      ASSERT_TRUE(it != a.type.end()) << "step " << a.step << ": atom " << id << " missing from kdem's dump";
      ASSERT_EQ(it->second, type) << "step " << a.step << ": atom " << id;
    }
    const double d = max_relative_difference(a, b, 1.0);
    ASSERT_GE(d, 0.0) << "step " << a.step << ": atom sets differ";
    EXPECT_LE(d, tol) << "step " << a.step << ": kdem and LAMMPS differ by " << d << " (relative)";
    worst = std::max(worst, d);
  }
  std::printf(
      "[ parity   ] %zu frames, %zu atoms at the start, %zu at the end, worst relative difference %.3g\n",
      expected_frames, r.kdem.front().atoms.size(), r.kdem.back().atoms.size(), worst);
  ::testing::Test::RecordProperty("worst_relative_difference", num(worst));
}

// Random non-overlapping mobile spheres in a box region (deterministic: fixed seed).
// Rejects any candidate closer than the sum of radii + gap to a sphere already
// placed (including the ones in `atoms` before the call).
void add_random_spheres(std::vector<Atom>& atoms, int count, std::array<double, 3> lo,
                        std::array<double, 3> hi, double dmin, double dmax, unsigned seed,
                        double gap = 0.02) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  int placed = 0;
  for (long attempt = 0; placed < count; ++attempt) {
    ASSERT_LT(attempt, 1000000L) << "could not place " << count << " spheres without overlap";
    Atom a;
    a.id = static_cast<int>(atoms.size()) + 1;
    a.type = 1;
    a.diameter = dmin + (dmax - dmin) * u(rng);
    const double r = 0.5 * a.diameter;
    for (int d = 0; d < 3; ++d) a.x[d] = lo[d] + r + (hi[d] - lo[d] - 2 * r) * u(rng);
    bool ok = true;
    for (const Atom& b : atoms) {
      double d2 = 0;
      for (int d = 0; d < 3; ++d) d2 += (a.x[d] - b.x[d]) * (a.x[d] - b.x[d]);
      const double sep = r + 0.5 * b.diameter + gap;
      if (d2 < sep * sep) {
        ok = false;
        break;
      }
    }
    if (!ok) continue;
    atoms.push_back(a);
    ++placed;
  }
}

// A flat plate of frozen type-2 spheres (diameter 1) centred at height y, on the
// unit grid x = 0.5 + i, z = 0.5 + k; `skip_x(x)` leaves openings.
template <class Skip>
void add_frozen_plate(std::vector<Atom>& atoms, double y, int nx, int nz, Skip skip_x) {
  for (int k = 0; k < nz; ++k)
    for (int i = 0; i < nx; ++i) {
      const double x = 0.5 + i;
      if (skip_x(x)) continue;
      Atom a;
      a.id = static_cast<int>(atoms.size()) + 1;
      a.type = 2;
      a.diameter = 1.0;
      a.x = {x, y, 0.5 + k};
      atoms.push_back(a);
    }
}

std::array<double, 3> momentum(const Frame& f, const std::vector<Atom>& atoms) {
  std::array<double, 3> p{0, 0, 0};
  for (const Atom& a : atoms) {
    const auto& s = f.atoms.at(a.id);
    for (int c = 0; c < 3; ++c) p[c] += a.mass() * s[3 + c];
  }
  return p;
}

double kinetic_energy(const Frame& f, const std::vector<Atom>& atoms) {
  double e = 0;
  for (const Atom& a : atoms) {
    if (!f.atoms.count(a.id)) continue;
    const auto& s = f.atoms.at(a.id);
    const double m = a.mass(), inertia = 0.1 * m * a.diameter * a.diameter;
    for (int c = 0; c < 3; ++c) e += 0.5 * m * s[3 + c] * s[3 + c] + 0.5 * inertia * s[6 + c] * s[6 + c];
  }
  return e;
}

class LammpsParity : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_TRUE(have_lammps())
        << "LAMMPS is required for the parity tests but `lmp` was not found when the build was configured "
           "(KDEM_LMP='" KDEM_LMP
           "'). Install the Debian package `lammps` (scripts/setup.sh does) and "
           "re-run cmake.";
  }
};

// (a) Head-on and oblique collisions of spinning spheres, no gravity, no walls.
TEST_F(LammpsParity, CollisionsWithFrictionAndSpin) {
  Spec s;
  s.steps = 4000;
  s.dump_every = 200;
  s.mu = 0.5;
  s.gamma_n = 50.0;  // kt unset: both codes' 2/7 kn default
  auto add = [&](double d, double rho, std::array<double, 3> x, std::array<double, 3> v,
                 std::array<double, 3> w) {
    Atom a;
    a.id = static_cast<int>(s.atoms.size()) + 1;
    a.diameter = d;
    a.density = rho;
    a.x = x;
    a.v = v;
    a.w = w;
    s.atoms.push_back(a);
  };
  // Head-on, opposite spins (sliding friction at the contact).
  add(1.0, 1.0, {0.0, 0.0, 0.0}, {1.0, 0.0, 0.0}, {0.0, 0.0, 5.0});
  add(1.0, 1.0, {1.2, 0.0, 0.0}, {-1.0, 0.0, 0.0}, {0.0, 0.0, -3.0});
  // Oblique, off-plane velocity and spin.
  add(1.0, 1.0, {0.0, 3.0, 0.0}, {1.5, 0.0, 0.2}, {1.0, 0.0, -2.0});
  add(1.0, 1.0, {1.3, 3.45, 0.1}, {-0.5, 0.0, 0.0}, {0.0, 2.0, 0.0});
  // Unequal sizes and densities, glancing.
  add(1.4, 2.0, {0.0, 6.0, 0.0}, {1.0, 0.1, 0.0}, {0.0, 0.0, 0.0});
  add(0.7, 1.0, {1.3, 6.3, 0.2}, {-1.5, 0.0, 0.0}, {3.0, 3.0, 3.0});
  // A three-body chain: 9 strikes 7, which strikes the spinning 8.
  add(1.0, 1.0, {0.0, 9.0, 0.0}, {0.0, 0.0, 0.0}, {0.0, 0.0, 0.0});
  add(1.0, 1.0, {1.1, 9.05, 0.0}, {0.0, 0.0, 0.0}, {0.0, 0.0, 10.0});
  add(0.9, 1.5, {-1.3, 8.9, 0.05}, {2.0, 0.0, 0.0}, {0.0, -4.0, 0.0});
  s.box_lo = {-10, -5, -10};
  s.box_hi = {10, 15, 10};

  Runs r;
  ASSERT_NO_FATAL_FAILURE(run_both(s, r));
  ASSERT_NO_FATAL_FAILURE(expect_parity(s, r));

  // Physics of kdem's own result: momentum conserved (no external force), energy
  // dissipated, collisions reversed the head-on pair, friction changed the spins.
  const Frame& first = r.kdem.front();
  const Frame& last = r.kdem.back();
  const auto p0 = momentum(first, s.atoms), p1 = momentum(last, s.atoms);
  for (int c = 0; c < 3; ++c) EXPECT_NEAR(p1[c], p0[c], 1e-12) << "momentum component " << c;
  EXPECT_LT(kinetic_energy(last, s.atoms), kinetic_energy(first, s.atoms));
  EXPECT_LT(last.atoms.at(1)[3], 0.0) << "sphere 1 should bounce back from the head-on collision";
  EXPECT_GT(last.atoms.at(2)[3], 0.0) << "sphere 2 should bounce back from the head-on collision";
  EXPECT_GT(std::abs(last.atoms.at(1)[8] - 5.0), 0.1) << "friction should change sphere 1's spin";
  EXPECT_GT(std::abs(last.atoms.at(1)[4]), 1e-3) << "spin-induced friction should deflect sphere 1 in y";
  EXPECT_GT(std::abs(last.atoms.at(8)[3]), 0.1) << "the chain collision should reach sphere 8";
}

// (b) ~200 spheres falling into a box with frictional x and z walls onto a frozen
// base (type 2), mu = 0.86 between particles. The spheres start in loose layers
// (jittered positions and diameters, every gap open) and collapse into the
// hollows of the layers below. Strong normal damping makes the pile settle within
// the run: granular dynamics amplify round-off differences exponentially (kdem and
// LAMMPS sum each particle's contact forces in different orders), and a bouncy
// pile (gamma_n = 50, spheres dropped from random heights) reaches O(1)
// differences after ~15000 steps even though every individual contact agrees to
// the last bits.
TEST_F(LammpsParity, PileFallingOntoFrozenBase) {
  Spec s;
  s.steps = 20000;
  s.dump_every = 2000;
  s.mu = 0.86;
  s.gamma_n = 10000.0;
  s.kt = 2.0 / 7.0 * s.kn;
  s.g = {0.0, -9.81, 0.0};
  s.frozen_base = true;
  add_frozen_plate(s.atoms, 0.0, 10, 4, [](double) { return false; });
  const int n_frozen = static_cast<int>(s.atoms.size());
  // Layers alternate between the hollows of the base grid (9 x 3) and the base grid
  // itself (10 x 4), 0.75 apart (touching spheres would sit ~0.68 apart).
  std::mt19937 rng(20240601u);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const int n_mobile = 200;
  for (int layer = 1; static_cast<int>(s.atoms.size()) < n_frozen + n_mobile; ++layer) {
    const bool hollow = layer % 2 == 1;
    const int nx = hollow ? 9 : 10, nz = hollow ? 3 : 4;
    const double off = hollow ? 1.0 : 0.5;
    for (int k = 0; k < nz && static_cast<int>(s.atoms.size()) < n_frozen + n_mobile; ++k)
      for (int i = 0; i < nx && static_cast<int>(s.atoms.size()) < n_frozen + n_mobile; ++i) {
        Atom a;
        a.id = static_cast<int>(s.atoms.size()) + 1;
        bool placed = false;
        for (int attempt = 0; attempt < 100 && !placed; ++attempt) {
          a.diameter = 0.9 + 0.1 * u(rng);
          const double r = 0.5 * a.diameter;
          a.x = {off + i + 0.04 * (u(rng) - 0.5), 0.75 * layer + 0.04 * (u(rng) - 0.5),
                 off + k + 0.04 * (u(rng) - 0.5)};
          a.x[0] = std::clamp(a.x[0], r + 0.01, 10.0 - r - 0.01);
          a.x[2] = std::clamp(a.x[2], r + 0.01, 4.0 - r - 0.01);
          placed = true;
          for (const Atom& b : s.atoms) {
            double d2 = 0;
            for (int c = 0; c < 3; ++c) d2 += (a.x[c] - b.x[c]) * (a.x[c] - b.x[c]);
            const double sep = r + 0.5 * b.diameter + 0.01;
            if (d2 < sep * sep) placed = false;
          }
        }
        ASSERT_TRUE(placed) << "no overlap-free position for sphere " << a.id;
        s.atoms.push_back(a);
      }
  }
  s.walls.push_back(Wall('x', 0.0, 10.0, 0.3));
  s.walls.push_back(Wall('z', 0.0, 4.0, 0.6));
  s.box_lo = {-1, -2, -1};
  s.box_hi = {11, 12, 5};

  Runs r;
  ASSERT_NO_FATAL_FAILURE(run_both(s, r));
  ASSERT_NO_FATAL_FAILURE(expect_parity(s, r));

  // The pile formed and came to rest: the spheres fell and collided (kinetic energy
  // peaked mid-run, then decayed), every mobile sphere ended above the base and
  // inside the walls, and the frozen spheres never moved.
  double peak_ke = 0;
  for (const Frame& f : r.kdem) peak_ke = std::max(peak_ke, kinetic_energy(f, s.atoms));
  const Frame& last = r.kdem.back();
  EXPECT_GT(peak_ke, 1.0) << "the spheres barely moved";
  EXPECT_LT(kinetic_energy(last, s.atoms), 0.01 * peak_ke) << "the pile did not settle";
  double top0 = 0, top1 = 0, max_disp = 0;
  for (const Atom& a : s.atoms) {
    const auto& st = last.atoms.at(a.id);
    if (a.type == 2) {
      for (int c = 0; c < 3; ++c) EXPECT_EQ(st[c], a.x[c]) << "frozen atom " << a.id << " moved";
      for (int c = 3; c < 9; ++c) EXPECT_EQ(st[c], 0.0) << "frozen atom " << a.id << " has velocity";
      continue;
    }
    top0 = std::max(top0, a.x[1]);
    top1 = std::max(top1, st[1]);
    double d2 = 0;
    for (int c = 0; c < 3; ++c) d2 += (st[c] - a.x[c]) * (st[c] - a.x[c]);
    max_disp = std::max(max_disp, std::sqrt(d2));
    EXPECT_GT(st[1], 0.5) << "atom " << a.id << " fell through the base";
    EXPECT_GE(st[0], 0.0);
    EXPECT_LE(st[0], 10.0);
    EXPECT_GE(st[2], 0.0);
    EXPECT_LE(st[2], 4.0);
  }
  EXPECT_LT(top1, top0 - 0.3) << "the pile did not compact";
  EXPECT_GT(max_disp, 0.5) << "no sphere moved far: the pile did not collapse";
}

// (c) Walls only: spheres sliding and rolling on a frictional y-plane (no upper
// bound: LAMMPS NULL) with its own kn, with initial spin; one rolls into an x-plane
// that has only an upper bound.
TEST_F(LammpsParity, WallSlidingAndRolling) {
  Spec s;
  s.steps = 8000;
  s.dump_every = 400;
  s.mu = 0.5;
  s.g = {0.0, -1.0, 0.0};
  auto add = [&](std::array<double, 3> x, std::array<double, 3> v, std::array<double, 3> w) {
    Atom a;
    a.id = static_cast<int>(s.atoms.size()) + 1;
    a.x = x;
    a.v = v;
    a.w = w;
    s.atoms.push_back(a);
  };
  const double y0 = 0.4999;                                  // just touching the floor
  add({0.0, y0, 0.0}, {0.5, 0.0, 0.0}, {0.0, 0.0, 0.0});     // 1: pure slide -> rolls at 5/7 v
  add({0.0, y0, 3.0}, {0.5, 0.0, 0.0}, {0.0, 0.0, 3.0});     // 2: backspin
  add({0.0, y0, 6.0}, {0.2, 0.0, 0.1}, {-2.0, 0.0, -4.0});   // 3: topspin, oblique
  add({0.0, y0, 9.0}, {0.0, 0.0, 0.0}, {0.0, 5.0, 0.0});     // 4: spins about the normal
  add({3.0, y0, 12.0}, {0.6, 0.0, 0.0}, {0.0, 0.0, -1.2});   // 5: rolls into the x wall
  add({0.0, 0.6, 15.0}, {0.3, -0.2, 0.0}, {1.0, 0.0, 1.0});  // 6: lands while spinning
  // The floor has its own kn and no kt: both codes then take 2/7 of the floor's kn
  // (kdem: kt follows the wall's kn unless [contact] sets kt; LAMMPS: NULL).
  Wall floor('y', 0.0, std::nullopt, 0.4);
  floor.kn = 3.0e5;
  s.walls.push_back(floor);
  s.walls.push_back(Wall('x', std::nullopt, 3.7, 0.2));
  s.box_lo = {-5, -1, -5};
  s.box_hi = {10, 5, 20};

  Runs r;
  ASSERT_NO_FATAL_FAILURE(run_both(s, r));
  ASSERT_NO_FATAL_FAILURE(expect_parity(s, r));

  const Frame& last = r.kdem.back();
  const double radius = 0.5;
  // Sphere 1: friction turns sliding into rolling, v -> 5/7 v0, slip ~ 0.
  const auto& s1 = last.atoms.at(1);
  EXPECT_NEAR(s1[3], 5.0 / 7.0 * 0.5, 0.02 * 0.5) << "sliding sphere should roll at 5/7 of its speed";
  EXPECT_LT(std::abs(s1[3] + radius * s1[8]), 0.02 * 0.5)
      << "sliding sphere should end up rolling without slip";
  // Sphere 2: backspin slows it more than a plain slide.
  EXPECT_LT(last.atoms.at(2)[3], s1[3]);
  // Sphere 4: a spin about the wall normal meets no frictional torque in this model.
  EXPECT_NEAR(last.atoms.at(4)[7], 5.0, 1e-9);
  // Sphere 5 reached the x wall and bounced back.
  EXPECT_LT(last.atoms.at(5)[3], 0.0) << "sphere 5 should rebound from the x wall";
  // Nothing sank into the floor.
  for (const auto& [id, st] : last.atoms) EXPECT_GT(st[1], 0.49) << "atom " << id;
}

// (d) An outlet: spheres fall through an opening in a frozen base and are deleted
// below y = -2 (LAMMPS: fix evaporate every step on the mobile group).
TEST_F(LammpsParity, OutletRemovesSpheresBelowTheOpening) {
  Spec s;
  s.steps = 12000;
  s.dump_every = 500;
  s.mu = 0.5;
  s.kt = 2.0 / 7.0 * s.kn;
  s.gamma_n = 10000.0;  // dissipative, so round-off differences stay small (see the pile)
  s.g = {0.0, -9.81, 0.0};
  s.frozen_base = true;
  s.outlet_below_y = -2.0;
  // A 4-wide opening in the middle of the plate (x in 3..7).
  add_frozen_plate(s.atoms, 0.0, 10, 3, [](double x) { return x > 3.0 && x < 7.0; });
  const int n_frozen = static_cast<int>(s.atoms.size());
  ASSERT_NO_FATAL_FAILURE(add_random_spheres(s.atoms, 60, {1.0, 0.6, 0.0}, {9.0, 6.0, 3.0}, 0.7, 0.9, 777u));
  for (Atom& a : s.atoms)
    if (a.type == 1) a.v = {0.0, -1.0, 0.0};
  s.walls.push_back(Wall('x', 0.0, 10.0, 0.3));
  s.walls.push_back(Wall('z', 0.0, 3.0, 0.3));
  s.box_lo = {-1, -6, -1};
  s.box_hi = {11, 8, 4};

  Runs r;
  ASSERT_NO_FATAL_FAILURE(run_both(s, r));
  // Atom counts per frame first (a removal mismatch names its frame).
  ASSERT_EQ(r.kdem.size(), r.lammps.size());
  for (std::size_t f = 0; f < r.kdem.size(); ++f)
    EXPECT_EQ(r.kdem[f].atoms.size(), r.lammps[f].atoms.size()) << "atom count at step " << r.kdem[f].step;
  ASSERT_NO_FATAL_FAILURE(expect_parity(s, r));

  const std::size_t n0 = r.kdem.front().atoms.size(), n1 = r.kdem.back().atoms.size();
  EXPECT_EQ(n0, s.atoms.size());
  EXPECT_LT(n1, n0) << "no sphere left through the outlet";
  EXPECT_LT(n1, n0 - 10) << "too few spheres left through the outlet";
  EXPECT_GT(n1, static_cast<std::size_t>(n_frozen) + 10) << "spheres resting on the plate should stay";
  for (const Frame& f : r.kdem)
    for (const auto& [id, st] : f.atoms) EXPECT_GE(st[1], -2.0) << "atom " << id << " kept below the outlet";
  // Counts never grow, and summary.json agrees with the dump.
  for (std::size_t f = 1; f < r.kdem.size(); ++f)
    EXPECT_LE(r.kdem[f].atoms.size(), r.kdem[f - 1].atoms.size());
  const std::string summary = read_text(r.dir / "kdem" / "out" / "summary.json");
  EXPECT_NE(summary.find("\"particles_removed\": " + std::to_string(n0 - n1)), std::string::npos) << summary;
}

// (f) Atoms leaving the box: spheres thrown across a floor, with no wall at the
// box's x faces, leave through them and are deleted at the list build LAMMPS
// deletes them at (thermo_modify lost ignore; kdem's [outlet] lost), so every
// frame holds the same atoms in both codes. Without an outlet that is the next
// rebuild trigger's; with one (fix evaporate every 1, here below the box, taking
// nothing) LAMMPS reneighbours at every step, so the step the atom leaves.
TEST_F(LammpsParity, AtomsLeavingTheBoxAreLostAtLammpsBuilds) {
  for (const bool outlet : {false, true}) {
    SCOPED_TRACE(outlet ? "with an outlet" : "without an outlet");
    Spec s;
    s.steps = 10000;
    s.dump_every = 20;  // a frame every few steps: a deletion a build early or late shows
    s.mu = 0.3;
    s.lost = true;
    if (outlet) s.outlet_below_y = -50.0;
    s.g = {0.0, -1.0, 0.0};
    ASSERT_NO_FATAL_FAILURE(add_random_spheres(s.atoms, 30, {0.0, 0.0, 0.0}, {6.0, 3.0, 3.0}, 0.8, 1.0, 31u));
    std::mt19937 rng(17);
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    for (Atom& a : s.atoms)  // outward from the middle, most fast enough to leave
      a.v = {(a.x[0] < 3.0 ? -1.0 : 1.0) * (2.0 + 4.0 * std::fabs(u(rng))), 0.5 * u(rng), 0.3 * u(rng)};
    s.walls.push_back(Wall('y', 0.0, std::nullopt, 0.5));
    s.walls.push_back(Wall('z', 0.0, 3.0, 0.3));
    s.box_lo = {-1, -1, -1};
    s.box_hi = {7, 8, 4};
    Runs r;
    ASSERT_NO_FATAL_FAILURE(run_both(s, r));
    ASSERT_NO_FATAL_FAILURE(expect_parity(s, r));
    const std::size_t n0 = r.kdem.front().atoms.size(), n1 = r.kdem.back().atoms.size();
    EXPECT_LT(n1, n0 - 5) << "too few atoms left the box to test their loss";
    EXPECT_GT(n1, 0u);
    const std::string summary = read_text(r.dir / "kdem" / "out" / "summary.json");
    EXPECT_NE(summary.find("\"particles_lost\": " + std::to_string(n0 - n1)), std::string::npos) << summary;
  }
}

// Spinning spheres (24, diameters 0.8 to 1, random velocities and spins from
// the seeds) falling into a box of three wall pairs, the x pair with its own kt
// and gamma_t: friction, tangential damping and kt all at work.
Spec spinning_box(const std::string& law, double kn, double side_kt, unsigned seed, unsigned motion_seed) {
  Spec s;
  s.law = law;
  s.kn = kn;
  s.steps = 6000;
  s.dump_every = 300;
  s.mu = 0.4;
  s.g = {0.0, -2.0, 0.0};
  add_random_spheres(s.atoms, 24, {0.0, 0.0, 0.0}, {4.0, 4.0, 3.0}, 0.8, 1.0, seed);
  std::mt19937 rng(motion_seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (Atom& a : s.atoms)
    for (int c = 0; c < 3; ++c) {
      a.v[c] = 0.8 * u(rng);
      a.w[c] = 4.0 * u(rng);
    }
  s.walls.push_back(Wall('y', 0.0, std::nullopt, 0.5));
  Wall side('x', 0.0, 4.0, 0.3);
  side.kt = side_kt;
  side.gamma_t = 10.0;
  s.walls.push_back(side);
  s.walls.push_back(Wall('z', 0.0, 3.0, 0.6));
  s.box_lo = {-1, -1, -1};
  s.box_hi = {5, 6, 4};
  return s;
}

// Rerunning the kdem scene of `r` with `change` (--set arguments) moves its last
// frame by more than 1e-4: the scene exercises what the change takes away.
void expect_sensitive_to(const Runs& r, const std::string& change) {
  const CommandResult k = run_kdem(r.dir / "kdem", "run scene.toml --set output.dir=alt --set " + change, 1);
  ASSERT_EQ(k.exit_code, 0) << k.output;
  const auto alt = read_dump(r.dir / "kdem" / "alt" / "traj.dump");
  ASSERT_EQ(alt.size(), r.kdem.size());
  EXPECT_GT(max_relative_difference(alt.back(), r.kdem.back(), 1.0), 1e-4)
      << "changing " << change << " did not change the result: the scene does not exercise it";
}

// (e) Tangential damping (gamma_t > 0, LAMMPS dampflag 1) with a non-default kt,
// pair and wall contacts; one wall has its own kt and gamma_t.
TEST_F(LammpsParity, TangentialDampingAndCustomKt) {
  Spec s = spinning_box("hertz/history", 2.0e5, 3.0e4, 4242u, 99u);
  s.kt = 1.2e5;
  s.gamma_n = 80.0;
  s.gamma_t = 40.0;
  Runs r;
  ASSERT_NO_FATAL_FAILURE(run_both(s, r));
  ASSERT_NO_FATAL_FAILURE(expect_parity(s, r));
  // The scene is sensitive to the tangential terms: without gamma_t, or with the
  // default kt, kdem's trajectory changes well beyond the parity tolerance.
  expect_sensitive_to(r, "contact.gamma_t=0 --set walls.1.gamma_t=0");
  expect_sensitive_to(r, "contact.kt=57142.857142857145");
}

// The scene above under a Hooke law (pairs and walls `law`, each wall its own
// when `wall_laws` has one), kn 2e4: F = kn delta, t_c = pi sqrt(meff / kn) ~ 80 steps.
Spec hooke_scene(const std::string& law, const std::vector<std::string>& wall_laws) {
  Spec s = spinning_box(law, 2.0e4, 3.0e3, 777u, 5u);
  s.gamma_n = 60.0;
  s.gamma_t = 30.0;
  for (std::size_t w = 0; w < wall_laws.size(); ++w) s.walls[w].law = wall_laws[w];
  return s;
}

// gran/hooke/history and wall/gran hooke/history (LAMMPS' linear spring with the
// same shear history as Hertz'), one wall pair under the history-free hooke.
TEST_F(LammpsParity, HookeHistoryPairsAndWalls) {
  const Spec s = hooke_scene("hooke/history", {"hooke/history", "hooke/history", "hooke"});
  Runs r;
  ASSERT_NO_FATAL_FAILURE(run_both(s, r));
  ASSERT_NO_FATAL_FAILURE(expect_parity(s, r));
  expect_sensitive_to(r, "'contact.law=\"hertz/history\"' --set 'walls.0.law=\"hertz/history\"'");
  expect_sensitive_to(r, "'walls.2.law=\"hooke/history\"'");
}

// gran/hooke and wall/gran hooke: no shear history, the tangential force is
// gamma_t's damping capped by the Coulomb limit.
TEST_F(LammpsParity, HookeWithoutHistory) {
  const Spec s = hooke_scene("hooke", {});
  Runs r;
  ASSERT_NO_FATAL_FAILURE(run_both(s, r));
  ASSERT_NO_FATAL_FAILURE(expect_parity(s, r));
  expect_sensitive_to(r, "'contact.law=\"hooke/history\"'");
  expect_sensitive_to(r, "contact.gamma_t=0 --set walls.1.gamma_t=0");
}

// `kdem lammps` around the run: a command after the run is refused before a step
// runs (nothing written); --to-scene leaves stdout to the scene alone (the
// script's prints and kdem's notes go to stderr), and that scene runs as the
// script does; thermo, which kdem does not write yet, is noted, not silent.
TEST(LammpsCommand, TheRunIsTheLastCommandAndToScenePrintsOnlyTheScene) {
  Spec s;
  s.steps = 200;
  s.dump_every = 100;
  for (int k = 0; k < 2; ++k) {
    Atom a;
    a.id = k + 1;
    a.x = {1.2 * k, 0.0, 0.0};
    a.v = {k ? -1.0 : 1.0, 0.0, 0.0};
    s.atoms.push_back(a);
  }
  const fs::path dir = scratch_dir();
  write_text(dir / "scene.data", data_file(s));
  const std::string script = "print \"hello from the script\"\n" + lammps_input(s);
  write_text(dir / "in.late", script + "fix late all nve/sphere\n");
  const CommandResult late = run_kdem(dir, "lammps in.late --out late-out", 1);
  EXPECT_EQ(late.exit_code, 2) << late.output;
  EXPECT_NE(late.output.find("in.late:" + std::to_string(1 + std::count(script.begin(), script.end(), '\n')) +
                             ": fix late all nve/sphere: after the first run"),
            std::string::npos)
      << late.output;
  EXPECT_FALSE(fs::exists(dir / "late-out")) << "a refused script ran";
  write_text(dir / "in.empty", "units lj\nrun 10\n");
  const CommandResult empty = run_kdem(dir, "lammps in.empty", 1);
  EXPECT_EQ(empty.exit_code, 2) << empty.output;
  EXPECT_NE(empty.output.find("in.empty:2: run 10: the script's run has no atoms"), std::string::npos)
      << empty.output;

  write_text(dir / "in.scene", script);
  const CommandResult to_scene = run_kdem(dir, "lammps in.scene --to-scene > scene.toml 2> screen.txt", 1);
  ASSERT_EQ(to_scene.exit_code, 0) << to_scene.output << read_text(dir / "screen.txt");
  const std::string screen = read_text(dir / "screen.txt");
  EXPECT_NE(screen.find("hello from the script"), std::string::npos) << screen;
  EXPECT_NE(screen.find("kdem lammps: NOTE: in.scene:"), std::string::npos) << screen;
  EXPECT_NE(screen.find(": run: no thermo output (kdem writes thermo_style custom only"), std::string::npos)
      << screen;
  EXPECT_EQ(read_text(dir / "scene.toml").find("hello"), std::string::npos);
  const CommandResult from_scene = run_kdem(dir, "run scene.toml", 1);
  ASSERT_EQ(from_scene.exit_code, 0) << from_scene.output;
  const CommandResult direct = run_kdem(dir, "lammps in.scene --out direct-out", 1);
  ASSERT_EQ(direct.exit_code, 0) << direct.output;
  EXPECT_EQ(read_text(dir / "direct-out" / "lmp.dump"), read_text(dir / "lammps-out" / "lmp.dump"));
}

}  // namespace
