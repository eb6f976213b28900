// Only what a scene needs: the engine derives the scene's feature set and runs
// kernels specialised to it. The contract tested here:
//  - the derived features (pair friction, per-wall friction, rotation, frozen,
//    outlet) follow the scene;
//  - specialised kernels give the same trajectories, to the bit, as the general
//    kernels (run.specialize_kernels = false) where the physics is the same;
//  - a frictionless scene stores less: no pair shear, no wall history, no torque;
//  - summary.json reports the feature set and the memory per particle.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <nlohmann/json.hpp>
#include <random>
#include <string>
#include <vector>

#include "kdem/engine.hpp"
#include "kdem/io.hpp"
#include "test_scenes.hpp"
#include "test_util.hpp"

namespace {

using namespace kdem_test;

kdem::EngineOptions options(double pair_mu, double mu_x, double mu_z, bool specialize) {
  kdem::EngineOptions o;
  o.dt = 1e-4;
  o.contact.mu = pair_mu;
  o.gravity[1] = -1.0;
  o.walls.count = 2;
  o.walls.wall[0] = wall(0, 0.0, 12.0, mu_x);
  o.walls.wall[1] = wall(2, 0.0, 3.0, mu_z);
  o.specialize_kernels = specialize;
  return o;
}

// Runs `steps` steps and returns the final state in engine order: the compared
// runs start from the same spheres and reorder rows the same way, so rows compare
// one to one (expect_same_state checks the ids row by row).
kdem::HostParticles run(const kdem::EngineOptions& o, int steps, kdem::EngineFeatures* features = nullptr,
                        std::size_t* bytes = nullptr) {
  kdem::Engine e(o, box_of_spheres(7), {2});
  for (int s = 0; s < steps; ++s) e.step();
  if (features) *features = e.features();
  if (bytes) *bytes = e.memory_bytes();
  return e.snapshot(0);
}

// Bit-identical states (== also equates +0 and -0, the only freedom the
// specialised kernels have: a dropped exactly-zero tangential term).
void expect_same_state(const kdem::HostParticles& a, const kdem::HostParticles& b) {
  ASSERT_EQ(a.size(), b.size());
  int mismatches = 0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    ASSERT_EQ(a.id[i], b.id[i]);
    for (int c = 0; c < 3; ++c) {
      mismatches += a.x[i][c] != b.x[i][c];
      mismatches += a.v[i][c] != b.v[i][c];
      mismatches += a.omega[i][c] != b.omega[i][c];
    }
  }
  EXPECT_EQ(mismatches, 0);
}

double max_speed_change(const kdem::HostParticles& a, const kdem::HostParticles& b) {
  double m = 0;
  for (std::size_t i = 0; i < a.size(); ++i)
    for (int c = 0; c < 3; ++c) m = std::max(m, std::fabs(a.v[i][c] - b.v[i][c]));
  return m;
}

TEST(Features, FrictionlessSceneRunsWithoutHistoryOrRotationAndMatchesGeneralKernels) {
  kdem::EngineFeatures spec, gen;
  std::size_t spec_bytes = 0, gen_bytes = 0;
  const auto a = run(options(0.0, 0.0, 0.0, true), 3000, &spec, &spec_bytes);
  const auto b = run(options(0.0, 0.0, 0.0, false), 3000, &gen, &gen_bytes);
  EXPECT_TRUE(spec.specialized);
  EXPECT_FALSE(spec.pair_friction);
  EXPECT_FALSE(spec.rotation);
  EXPECT_EQ(spec.frictional_walls, 0);
  EXPECT_TRUE(spec.frozen);
  EXPECT_FALSE(gen.specialized);
  EXPECT_TRUE(gen.pair_friction);
  EXPECT_TRUE(gen.rotation);
  expect_same_state(a, b);
  // Without friction no torque exists: the initial spins are kept exactly.
  const auto initial = box_of_spheres(7);
  for (std::size_t i = 0; i < a.size(); ++i)
    for (std::size_t j = 0; j < initial.size(); ++j) {
      if (initial.id[j] != a.id[i]) continue;
      for (int c = 0; c < 3; ++c) ASSERT_EQ(a.omega[i][c], initial.omega[j][c]);
    }
  // No pair shear, torque or wall history stored: well under the general size.
  EXPECT_LT(static_cast<double>(spec_bytes), 0.8 * static_cast<double>(gen_bytes));
}

