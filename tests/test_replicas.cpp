// Replicas: several scenes in one engine (one set of views, one launch per kernel
// per step). The contract tested here: each replica's trajectory, kinetic energy,
// particle count and outlet removals equal, to the bit, a single Engine's on the
// same scene, whatever its batch mates are, on 1 and 2 threads:
//  - different scenes (particle counts, friction, walls, gravity, outlet) in one
//    batch, including two identical replicas occupying the same coordinates;
//  - per-replica wall and outlet changes mid-run;
//  - retiring one replica mid-run leaves the others unaffected;
//  - a failing replica is named in the error; a batch rejects mixed dt;
//  - each replica's rows and pair segment hold exactly its own pairs (a brute-force
//    search at its build positions), the rest of the segment inert.
// Built once per backend of the Kokkos build (test_replicas_<Backend>); the batch
// of the first test must also be the same on every backend (Backends.*).
#include <gtest/gtest.h>
#include <unistd.h>

#include <Kokkos_Core.hpp>
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <numeric>
#include <set>
#include <string>
#include <vector>

#include "kdem/compat.hpp"
#include "kdem/engine.hpp"
#include "test_scenes.hpp"
#include "test_util.hpp"

namespace {

using namespace kdem_test;

// A scene change applied before step `step` (0-based): new walls or outlet.
struct Change {
  int step;
  bool walls;  // false: outlet
  kdem::WallSet wall_set;
  bool outlet = false;
  double below_y = 0.0;
};

struct Scenario {
  kdem::EngineOptions options;
  kdem::HostParticles particles;
  std::vector<int> frozen{2};
  std::vector<Change> changes;
};

// Spheres of box_of_spheres(seed, n) with pair friction mu, kn, gravity (gx, gy)
// and walls (x, then z, then a floor plane), each given by its mu (< 0: absent).
Scenario scenario(unsigned seed, std::size_t n, double mu, double kn, double gx, double gy,
                  std::vector<double> wall_mu) {
  Scenario s;
  s.options.dt = 1e-4;
  s.options.contact.mu = mu;
  s.options.contact.kn = kn;
  s.options.gravity[0] = gx;
  s.options.gravity[1] = gy;
  kdem::WallParams walls[3] = {wall(0, 0.0, 12.0, 0.0), wall(2, 0.0, 3.0, 0.0), wall(1, 1.0, 0.0, 0.0)};
  walls[2].has_hi = false;  // the floor has no ceiling
  for (std::size_t w = 0; w < wall_mu.size(); ++w) {
    kdem::WallParams& to = s.options.walls.wall[s.options.walls.count++];
    to = walls[w];
    to.contact.mu = wall_mu[w];
  }
  s.particles = box_of_spheres(seed, n);
  return s;
}

// Frictional pairs and walls; an outlet opens at step 2000.
Scenario frictional() {
  Scenario s = scenario(7, 336, 0.5, 2.0e5, 0.0, -5.0, {0.3, 0.3});
  s.options.contact.gamma_t = 20.0;
  Change open{2000, false, {}, true, 1.5};
  s.changes = {open};
  return s;
}

// Frictionless pairs, one frictional wall and a floor plane at y = 1 that is
// removed at step 1000 (set_walls shrinks the wall count) as the outlet opens.
Scenario draining() {
  Scenario s = scenario(11, 250, 0.0, 3.0e5, 0.0, -9.81, {0.5, 0.0, 0.0});
  Change no_floor{1000, true, s.options.walls};
  no_floor.wall_set.count = 2;
  Change open{1000, false, {}, true, 1.6};
  s.changes = {no_floor, open};
  return s;
}

// No friction at all (a single run has no rotation; in a batch it runs in the
// union variant), another contact law, sideways gravity; its wall goes at 1500.
Scenario frictionless() {
  Scenario s = scenario(13, 300, 0.0, 1.0e5, 0.5, -3.0, {0.0});
  s.options.contact.gamma_n = 30.0;
  Change no_walls{1500, true, {}};
  no_walls.wall_set.count = 0;
  s.changes = {no_walls};
  return s;
}

template <class Apply>
void apply_changes(const Scenario& s, int step, Apply&& apply) {
  for (const Change& c : s.changes)
    if (c.step == step) apply(c);
}

// Each replica's scene changes due before step `step`, on its replica of e.
void apply_batch_changes(const std::vector<Scenario>& scenarios, kdem::Engine& e, int step) {
  for (int r = 0; r < static_cast<int>(scenarios.size()); ++r)
    apply_changes(scenarios[r], step, [&](const Change& c) {
      if (c.walls)
        e.set_walls(r, c.wall_set);
      else
        e.set_outlet(r, c.outlet, c.below_y);
    });
}

struct Result {
  kdem::HostParticles state;  // sorted by id
  std::vector<double> kinetic;
  std::int64_t removed = 0;
  std::int64_t builds = 0;  // the replica's own list builds
  int count = 0;
};

kdem::HostParticles sorted_by_id(const kdem::HostParticles& p) {
  std::vector<std::size_t> order(p.size());
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return p.id[a] < p.id[b]; });
  kdem::HostParticles out;
  out.box_lo = p.box_lo;
  out.box_hi = p.box_hi;
  for (std::size_t k : order) {
    out.id.push_back(p.id[k]);
    out.type.push_back(p.type[k]);
    out.radius.push_back(p.radius[k]);
    out.mass.push_back(p.mass[k]);
    out.x.push_back(p.x[k]);
    out.v.push_back(p.v[k]);
    out.omega.push_back(p.omega[k]);
  }
  return out;
}

