// Shear history across neighbour-list rebuilds. kdem keeps each contact's
// tangential displacement in its pair list; at a rebuild (which also re-sorts the
// particles spatially) the history of every touching pair goes through a map keyed
// by the two global ids and is restored into the new list, and the wall history
// moves with the particle. A run that rebuilds and re-sorts at every step
// (neighbor.rebuild_every = 1) must therefore follow the same trajectory as one
// that rebuilds only when a particle moved skin/2, and both must follow LAMMPS.
//
// The second scene shows that the comparison is sensitive: its spheres are held
// against gravity by static friction alone, which needs a stored shear that takes
// hundreds of steps to build up. If a rebuild dropped or mangled it, the run that
// rebuilds every step would slide down like the frictionless control run.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <optional>
#include <regex>
#include <sstream>
#include <string>
#include <vector>

#include "lammps_scene.hpp"
#include "test_util.hpp"

namespace {

using namespace kdem_test;
using namespace kdem_test::lammps_scene;

// kdem's `list_builds` from OUT/summary.json (-1 if missing).
long list_builds(const fs::path& out_dir) {
  const std::string text = read_text(out_dir / "summary.json");
  std::smatch m;
  if (std::regex_search(text, m, std::regex("\"list_builds\":\\s*([0-9]+)"))) return std::stol(m[1]);
  return -1;
}

struct Runs {
  fs::path dir;
  std::vector<Frame> lazy, every_step, lammps;  // rebuild_every = 0, = 1, LAMMPS
  long lazy_builds = -1, every_step_builds = -1;
};

// kdem with rebuild_every = 0 and = 1 (same scene, two output folders), then LAMMPS.
void run_three(const Spec& s, Runs& out) {
  ASSERT_TRUE(have_lammps()) << "LAMMPS is required but `lmp` was not found when the build was configured "
                                "(KDEM_LMP='" KDEM_LMP
                                "'). Install the Debian package `lammps` "
                                "(scripts/setup.sh does) and re-run cmake.";
  ASSERT_EQ(s.rebuild_every, 0);
  out.dir = scratch_dir();
  write_text(out.dir / "scene.data", data_file(s));
  write_text(out.dir / "scene.toml", kdem_scene(s));
  write_text(out.dir / "in.scene", lammps_input(s));
  const CommandResult lazy = run_kdem(out.dir, "run scene.toml --set output.dir=lazy", 1);
  ASSERT_EQ(lazy.exit_code, 0) << lazy.output;
  const CommandResult every =
      run_kdem(out.dir, "run scene.toml --set output.dir=every --set neighbor.rebuild_every=1", 1);
  ASSERT_EQ(every.exit_code, 0) << every.output;
  const CommandResult lmp = run_lammps(out.dir, "in.scene");
  ASSERT_EQ(lmp.exit_code, 0) << "LAMMPS failed in " << out.dir << ":\n" << lmp.output;
  out.lazy = read_dump(out.dir / "lazy" / "traj.dump");
  out.every_step = read_dump(out.dir / "every" / "traj.dump");
  out.lammps = read_dump(out.dir / "lmp.dump");
  out.lazy_builds = list_builds(out.dir / "lazy");
  out.every_step_builds = list_builds(out.dir / "every");
  const std::size_t frames = static_cast<std::size_t>(s.steps / s.dump_every) + 1;
  ASSERT_EQ(out.lazy.size(), frames);
  ASSERT_EQ(out.every_step.size(), frames);
  ASSERT_EQ(out.lammps.size(), frames);
}

// Worst frame difference of two runs; every frame must be within `tol`.
double expect_close(const std::vector<Frame>& a, const std::vector<Frame>& b, double tol, const char* what) {
  double worst = 0;
  EXPECT_EQ(a.size(), b.size()) << what;
  for (std::size_t f = 0; f < std::min(a.size(), b.size()); ++f) {
    EXPECT_EQ(a[f].step, b[f].step) << what;
    const double d = max_relative_difference(a[f], b[f], 1.0);
    EXPECT_GE(d, 0.0) << what << ": atom sets differ at step " << a[f].step;
    EXPECT_LE(d, tol) << what << ": relative difference " << d << " at step " << a[f].step;
    worst = std::max(worst, d);
  }
  std::printf("[ history  ] %-28s worst relative difference %.3g\n", what, worst);
  return worst;
}

// A dense, frictional pack (three layers in mutual contact, slight overlaps) on a
// frictional floor, pushed along the floor by tilted gravity: its spheres roll and
// slide against each other for thousands of steps without losing contact, crossing
// cell boundaries (so the spatial sort changes the particle order).
TEST(ShearHistory, DensePackSameWithRebuildEveryStep) {
  Spec s;
  s.steps = 6000;
  s.dump_every = 600;
  s.mu = 0.5;
  s.gamma_n = 2000.0;
  s.kt = 2.0 / 7.0 * s.kn;
  s.g = {2.0, -9.81, 0.5};
  const double spacing = 0.998;  // overlap 0.002 between lattice neighbours
  const double layer_h = std::sqrt(spacing * spacing - 2 * (0.5 * spacing) * (0.5 * spacing));
  const int nx = 8, nz = 4;
  for (int layer = 0; layer < 3; ++layer) {
    const bool hollow = layer % 2 == 1;
    const double off = hollow ? 0.5 * spacing : 0.0;
    for (int k = 0; k < nz - (hollow ? 1 : 0); ++k)
      for (int i = 0; i < nx - (hollow ? 1 : 0); ++i) {
        Atom a;
        a.id = static_cast<int>(s.atoms.size()) + 1;
        a.x = {0.51 + off + i * spacing, 0.499 + layer * layer_h, 0.51 + off + k * spacing};
        s.atoms.push_back(a);
      }
  }
  s.walls.push_back(Wall('y', 0.0, std::nullopt, 0.5));
  s.walls.push_back(Wall('x', 0.0, 0.51 + (nx - 1) * spacing + 2.0, 0.3));
  s.walls.push_back(Wall('z', 0.0, 0.51 + (nz - 1) * spacing + 0.8, 0.3));
  s.box_lo = {-1, -1, -1};
  s.box_hi = {15, 8, 8};

  Runs r;
  ASSERT_NO_FATAL_FAILURE(run_three(s, r));
  EXPECT_EQ(r.every_step_builds, s.steps + 1) << "rebuild_every = 1 should rebuild at set-up and every step";
  EXPECT_GT(r.lazy_builds, 2) << "the lazy run should also rebuild (and re-sort) a few times";
  EXPECT_LT(r.lazy_builds, s.steps / 100);
  expect_close(r.every_step, r.lazy, 1e-10, "rebuild every step vs lazy");
  expect_close(r.lazy, r.lammps, 1e-8, "lazy vs LAMMPS");
  expect_close(r.every_step, r.lammps, 1e-8, "rebuild every step vs LAMMPS");

  // The pack moved as a whole, rolling, and stayed a pack (sustained contacts).
  const Frame& first = r.lazy.front();
  const Frame& last = r.lazy.back();
  double mean_dx = 0, max_top = 0, max_spin = 0;
  for (const auto& [id, st] : last.atoms) {
    mean_dx += (st[0] - first.atoms.at(id)[0]) / static_cast<double>(last.atoms.size());
    max_top = std::max(max_top, st[1]);
    for (int c = 6; c < 9; ++c) max_spin = std::max(max_spin, std::abs(st[c]));
  }
  EXPECT_GT(mean_dx, 0.15) << "the pack should have moved downhill along x";
  EXPECT_LT(max_top, 0.5 + 2 * layer_h + 0.1) << "the pack should stay three layers high";
  EXPECT_GT(max_spin, 0.5) << "the spheres should roll";

  // Friction (and so the stored shear) shapes this trajectory: without it the
  // result is far off.
  const CommandResult k = run_kdem(r.dir,
                                   "run scene.toml --set output.dir=frictionless --set contact.mu=0 "
                                   "--set walls.0.mu=0 --set walls.1.mu=0 --set walls.2.mu=0",
                                   1);
  ASSERT_EQ(k.exit_code, 0) << k.output;
  const auto frictionless = read_dump(r.dir / "frictionless" / "traj.dump");
  ASSERT_EQ(frictionless.size(), r.lazy.size());
  EXPECT_GT(max_relative_difference(frictionless.back(), last, 1.0), 1e-2);
}

// Two spheres held against gravity by static friction only, so each needs a
// stored shear of m g / (2 kt sqrt(delta R)) ~ 3e-4, far more than one step of
// sliding can produce (|v| dt ~ 3e-5):
//   sphere 1 squeezed between two frozen spheres (pair history),
//   sphere 4 squeezed between two x planes, one [[walls]] entry each (wall history).
// Both start sliding (along z, and up or down) and come to rest within a few hundred
// steps. With friction they stay put; without it they fall.
TEST(ShearHistory, StaticFrictionHoldsThroughRebuilds) {
  Spec s;
  s.steps = 5000;
  s.dump_every = 250;
  s.mu = 0.3;
  s.gamma_n = 50.0;
  s.g = {0.0, -2.0, 0.0};
  s.frozen_base = true;
  const double overlap = 0.002;
  auto add = [&](int type, double d, std::array<double, 3> x, std::array<double, 3> v,
                 std::array<double, 3> w) {
    Atom a;
    a.id = static_cast<int>(s.atoms.size()) + 1;
    a.type = type;
    a.diameter = d;
    a.x = x;
    a.v = v;
    a.w = w;
    s.atoms.push_back(a);
  };
  add(1, 1.0, {20.0, 5.0, 0.0}, {0.0, -0.2, 0.3}, {0.0, 0.0, 0.0});
  add(2, 4.0, {20.0 - (2.5 - overlap), 5.0, 0.0}, {0, 0, 0}, {0, 0, 0});
  add(2, 4.0, {20.0 + (2.5 - overlap), 5.0, 0.0}, {0, 0, 0}, {0, 0, 0});
  add(1, 1.0, {0.5 - 0.5 * overlap, 5.0, 10.0}, {0.0, 0.1, 0.3}, {0.0, 0.0, 1.0});
  s.walls.push_back(Wall('x', 0.0, std::nullopt, 0.3));
  s.walls.push_back(Wall('x', std::nullopt, 1.0 - overlap, 0.3));
  s.box_lo = {-2, -5, -5};
  s.box_hi = {25, 10, 15};

  Runs r;
  ASSERT_NO_FATAL_FAILURE(run_three(s, r));
  EXPECT_EQ(r.every_step_builds, s.steps + 1);
  EXPECT_EQ(r.lazy_builds, 1) << "the lazy run should never need to rebuild after set-up";
  expect_close(r.every_step, r.lazy, 1e-10, "rebuild every step vs lazy");
  expect_close(r.lazy, r.lammps, 1e-8, "lazy vs LAMMPS");
  expect_close(r.every_step, r.lammps, 1e-8, "rebuild every step vs LAMMPS");

  const CommandResult k = run_kdem(r.dir,
                                   "run scene.toml --set output.dir=frictionless --set contact.mu=0 "
                                   "--set walls.0.mu=0 --set walls.1.mu=0",
                                   1);
  ASSERT_EQ(k.exit_code, 0) << k.output;
  const auto frictionless = read_dump(r.dir / "frictionless" / "traj.dump");
  ASSERT_EQ(frictionless.size(), r.every_step.size());

  // Over the second half of the run (well after both came to rest):
  const std::size_t mid = r.every_step.size() / 2;
  for (int id : {1, 4}) {
    const double held = r.every_step.back().atoms.at(id)[1] - r.every_step[mid].atoms.at(id)[1];
    const double held_z = r.every_step.back().atoms.at(id)[2] - r.every_step[mid].atoms.at(id)[2];
    const double fell = frictionless.back().atoms.at(id)[1] - frictionless[mid].atoms.at(id)[1];
    EXPECT_LT(std::abs(held), 2e-3) << "sphere " << id << " slid although static friction should hold it";
    EXPECT_LT(std::abs(held_z), 2e-3) << "sphere " << id << " kept sliding along z";
    EXPECT_LT(fell, -0.1) << "without friction sphere " << id << " should fall: the scene is not sensitive";
  }
}

}  // namespace