// Runs the scene with specialised and with general kernels; expects the same
// state and returns the specialised run's features and end state.
kdem::EngineFeatures same_as_general(double pair_mu, double mu_x, double mu_z, kdem::HostParticles* state) {
  kdem::EngineFeatures spec;
  *state = run(options(pair_mu, mu_x, mu_z, true), 3000, &spec);
  expect_same_state(*state, run(options(pair_mu, mu_x, mu_z, false), 3000));
  return spec;
}

TEST(Features, FrictionalWallsWithFrictionlessPairsKeepOnlyTheirWallHistory) {
  kdem::HostParticles state;
  const kdem::EngineFeatures spec = same_as_general(0.0, 0.5, 0.0, &state);
  EXPECT_FALSE(spec.pair_friction);
  EXPECT_TRUE(spec.rotation);
  ASSERT_EQ(spec.wall_friction.size(), 2u);
  EXPECT_TRUE(spec.wall_friction[0]);
  EXPECT_FALSE(spec.wall_friction[1]);
  EXPECT_EQ(spec.frictional_walls, 1);
}

TEST(Features, FrictionalSceneUsesTheFullKernelsAndFrictionMatters) {
  kdem::HostParticles state;
  const kdem::EngineFeatures spec = same_as_general(0.5, 0.3, 0.3, &state);
  EXPECT_TRUE(spec.pair_friction);
  EXPECT_TRUE(spec.rotation);
  EXPECT_EQ(spec.frictional_walls, 2);
  // The comparison is not vacuous: friction changes the trajectories.
  EXPECT_GT(max_speed_change(state, run(options(0.0, 0.0, 0.0, true), 3000)), 1e-3);
}

TEST(Features, BandFrictionMakesAFrictionlessWallFrictional) {
  kdem::EngineOptions o = options(0.0, 0.0, 0.0, true);
  o.walls.wall[1].has_band = true;
  o.walls.wall[1].band_below_y = 3.0;
  o.walls.wall[1].band_mu = 0.9;
  kdem::Engine e(o, box_of_spheres(7), {2});
  EXPECT_TRUE(e.features().rotation);
  EXPECT_FALSE(e.features().wall_friction[0]);
  EXPECT_TRUE(e.features().wall_friction[1]);
}

// A batch's feature set is the union over its replicas (what chose the kernels);
// features(r) is each replica's own.
TEST(Features, ABatchReportsTheUnionOfItsReplicas) {
  kdem::ReplicaSpec frictionless{options(0.0, 0.0, 0.0, true), box_of_spheres(7), {2}};
  kdem::ReplicaSpec frictional{options(0.5, 0.0, 0.3, true), box_of_spheres(7), {2}};
  kdem::Engine e({frictionless, frictional});
  EXPECT_FALSE(e.features(0).pair_friction);
  EXPECT_FALSE(e.features(0).wall_friction[1]);
  EXPECT_TRUE(e.features(1).pair_friction);
  EXPECT_FALSE(e.features(1).wall_friction[0]);
  EXPECT_TRUE(e.features(1).wall_friction[1]);
  const kdem::EngineFeatures all = e.features();
  EXPECT_TRUE(all.pair_friction);
  EXPECT_TRUE(all.rotation);
  ASSERT_EQ(all.wall_friction.size(), 2u);
  EXPECT_FALSE(all.wall_friction[0]);
  EXPECT_TRUE(all.wall_friction[1]);
  EXPECT_EQ(all.frictional_walls, 1);
}