constexpr int kKineticEvery = 250;

Result run_single(const Scenario& s, int steps) {
  kdem::Engine e(s.options, s.particles, s.frozen);
  Result r;
  for (int k = 0; k < steps; ++k) {
    apply_changes(s, k, [&](const Change& c) {
      if (c.walls)
        e.set_walls(0, c.wall_set);
      else
        e.set_outlet(0, c.outlet, c.below_y);
    });
    e.step();
    if ((k + 1) % kKineticEvery == 0) r.kinetic.push_back(e.kinetic_energy(0));
  }
  r.state = sorted_by_id(e.snapshot(0));
  r.removed = e.stats().particles_removed;
  r.builds = e.list_builds(0);
  EXPECT_EQ(r.builds, e.stats().list_builds);
  r.count = e.total_particles();
  return r;
}

// The engine's replica specs of the scenarios, in their order.
std::vector<kdem::ReplicaSpec> batch_specs(const std::vector<Scenario>& scenarios) {
  std::vector<kdem::ReplicaSpec> specs;
  for (const Scenario& s : scenarios) specs.push_back({s.options, s.particles, s.frozen});
  return specs;
}

// All scenarios in one engine; `retire` >= 0 retires that replica before step
// `retire_step`.
std::vector<Result> run_batch(const std::vector<Scenario>& scenarios, int steps, int retire = -1,
                              int retire_step = -1, kdem::EngineStats* stats = nullptr) {
  kdem::Engine e(batch_specs(scenarios));
  const int n = static_cast<int>(scenarios.size());
  std::vector<Result> out(n);
  for (int k = 0; k < steps; ++k) {
    if (k == retire_step) e.retire(retire);
    apply_batch_changes(scenarios, e, k);
    e.step();
    if ((k + 1) % kKineticEvery == 0)
      for (int r = 0; r < n; ++r) out[r].kinetic.push_back(e.kinetic_energy(r));
  }
  for (int r = 0; r < n; ++r) {
    out[r].state = sorted_by_id(e.snapshot(r));
    out[r].removed = e.particles_removed(r);
    out[r].builds = e.list_builds(r);
    out[r].count = e.particle_count(r);
  }
  if (stats) *stats = e.stats();
  return out;
}

