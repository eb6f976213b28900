// Extreme cases, each with a defined outcome (correct physics or a clear error;
// never a crash, a hang or a silent NaN): mu = 0, mu = 1e6, gamma_n = 0, impacts
// that drive the overlap towards the radius, spheres flying far apart without
// walls, all spheres frozen, zero spheres, radius ratios of 40. The clogging hopper
// is HopperClog.NarrowOpeningClogsWithinTheClogTime in test_hopper.cpp.
// Every loop has a bounded step count.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "contact_util.hpp"
#include "kdem/stability.hpp"
#include "test_util.hpp"

namespace {

using kdem_test::kUnitDensity;
namespace fs = kdem_test::fs;

kdem::ContactParams law(double gamma_n, double mu, double gamma_t = 0.0, double kn = 2e5) {
  kdem::ContactParams c;
  c.kn = kn;
  c.kt = 2.0 / 7.0 * kn;
  c.gamma_n = gamma_n;
  c.gamma_t = gamma_t;
  c.mu = mu;
  return c;
}

kdem::EngineOptions floor_options(const kdem::ContactParams& c, double dt, double g) {
  kdem::EngineOptions o;
  o.dt = dt;
  o.contact = c;
  o.gravity[1] = -g;
  o.walls.count = 1;
  o.walls.wall[0].axis = 1;
  o.walls.wall[0].has_lo = true;
  o.walls.wall[0].lo = 0.0;
  o.walls.wall[0].contact = c;
  return o;
}

kdem::HostParticles one_sphere(std::array<double, 3> x, std::array<double, 3> v,
                               std::array<double, 3> w = {}) {
  kdem::HostParticles p;
  p.push(1, 1, 1.0, kUnitDensity, x);
  p.v[0] = v;
  p.omega[0] = w;
  p.box_lo = {-5, -5, -5};
  p.box_hi = {5, 5, 5};
  return p;
}

// mu = 0: the tangential force is scaled to zero (LAMMPS' Coulomb rescale with a
// zero limit), so an oblique wall impact leaves the tangential velocity and the spin
// exactly as they were, with or without tangential damping; a pair impact as well
// leaves every spin exactly unchanged (no torque).
TEST(Extreme, FrictionlessObliqueImpactKeepsTangentialVelocityAndSpin) {
  for (double gamma_t : {0.0, 100.0}) {
    const std::array<double, 3> v0{2.0, -1.0, 0.5}, w0{1.0, -2.0, 3.0};
    kdem::Engine e(floor_options(law(50.0, 0.0, gamma_t), 1e-4, 0.0), one_sphere({0, 0.5001, 0}, v0, w0), {});
    e.setup();
    long inside = 0;
    for (int n = 0; n < 2000; ++n) {
      e.step();
      const kdem::HostParticles s = e.snapshot(0);
      inside += s.x[0][1] < s.radius[0];
      EXPECT_EQ(s.v[0][0], v0[0]);
      EXPECT_EQ(s.v[0][2], v0[2]);
      EXPECT_EQ(s.omega[0], w0);
      if (n == 1999) {
        EXPECT_GT(s.v[0][1], 0.5);  // it did bounce
      }
    }
    EXPECT_GT(inside, 100) << gamma_t;
  }
  kdem::HostParticles p;
  p.push(1, 1, 1.0, kUnitDensity, {-0.6, 0.0, 0.0});
  p.push(2, 1, 1.0, kUnitDensity, {0.6, 0.4, 0.0});
  p.v[0] = {1.0, 0.0, 0.2};
  p.v[1] = {-1.0, 0.0, 0.0};
  p.omega[0] = {0.0, 0.0, 5.0};
  p.omega[1] = {1.0, 0.0, 0.0};
  kdem::EngineOptions o;
  o.dt = 1e-4;
  o.contact = law(50.0, 0.0);
  kdem::Engine e(o, p, {});
  e.setup();
  for (int n = 0; n < 3000; ++n) e.step();
  const kdem::HostParticles s = e.snapshot(0);
  for (std::size_t i = 0; i < 2; ++i) EXPECT_EQ(s.omega[i], p.omega[s.id[i] - 1]);
  EXPECT_LT(s.v[s.id[0] == 1 ? 0 : 1][0], 1.0);  // they collided
}

// mu = 1e6: the Coulomb limit never acts: a sphere sliding on a floor under gravity
// (v_x = 1, no spin) is held at once by the tangential spring-dashpot (gamma_t =
// 2000: damping ratio ~0.9 for its frequency 52) and rolls without slip; with
// angular momentum about the contact point, I w_z - m R v_x, conserved (exactly, by
// the engine's lever arm R) this is rigid-body sticking: v_x = 5/7, u = v_x + R w_z = 0.
// With mu = 0.3 the same sphere still slides at that time (u = 1 - 3.5 mu g t = 0.69).
TEST(Extreme, HugeFrictionSticksAndRollsWithoutSlip) {
  const double g = 1.0, kn = 2e5, R = 0.5, m = 1.0;
  const double delta = std::pow(m * g / (kn * std::sqrt(R)), 2.0 / 3.0);  // at rest on the floor
  for (double mu : {1e6, 0.3}) {
    kdem::Engine e(floor_options(law(50.0, mu, 2000.0), 1e-4, g), one_sphere({0, R - delta, 0}, {1.0, 0, 0}),
                   {});
    e.setup();
    for (int n = 0; n < 3000; ++n) e.step();
    const kdem::HostParticles s = e.snapshot(0);
    ASSERT_TRUE(kdem_test::all_finite(s));
    const double u = s.v[0][0] + R * s.omega[0][2];
    const double l = 0.4 * m * R * R * s.omega[0][2] - m * R * s.v[0][0];
    std::printf("mu %g: v_x %.9f (5/7 = %.9f), slip u %.3e, L/L0 - 1 %.2e, y %.9f\n", mu, s.v[0][0],
                5.0 / 7.0, u, l / (-m * R) - 1.0, s.x[0][1]);
    EXPECT_NEAR(l, -m * R * 1.0, 1e-12);
    EXPECT_NEAR(s.x[0][1], R - delta, 1e-3 * delta);  // still resting on the floor
    if (mu > 1.0) {
      EXPECT_NEAR(u, 0.0, 1e-4);
      EXPECT_NEAR(s.v[0][0], 5.0 / 7.0, 1e-4);
    } else {
      EXPECT_NEAR(u, 1.0 - 3.5 * mu * g * 0.3, 2e-3);
    }
  }
}

// gamma_n = 0: elastic. A head-on pair at dt = t_c / 200 rebounds with e = 1 within
// (pi / 200)^2 / 16 = 1.5e-5 (test_stiffness.cpp), and a ball bouncing on an elastic
// floor under gravity keeps its energy (kinetic + m g y + Hertz wall energy) over
// five bounces to the same per-contact bound, not accumulating.
TEST(Extreme, ElasticContactRestitutionOneAndEnergyConserved) {
  const kdem_test::Sphere unit{1.0, kUnitDensity};
  const double v = 1.0, tc = kdem_test::hertz_time_constant() * kdem_test::hertz_peak(2e5, 0.5, 0.25, v) / v;
  const kdem_test::HeadOn k = kdem_test::head_on(unit, unit, false, law(0.0, 0.5), v, tc / 200);
  std::printf("elastic pair at t_c/200: 1 - e = %.3e\n", 1.0 - k.restitution);
  EXPECT_NEAR(k.restitution, 1.0, std::pow(kdem_test::kPi / 200, 2) / 16);

  const double h = 0.5, g = 1.0, vi = std::sqrt(2 * g * h);
  const double dt = kdem::estimate_timestep(law(0.0, 0.5), 1.0, 0.5, vi, 0.02).advised_dt;
  kdem::Engine e(floor_options(law(0.0, 0.5), dt, g), one_sphere({0, 0.5 + h, 0}, {0, 0, 0}), {});
  e.setup();
  const double e0 = kdem_test::elastic_energy(e.snapshot(0), 2e5, 1e9, g);
  double worst = 0.0;
  int bounces = 0;
  bool was_inside = false;
  for (long n = 0; n < std::lround(5 * 2 * std::sqrt(2 * h / g) / dt); ++n) {
    e.step();
    const kdem::HostParticles s = e.snapshot(0);
    worst = std::max(worst, std::abs(kdem_test::elastic_energy(s, 2e5, 1e9, g) - e0) / e0);
    const bool inside = s.x[0][1] < 0.5;
    bounces += was_inside && !inside;
    was_inside = inside;
  }
  std::printf("bouncing ball: %d bounces, max |E - E0| / E0 = %.3e\n", bounces, worst);
  EXPECT_GE(bounces, 4);
  EXPECT_LT(worst, std::pow(kdem_test::kPi / 50, 2) / 8 * 0.1);  // contact energy is < 10% of E0
}

// Overlap towards the radius. Relative speed 50: the Hertz peak is 0.379 of the
// radius; at dt = "auto" for that speed the run is correct (peak overlap as Hertz,
// e = 1) and stays below safety.max_overlap_fraction = 0.5. Relative speed 200: the
// peak would exceed the radius; the run stops with a SimulationError naming the
// overlap and the pair, both at dt = "auto" for the real speed and at a dt
// estimated for a max_speed 200 times too low (through `kdem run`, exit 3, no NaN).
TEST(Extreme, OverlapTowardsTheRadius) {
  const kdem_test::Sphere unit{1.0, kUnitDensity};
  {
    const double v = 50.0;
    const double dt = kdem::estimate_timestep(law(0.0, 0.5), 0.5, 0.25, v, 0.02).advised_dt;
    const kdem_test::HeadOn k = kdem_test::head_on(unit, unit, false, law(0.0, 0.5), v, dt);
    const double dmax = kdem_test::hertz_peak(2e5, 0.5, 0.25, v);
    std::printf("v = 50: peak %.6f R (Hertz %.6f R), e %.8f\n", k.peak / 0.5, dmax / 0.5, k.restitution);
    EXPECT_NEAR(dmax / 0.5, 0.379, 0.001);
    EXPECT_NEAR(k.peak / dmax, 1.0, std::pow(kdem_test::kPi / 50, 2) / 4);
    EXPECT_NEAR(k.restitution, 1.0, std::pow(kdem_test::kPi / 50, 2) / 16);
  }
  const double v = 200.0;
  const double dt = kdem::estimate_timestep(law(50.0, 0.5), 0.5, 0.25, v, 0.02).advised_dt;
  try {
    kdem_test::head_on(unit, unit, false, law(50.0, 0.5), v, dt, 100000);
    ADD_FAILURE() << "no error at relative speed 200";
  } catch (const kdem::SimulationError& err) {
    const std::string m = err.what();
    EXPECT_NE(m.find("exceeds safety.max_overlap_fraction = 0.5"), std::string::npos) << m;
    EXPECT_NE(m.find("particles id 1 and 2"), std::string::npos) << m;
  }
  const fs::path dir = kdem_test::scratch_dir();
  kdem::HostParticles p;
  p.push(1, 1, 1.0, kUnitDensity, {-1.0, 0.0, 0.0});
  p.push(2, 1, 1.0, kUnitDensity, {1.0, 0.0, 0.0});
  p.v[0] = {100.0, 0, 0};
  p.v[1] = {-100.0, 0, 0};
  p.box_lo = {-5, -5, -5};
  p.box_hi = {5, 5, 5};
  kdem::write_lammps_data((dir / "fast.data").string(), p);
  kdem_test::write_text(
      dir / "scene.toml",
      kdem_test::particle_scene("dt = \"auto\"\nmax_speed = 1.0\ntime = 0.1\n", "fast.data", "", 1));
  const auto r = kdem_test::run_kdem(dir, "run scene.toml");
  EXPECT_EQ(r.exit_code, 3) << r.output;
  EXPECT_NE(r.output.find("particles id 1 and 2"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("safety.max_overlap_fraction"), std::string::npos) << r.output;
  const std::string dump = kdem_test::read_text(dir / "out" / "traj.dump");
  EXPECT_EQ(dump.find("nan"), std::string::npos);
  EXPECT_EQ(dump.find("inf"), std::string::npos);
}

// No walls: spheres fly apart at speed 1e4 to 1e4 diameters, and one frozen sphere
// sits at 1e12. The bin grid spans the particle bounds with at most max(8 N, 2^16)
// cells (widened beyond that), so memory and time per rebuild stay bounded (a list
// rebuild every step here); positions follow x0 + v t to rounding (each step adds
// dt v to x: n steps, n ulp(|x|) at most), and a pair colliding near the origin
// meanwhile is still found (cells stay >= 2 Rmax + skin): it rebounds elastically.
TEST(Extreme, SpheresFlyingFarApartWithoutWalls) {
  kdem::HostParticles p;
  const std::array<double, 3> dirs[4] = {{1, 0, 0}, {0, 1, 0}, {0, 0, -1}, {-0.6, -0.8, 0}};
  for (int k = 0; k < 4; ++k) {
    p.push(k + 1, 1, 1.0, kUnitDensity, {3.0 * dirs[k][0], 3.0 * dirs[k][1], 3.0 * dirs[k][2]});
    for (int c = 0; c < 3; ++c) p.v[k][c] = 1e4 * dirs[k][c];
  }
  p.push(5, 1, 1.0, kUnitDensity, {-0.6, 0.0, 5.0});
  p.push(6, 1, 1.0, kUnitDensity, {0.6, 0.0, 5.0});
  p.v[4] = {0.5, 0, 0};
  p.v[5] = {-0.5, 0, 0};
  p.push(7, 2, 1.0, kUnitDensity, {1e12, 0.0, 0.0});
  p.box_lo = {-10, -10, -10};
  p.box_hi = {10, 10, 10};
  kdem::EngineOptions o;
  o.dt = 4e-4;
  o.contact = law(0.0, 0.5);
  kdem::Engine e(o, p, {2});
  e.setup();
  const long steps = 2500;
  for (long n = 0; n < steps; ++n) e.step();
  const kdem::HostParticles s = e.snapshot(0);
  ASSERT_EQ(s.size(), 7u);
  const double t = steps * o.dt;
  for (std::size_t i = 0; i < s.size(); ++i) {
    const int k = static_cast<int>(s.id[i]) - 1;
    if (k >= 4) continue;
    for (int c = 0; c < 3; ++c) {
      const double exact = p.x[k][c] + p.v[k][c] * t;
      EXPECT_NEAR(s.x[i][c], exact, steps * 2.3e-16 * (std::abs(exact) + 3.0)) << "id " << k + 1;
      EXPECT_EQ(s.v[i][c], p.v[k][c]);
    }
  }
  for (std::size_t i = 0; i < s.size(); ++i) {
    if (s.id[i] == 5) {
      EXPECT_NEAR(s.v[i][0], -0.5, 1e-3);  // rebounded
    }
    if (s.id[i] == 7) {
      EXPECT_EQ(s.x[i][0], 1e12);
    }
  }
  EXPECT_GT(e.stats().list_builds, steps / 2);
}

// All spheres frozen: nothing moves, no contacts are evaluated among them (LAMMPS
// fix freeze), gravity and walls do not act, forces are zero; through `kdem run` the
// dump repeats the initial state and the run ends ok.
TEST(Extreme, AllFrozenNothingMoves) {
  const fs::path dir = kdem_test::scratch_dir();
  kdem::HostParticles p;
  p.push(1, 1, 1.0, kUnitDensity, {0.5, 0.3, 0.5});  // into the floor
  p.push(2, 1, 1.0, kUnitDensity, {1.3, 0.5, 0.5});  // overlapping 1
  p.v[0] = {1.0, 0.0, 0.0};
  p.box_lo = {-5, -5, -5};
  p.box_hi = {5, 5, 5};
  kdem::Engine e(floor_options(law(50.0, 0.5), 1e-4, 1.0), p, {1});
  e.setup();
  for (int n = 0; n < 200; ++n) e.step();
  const kdem::HostParticles s = e.snapshot(0);
  for (std::size_t i = 0; i < 2; ++i) EXPECT_EQ(s.x[i], p.x[s.id[i] - 1]);
  EXPECT_EQ(e.kinetic_energy(0), 0.0);
  EXPECT_EQ(e.stats().pairs, 0);
  const kdem::EngineState st = e.save_state();
  for (const auto& f : st.force) EXPECT_EQ(f, (std::array<double, 3>{0, 0, 0}));

  kdem::write_lammps_data((dir / "frozen.data").string(), p);
  kdem_test::write_text(dir / "scene.toml",
                        kdem_test::particle_scene("dt = \"auto\"\nsteps = 100\n", "frozen.data",
                                                  "frozen_types = [1]\n[gravity]\ng = [0.0, -1.0, 0.0]\n"
                                                  "[[walls]]\nplane = \"y\"\nlo = 0.0\n",
                                                  50));
  const auto r = kdem_test::run_kdem(dir, "run scene.toml");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const auto frames = kdem_test::read_dump(dir / "out" / "traj.dump");
  ASSERT_EQ(frames.size(), 3u);
  EXPECT_EQ(kdem_test::max_relative_difference(frames.front(), frames.back()), 0.0);
}

// Zero spheres: LAMMPS runs a system with 0 atoms, and so does kdem: an empty data
// file runs cleanly (dt = "auto" included: the estimate falls back to a unit sphere),
// and so does a run whose spheres all leave through the outlet midway: the steps go
// on with N = 0, frames with 0 atoms, summary ok, and a final data file that reads back.
TEST(Extreme, ZeroParticlesRunCleanly) {
  {
    kdem::EngineOptions o;
    kdem::Engine e(o, kdem::HostParticles{}, {});
    e.setup();
    for (int n = 0; n < 10; ++n) e.step();
    EXPECT_EQ(e.total_particles(), 0);
    EXPECT_EQ(e.kinetic_energy(0), 0.0);
    EXPECT_EQ(e.snapshot(0).size(), 0u);
  }
  const fs::path dir = kdem_test::scratch_dir();
  kdem::HostParticles empty;
  empty.box_lo = {0, 0, 0};
  empty.box_hi = {10, 10, 10};
  kdem::write_lammps_data((dir / "empty.data").string(), empty);
  kdem::HostParticles falling;
  for (int k = 0; k < 3; ++k) {
    falling.push(k + 1, 1, 1.0, kUnitDensity, {1.5 * k, 1.0, 0.0});
    falling.v[k] = {0.0, -5.0 * (k + 1), 0.0};
  }
  falling.box_lo = {-5, -5, -5};
  falling.box_hi = {5, 5, 5};
  kdem::write_lammps_data((dir / "falling.data").string(), falling);
  kdem_test::write_text(dir / "scene.toml", R"([run]
dt = "auto"
time = 1.0
[particles]
data = "empty.data"
[gravity]
g = [0.0, -1.0, 0.0]
[outlet]
below_y = -1.0
[output]
dump = "traj.dump"
dump_every = 100
final_data = "final.data"
)");
  for (const char* data : {"empty.data", "falling.data"}) {
    SCOPED_TRACE(data);
    const std::string out = std::string("out_") + data;
    const auto r = kdem_test::run_kdem(
        dir, std::string("run scene.toml --set particles.data='\"") + data + "\"' --set output.dir=" + out);
    ASSERT_EQ(r.exit_code, 0) << r.output;
    const std::string summary = kdem_test::read_text(dir / out / "summary.json");
    EXPECT_NE(summary.find("\"status\": \"ok\""), std::string::npos) << summary;
    EXPECT_NE(summary.find("\"particles\": 0,"), std::string::npos) << summary;
    const auto frames = kdem_test::read_dump(dir / out / "traj.dump");
    ASSERT_FALSE(frames.empty());
    EXPECT_TRUE(frames.back().atoms.empty());
    EXPECT_EQ(kdem::read_lammps_data((dir / out / "final.data").string()).size(), 0u);
    if (std::string(data) == "falling.data") {
      EXPECT_NE(summary.find("\"particles_removed\": 3,"), std::string::npos) << summary;
      EXPECT_EQ(frames.front().atoms.size(), 3u);
    }
  }
}

// Radius ratio 40 (d = 0.05 on d = 2, same density: mass ratio 64000). The list
// bins with the largest diameter, so the pair is found; the law uses R* = r R /
// (r + R) and meff = m (frozen partner) or m M / (m + M).
// (a) The small sphere resting on the big frozen one under gravity, damped to rest
//     (gamma_n = 1e6: decay rate 123 against the oscillation's 770 rad/s), sits at
//     delta = (m g / (kn sqrt(R*)))^(2/3) = 2.5e-6 (0.0001 of its radius).
// (b) Head-on impacts of the small sphere on the big one, frozen and mobile, at
//     dt = t_c / 50 for that pair, gamma_n set for beta = 0.3: restitution as the
//     reference for that beta(R*, meff), within the sweep's tolerance (pi / 50)^2 / 16.
TEST(Extreme, VeryDifferentRadii) {
  const kdem_test::Sphere small{0.05, kUnitDensity}, big{2.0, kUnitDensity};
  const double r = 0.025, R = 1.0, reff = r * R / (r + R), g = 1.0;
  {
    kdem::HostParticles p;
    p.push(1, 1, small.diameter, small.density, {0.0, R + r, 0.0});
    p.push(2, 2, big.diameter, big.density, {0.0, 0.0, 0.0});
    p.box_lo = {-5, -5, -5};
    p.box_hi = {5, 5, 5};
    kdem::EngineOptions o;
    o.dt = 1e-4;
    o.skin = 0.01;
    o.contact = law(1e6, 0.5);
    o.gravity[1] = -g;
    kdem::Engine e(o, p, {2});
    e.setup();
    for (int n = 0; n < 2000; ++n) e.step();
    const kdem::HostParticles s = e.snapshot(0);
    const int i = s.id[0] == 1 ? 0 : 1;
    const double delta = R + r - s.x[i][1];
    const double expected = std::pow(p.mass[0] * g / (2e5 * std::sqrt(reff)), 2.0 / 3.0);
    std::printf("resting: delta %.9e, expected %.9e (rel %.2e), v %.2e\n", delta, expected,
                delta / expected - 1, s.v[i][1]);
    EXPECT_NEAR(delta / expected, 1.0, 1e-6);
    EXPECT_EQ(s.x[i][0], 0.0);
  }
  const double v = 1.0, tol = std::pow(kdem_test::kPi / 50.0, 2) / 16.0;
  for (bool frozen : {true, false}) {
    kdem::ContactParams c = law(50.0, 0.5);
    const double ms = small.density * kdem_test::kPi * std::pow(small.diameter, 3) / 6;
    const double mb = big.density * kdem_test::kPi * std::pow(big.diameter, 3) / 6;
    const double meff = frozen ? ms : ms * mb / (ms + mb);
    c.gamma_n = 0.3 * v / (std::sqrt(reff) * std::pow(kdem_test::hertz_peak(2e5, meff, reff, v), 1.5));
    const double dt = kdem::estimate_timestep(c, meff, reff, v, 0.02).advised_dt;
    const kdem_test::HeadOn k = kdem_test::head_on(small, big, frozen, c, v, dt);
    const kdem_test::Rebound ref =
        kdem_test::hertz_rebound(kdem_test::hertz_beta(2e5, c.gamma_n, meff, reff, v), 200000);
    std::printf("small on big (%s): meff %.6e reff %.6f, e kdem %.8f ref %.8f (diff %.2e, tol %.2e)\n",
                frozen ? "frozen" : "mobile", k.meff, k.reff, k.restitution, ref.restitution,
                k.restitution - ref.restitution, tol);
    EXPECT_NEAR(k.meff / meff, 1.0, 1e-12);
    EXPECT_NEAR(k.restitution, ref.restitution, tol) << frozen;
    EXPECT_LT(ref.restitution, 1.0 - 10 * tol);  // the damping matters at this beta
    EXPECT_TRUE(k.finite);
  }
}

}  // namespace