TEST(Features, SummaryReportsFeatureSetAndMemoryPerParticle) {
  const fs::path dir = scratch_dir();
  kdem::write_lammps_data((dir / "box.data").string(), box_of_spheres(7));
  const std::string scene = R"([run]
dt = 1e-4
steps = 200
[particles]
data = "box.data"
frozen_types = [2]
[contact]
mu = MU
[gravity]
g = [0.0, -1.0, 0.0]
[[walls]]
plane = "x"
lo = 0.0
hi = 12.0
mu = 0.0
[output]
dir = "OUT"
)";
  double bytes_per_particle[2] = {0, 0};
  for (int frictional = 0; frictional < 2; ++frictional) {
    std::string text = scene;
    text.replace(text.find("MU"), 2, frictional ? "0.5" : "0.0");
    text.replace(text.find("OUT"), 3, frictional ? "out-frictional" : "out-frictionless");
    write_text(dir / "scene.toml", text);
    const CommandResult r = run_kdem(dir, "run scene.toml");
    ASSERT_EQ(r.exit_code, 0) << r.output;
    const auto j = nlohmann::json::parse(
        read_text(dir / (frictional ? "out-frictional" : "out-frictionless") / "summary.json"));
    const auto& f = j.at("features");
    EXPECT_EQ(f.at("pair_friction").get<bool>(), frictional == 1);
    EXPECT_EQ(f.at("rotation").get<bool>(), frictional == 1);
    EXPECT_EQ(f.at("wall_friction").size(), 1u);
    EXPECT_FALSE(f.at("wall_friction")[0].get<bool>());
    EXPECT_TRUE(f.at("frozen_particles").get<bool>());
    EXPECT_FALSE(f.at("outlet").get<bool>());
    EXPECT_TRUE(f.at("specialized_kernels").get<bool>());
    bytes_per_particle[frictional] = j.at("memory_bytes_per_particle").get<double>();
    EXPECT_GT(bytes_per_particle[frictional], 100.0);
  }
  EXPECT_LT(bytes_per_particle[0], bytes_per_particle[1]);
}

}  // namespace

namespace {

// The state sorted by id (runs that build their lists at other steps order their
// rows differently).
kdem::HostParticles by_id(const kdem::HostParticles& s) {
  std::vector<std::size_t> order(s.size());
  for (std::size_t k = 0; k < order.size(); ++k) order[k] = k;
  std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return s.id[a] < s.id[b]; });
  kdem::HostParticles out;
  for (std::size_t k : order) {
    out.push(s.id[k], s.type[k], 2.0 * s.radius[k], 1.0, s.x[k]);
    out.v.back() = s.v[k];
    out.omega.back() = s.omega[k];
  }
  return out;
}

// Fast spheres (speeds up to 10) between frictional walls, one of which moves in
// half way: run with lazy list builds and with a build at every step.
kdem::HostParticles fast_run(std::int64_t rebuild_every, bool walls) {
  kdem::EngineOptions o = options(0.5, 0.3, 0.3, true);
  o.rebuild_every = rebuild_every;
  if (!walls) o.walls.count = 0;
  kdem::HostParticles p = box_of_spheres(5);
  std::mt19937 rng(9);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (std::size_t k = 0; k < p.size(); ++k)
    if (p.type[k] == 1) p.v[k] = {6.0 * u(rng), 6.0 * u(rng), 6.0 * u(rng)};
  kdem::Engine e(o, p, {2});
  for (int s = 0; s < 1500; ++s) {
    if (s == 700 && walls) {
      kdem::WallSet moved = o.walls;
      moved.wall[0].hi = 11.9;  // the x wall steps in: spheres out of reach before are near it now
      e.set_walls(0, moved);
    }
    e.step();
  }
  return by_id(e.snapshot(0));
}

}  // namespace

// finish_forces skips the walls a sphere cannot reach before the next list build
// (kernels::mark_wall_reach). With fast spheres, lazy builds (the reach is up to
// hundreds of steps old) and a wall that moves between builds, the trajectories
// are bit-identical to those of a run that builds (and so marks the reach) at
// every step; and the walls do act.
TEST(Features, WallsOutOfReachAreSkippedWithoutChangingABit) {
  const kdem::HostParticles lazy = fast_run(0, true);
  const kdem::HostParticles every = fast_run(1, true);
  expect_same_state(lazy, every);
  EXPECT_GT(max_speed_change(lazy, fast_run(0, false)), 1e-3) << "the walls must change the trajectories";
}