// Bit-identical (== also equates +0 and -0: the union kernel variant may add an
// exactly-zero torque to a frictionless replica's zero spin).
void expect_same(const Result& batch, const Result& single, const std::string& what) {
  SCOPED_TRACE(what);
  EXPECT_EQ(batch.count, single.count);
  EXPECT_EQ(batch.removed, single.removed);
  // Each replica rebuilds on its own trigger and schedule only (issue 38).
  EXPECT_EQ(batch.builds, single.builds);
  ASSERT_EQ(batch.state.size(), single.state.size());
  int mismatches = 0;
  std::int64_t first = -1;
  for (std::size_t i = 0; i < batch.state.size(); ++i) {
    ASSERT_EQ(batch.state.id[i], single.state.id[i]);
    int m = 0;
    for (int c = 0; c < 3; ++c) {
      m += batch.state.x[i][c] != single.state.x[i][c];
      m += batch.state.v[i][c] != single.state.v[i][c];
      m += batch.state.omega[i][c] != single.state.omega[i][c];
    }
    if (m > 0 && first < 0) first = batch.state.id[i];
    mismatches += m;
  }
  EXPECT_EQ(mismatches, 0) << "first differing particle id " << first;
  ASSERT_EQ(batch.kinetic.size(), single.kinetic.size());
  for (std::size_t k = 0; k < batch.kinetic.size(); ++k)
    EXPECT_EQ(batch.kinetic[k], single.kinetic[k]) << "kinetic energy after step " << (k + 1) * kKineticEvery;
}

// Every value of every replica, in hexadecimal floating point (exact).
std::string serialize(const std::vector<Result>& results) {
  std::string s;
  char buf[128];
  for (std::size_t r = 0; r < results.size(); ++r) {
    s += "replica " + std::to_string(r) + " removed " + std::to_string(results[r].removed) + "\n";
    const auto& p = results[r].state;
    for (std::size_t i = 0; i < p.size(); ++i) {
      s += std::to_string(p.id[i]);
      for (int c = 0; c < 3; ++c) {
        std::snprintf(buf, sizeof buf, " %a %a %a", p.x[i][c], p.v[i][c], p.omega[i][c]);
        s += buf;
      }
      s += "\n";
    }
    for (double e : results[r].kinetic) {
      std::snprintf(buf, sizeof buf, "%a\n", e);
      s += buf;
    }
  }
  return s;
}

constexpr int kSteps = 3000;

// Replica 3 is replica 0 again, at the same coordinates: the two interpenetrate
// completely, and must not feel each other. The other scenes fill the same box.
std::vector<Scenario> study() { return {frictional(), draining(), frictionless(), frictional()}; }

TEST(Replicas, EachReplicaEqualsItsSingleRun) {
  const std::vector<Scenario> scenarios = study();
  kdem::EngineStats stats;
  const std::vector<Result> batch = run_batch(scenarios, kSteps, -1, -1, &stats);
  for (std::size_t r = 0; r < scenarios.size(); ++r) {
    const Result single = run_single(scenarios[r], kSteps);
    expect_same(batch[r], single, "replica " + std::to_string(r));
  }
  // The scenes did what they are meant to: the outlets removed spheres, and the
  // replicas rebuilt at different steps (so the batch built more often than any one).
  EXPECT_GT(batch[0].removed, 0);
  EXPECT_GT(batch[1].removed, 5);
  EXPECT_EQ(batch[2].removed, 0);
  EXPECT_EQ(stats.particles_removed, batch[0].removed + batch[1].removed + batch[3].removed);
  std::int64_t most = 0;
  for (const Result& r : batch) most = std::max(most, r.builds);
  EXPECT_GT(stats.list_builds, most);
  // Friction made a difference (the comparisons are not vacuous).
  EXPECT_NE(batch[0].kinetic.back(), batch[2].kinetic.back());
  // The child process of OneThreadGivesTheSameBatch: hand the batch back.
  if (const char* out = std::getenv("KDEM_REPLICA_STATE_OUT")) {
    write_text(out, serialize(batch));
  } else {
#ifdef KDEM_TEST_BACKEND_NAME
    // For Backends.ReplicaBatchSameOn*: this backend's batch, compared with the
    // other backends' (tests/CMakeLists.txt), in KDEM_TEST_STATE_DIR where set
    // (scripts/device-check.sh runs the binary away from its build tree).
#define KDEM_STRINGIZE2(x) #x
#define KDEM_STRINGIZE(x) KDEM_STRINGIZE2(x)
    const char* dir = std::getenv("KDEM_TEST_STATE_DIR");
    write_text(
        std::string(dir ? dir : KDEM_BACKEND_STATE_DIR) + "/" KDEM_STRINGIZE(KDEM_TEST_BACKEND_NAME) ".txt",
        serialize(batch));
#endif
  }
}

// The same test on one thread, in a child process (Kokkos' thread count is fixed
// for a process); its batch must equal this process's, value for value.
TEST(Replicas, OneThreadGivesTheSameBatch) {
  if (std::getenv("KDEM_REPLICA_STATE_OUT")) GTEST_SKIP() << "child process";
  const fs::path dir = scratch_dir();
  const fs::path out = dir / "one_thread.txt";
  const CommandResult child = run_command(
      "OMP_NUM_THREADS=1 OMP_WAIT_POLICY=passive KDEM_REPLICA_STATE_OUT='" + out.string() + "' /proc/" +
          std::to_string(getpid()) + "/exe --gtest_filter=Replicas.EachReplicaEqualsItsSingleRun",
      dir);
  ASSERT_EQ(child.exit_code, 0) << child.output;
  const std::vector<Result> here = run_batch(study(), kSteps);
  const std::string one = read_text(out);
  ASSERT_FALSE(one.empty());
  EXPECT_TRUE(one == serialize(here)) << "the 1-thread batch differs from the " +
                                             std::to_string(kdem::compat::concurrency<kdem::ExecSpace>()) +
                                             "-thread batch";
}

TEST(Replicas, RetiringOneLeavesTheOthersBitIdentical) {
  const std::vector<Scenario> scenarios = {frictional(), draining(), frictionless()};
  const int steps = 2500;
  const std::vector<Result> batch = run_batch(scenarios, steps, /*retire=*/1, /*retire_step=*/700);
  expect_same(batch[0], run_single(scenarios[0], steps), "replica 0");
  expect_same(batch[2], run_single(scenarios[2], steps), "replica 2");
  EXPECT_EQ(batch[1].count, 0);
  EXPECT_EQ(batch[1].state.size(), 0u);
  EXPECT_EQ(batch[1].kinetic.back(), 0.0);
}

template <class View>
auto on_host(const View& v) {
  return Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), v);
}

// Replica r's pairs in the engine's list (kernels/segments.hpp) against a brute
// force search over its live rows at their positions of its last build: each row
// [offsets(i), offsets(i + 1)) holds the pairs within Ri + Rj + skin of it with a
// later row of the same replica, not both frozen, each once, with the reduced
// radius and mass of the law; its gather row holds exactly its pairs sorted by
// partner id. Every other slot below list.pairs is inert (the sentinel of its
// block with itself), and every row of the block past the live ones is dead.
void expect_segments_hold_their_pairs(const kdem::Engine& e, double skin) {
  const auto& dp = e.device_particles();
  const auto& dl = e.device_pairs();
  const auto x = on_host(dp.x_at_build);
  const auto radius = on_host(dp.radius);
  const auto mass = on_host(dp.mass);
  const auto id = on_host(dp.id);
  const auto flags = on_host(dp.flags);
  const auto offsets = on_host(dl.offsets), owner = on_host(dl.owner), partner = on_host(dl.partner);
  const auto reduced = on_host(dl.reduced);
  const auto g_offsets = on_host(dl.gather_offsets);
  const auto gather = on_host(dl.gather);
  std::vector<bool> claimed(static_cast<std::size_t>(dl.pairs), false);
  for (int r = 0; r < e.replicas(); ++r) {
    SCOPED_TRACE("replica " + std::to_string(r));
    const auto [b, end] = e.replica_range(r);
    const int block_end = r + 1 < e.replicas() ? e.replica_range(r + 1).first : dp.count;
    for (int i = end; i < block_end; ++i)
      EXPECT_EQ(flags(i), kdem::kFrozen | kdem::kGone) << "dead row " << i;
    std::set<std::pair<int, int>> expected, listed;
    std::vector<std::multiset<std::int64_t>> partners_of(end - b);
    for (int i = b; i < end; ++i)
      for (int j = i + 1; j < end; ++j) {
        double d2 = 0;
        for (int c = 0; c < 3; ++c) d2 += (x(i, c) - x(j, c)) * (x(i, c) - x(j, c));
        const double cut = radius(i) + radius(j) + skin;
        if (d2 <= cut * cut && !((flags(i) & kdem::kFrozen) && (flags(j) & kdem::kFrozen))) {
          expected.insert({i, j});
          partners_of[i - b].insert(id(j));
          partners_of[j - b].insert(id(i));
        }
      }
    for (int i = b; i < end; ++i)
      for (int k = offsets(i); k < offsets(i + 1); ++k) {
        ASSERT_LT(k, dl.pairs);
        claimed[k] = true;
        EXPECT_EQ(owner(k), i);
        EXPECT_TRUE(listed.insert({i, partner(k)}).second) << "pair listed twice";
        const int j = partner(k);
        const bool fi = flags(i) & kdem::kFrozen, fj = flags(j) & kdem::kFrozen;
        EXPECT_EQ(reduced(k, 0), radius(i) * radius(j) / (radius(i) + radius(j))) << "pair " << k;
        EXPECT_EQ(reduced(k, 1), fi ? mass(j) : (fj ? mass(i) : mass(i) * mass(j) / (mass(i) + mass(j))));
      }
    if (end > b) {
      EXPECT_GT(expected.size(), static_cast<std::size_t>(end - b)) << "several pairs per sphere";
    }
    EXPECT_EQ(listed, expected);
    for (int i = b; i < end; ++i) {
      std::multiset<std::int64_t> seen;
      for (int q = g_offsets(i); q < g_offsets(i + 1); ++q) {
        seen.insert(static_cast<std::int64_t>(gather(q) >> 32));
        if (q > g_offsets(i)) {
          EXPECT_LT(gather(q - 1), gather(q)) << "gather row " << i << " not sorted";
        }
        const int code = static_cast<int>(gather(q) & 0xffffffffu), pair = code / 2;
        EXPECT_EQ(code % 2 == 0 ? owner(pair) : partner(pair), i) << "gather entry of another particle";
      }
      EXPECT_EQ(seen, partners_of[i - b]) << "gather row of particle " << i;
    }
  }
  int inert_bad = 0;
  for (int k = 0; k < dl.pairs; ++k)
    if (!claimed[k]) inert_bad += owner(k) != partner(k) || radius(owner(k)) != 0.0;
  EXPECT_EQ(inert_bad, 0) << "slots outside every live row must be inert";
}

// The segments after set-up (every replica built) and after replicas rebuilt on
// their own triggers, an outlet emptied rows and one replica was retired.
TEST(Replicas, EachSegmentHoldsItsReplicasPairs) {
  const std::vector<Scenario> scenarios = study();
  kdem::Engine e(batch_specs(scenarios));
  e.setup();
  {
    SCOPED_TRACE("after set-up");
    expect_segments_hold_their_pairs(e, scenarios[0].options.skin);
  }
  for (int k = 0; k < 2500; ++k) {
    if (k == 1800) e.retire(2);
    apply_batch_changes(scenarios, e, k);
    e.step();
  }
  EXPECT_GT(e.particles_removed(0), 0) << "the outlet must have emptied rows";
  EXPECT_NE(e.list_builds(0), e.list_builds(1)) << "the replicas must rebuild on their own triggers";
  SCOPED_TRACE("after 2500 steps");
  expect_segments_hold_their_pairs(e, scenarios[0].options.skin);
}

// Each replica continued from a saved single-run state (as a study's drains from
// shared piles are): a batch restored with restore_replicas equals each state
// restored alone, bit for bit, and every replica keeps its own step count.
TEST(Replicas, ABatchRestoredFromStatesEqualsEachStateRestoredAlone) {
  const std::vector<Scenario> scenarios = {frictional(), frictionless(), draining()};
  std::vector<kdem::EngineState> states;
  const int before[3] = {700, 400, 900};  // different steps, as piles settle for different times
  for (std::size_t r = 0; r < scenarios.size(); ++r) {
    kdem::Engine e(scenarios[r].options, scenarios[r].particles, scenarios[r].frozen);
    for (int k = 0; k < before[r]; ++k) e.step();
    states.push_back(e.save_state());
  }
  EXPECT_FALSE(states[0].pair_a.empty()) << "the frictional state carries pair shear history";
  const int steps = 1500;
  std::vector<kdem::ReplicaSpec> specs;
  for (std::size_t r = 0; r < scenarios.size(); ++r)
    specs.push_back({scenarios[r].options, states[r].particles, scenarios[r].frozen});
  kdem::Engine batch(specs);
  batch.restore_replicas(states);
  for (int k = 0; k < steps; ++k) batch.step();
  EXPECT_EQ(batch.current_step(), steps);
  for (std::size_t r = 0; r < scenarios.size(); ++r) {
    kdem::Engine single(scenarios[r].options, states[r].particles, scenarios[r].frozen);
    single.restore_state(states[r]);
    for (int k = 0; k < steps; ++k) single.step();
    EXPECT_EQ(single.current_step(), before[r] + steps);
    Result a, b;
    a.state = sorted_by_id(batch.snapshot(static_cast<int>(r)));
    a.count = batch.particle_count(static_cast<int>(r));
    a.kinetic = {batch.kinetic_energy(static_cast<int>(r))};
    b.state = sorted_by_id(single.snapshot(0));
    b.count = single.total_particles();
    b.kinetic = {single.kinetic_energy(0)};
    expect_same(a, b, "replica " + std::to_string(r));
  }
  // A state that is not the replica's is refused.
  std::vector<kdem::EngineState> wrong = states;
  std::swap(wrong[0], wrong[1]);
  kdem::Engine other(specs);
  EXPECT_THROW(other.restore_replicas(wrong), std::runtime_error);
}

TEST(Replicas, RetiringBeforeTheFirstStepAndRetiredQueries) {
  const std::vector<kdem::ReplicaSpec> specs = batch_specs({frictionless(), frictional()});
  kdem::Engine e(specs);
  EXPECT_EQ(e.replicas(), 2);
  EXPECT_EQ(e.particle_count(0), static_cast<int>(specs[0].particles.size()));
  e.retire(0);
  EXPECT_TRUE(e.retired(0));
  EXPECT_FALSE(e.retired(1));
  for (int k = 0; k < 200; ++k) e.step();
  EXPECT_EQ(e.particle_count(0), 0);
  EXPECT_EQ(e.particle_count(1), e.total_particles());
  EXPECT_EQ(e.particles_removed(1), 0);
  EXPECT_EQ(e.stats().particles_removed, 0);  // retiring is not an outlet removal
  kdem::Engine single(specs[1].options, specs[1].particles, specs[1].frozen_types);
  for (int k = 0; k < 200; ++k) single.step();
  EXPECT_EQ(e.kinetic_energy(1), single.kinetic_energy(0));
  // Ids: replica 1's are offset on the device and translated back in snapshots.
  EXPECT_GT(e.id_offset(1), 0);
  const kdem::HostParticles s = sorted_by_id(e.snapshot(1));
  EXPECT_EQ(s.id.front(), 1);
}

TEST(Replicas, AFailingReplicaIsNamed) {
  // Two spheres of replica 2, high above its pile, 0.1 apart and approaching at
  // 600: within a few steps their overlap passes the limit (0.5 of the radius).
  Scenario bad = frictionless();
  bad.particles.x[40][1] = 500.0;
  bad.particles.x[41] = bad.particles.x[40];
  bad.particles.x[41][1] += 1.1;
  bad.particles.v[40] = {0.0, 300.0, 0.0};
  bad.particles.v[41] = {0.0, -300.0, 0.0};
  kdem::Engine e(batch_specs({frictional(), draining(), bad}));
  try {
    for (int k = 0; k < 200; ++k) e.step();
    FAIL() << "no error";
  } catch (const kdem::SimulationError& err) {
    const std::string what = err.what();
    EXPECT_NE(what.find("replica 2:"), std::string::npos) << what;
    EXPECT_NE(what.find("particles id 41 and 42"), std::string::npos) << what;
  }
}

// The same placed overlapping from the start: the replica's input is at fault
// (an InputError naming the replica), not a step.
TEST(Replicas, AReplicaStartingOverlappedIsBadInput) {
  Scenario bad = frictionless();
  // Two spheres 0.3 apart (overlap 0.7 of the radius, the limit is 0.5).
  bad.particles.x[40] = bad.particles.x[41];
  bad.particles.x[40][1] += 0.3;
  kdem::Engine e(batch_specs({frictional(), draining(), bad}));
  try {
    e.step();
    FAIL() << "no error";
  } catch (const kdem::InputError& err) {
    const std::string what = err.what();
    EXPECT_NE(what.find("initial state of replica 2"), std::string::npos) << what;
    EXPECT_NE(what.find("particles id"), std::string::npos) << what;
  }
}

TEST(Replicas, ABatchSharesItsTimestep) {
  Scenario other = frictionless();
  other.options.dt = 2e-4;
  EXPECT_THROW(kdem::Engine e(batch_specs({frictional(), other})), std::invalid_argument);
}

}  // namespace
