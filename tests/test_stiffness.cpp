// The stiffness sweep: kn from 2e5 (the study's) to 2e9 (steel-like) at the
// advised dt (run.dt = "auto": dt_fraction = 1/50 of the Hertz contact time).
// (a) Restitution of a head-on collision against the dimensionless reference of
//     the same law (tests/contact_util.hpp) with one tolerance for the whole sweep.
// (b) Energy of an elastic, frictionless dense box: bounded, by one bound for all kn.
// (c) A dt above the stable limit is refused (InputError naming run.dt and the
//     limit), and forced through (run.force_dt) it stops with a SimulationError
//     before any garbage or NaN is written.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>
#include <string>
#include <vector>

#include "contact_util.hpp"
#include "kdem/stability.hpp"
#include "test_util.hpp"

namespace {

using kdem_test::hertz_time_constant;
using kdem_test::kUnitDensity;

const double kSweep[] = {2e5, 2e6, 2e7, 2e8, 2e9};

kdem::ContactParams law(double kn, double gamma_n, double mu = 0.0) {
  kdem::ContactParams c;
  c.kn = kn;
  c.kt = 2.0 / 7.0 * kn;
  c.gamma_n = gamma_n;
  c.gamma_t = 0.0;
  c.mu = mu;
  return c;
}

// The scene-level estimate (what run.dt = "auto" uses) for particles p.
kdem::TimestepEstimate auto_dt(const kdem::ContactParams& c, const kdem::HostParticles& p,
                               const kdem::WallSet* walls = nullptr) {
  kdem::Scene s;
  s.contact = c;
  if (walls)
    for (int w = 0; w < walls->count; ++w) s.walls.push_back(walls->wall[w]);
  s.run.dt_auto = true;
  return kdem::scene_timestep(s, p);
}

// Two unit spheres (d = 1, m = 1) approaching at relative speed v, as head_on sets them up.
kdem::HostParticles unit_pair(double v) {
  kdem::HostParticles p;
  p.push(1, 1, 1.0, kUnitDensity, {-0.6, 0.0, 0.0});
  p.push(2, 1, 1.0, kUnitDensity, {0.6, 0.0, 0.0});
  p.v[0] = {0.5 * v, 0.0, 0.0};
  p.v[1] = {-0.5 * v, 0.0, 0.0};
  p.box_lo = {-5, -5, -5};
  p.box_hi = {5, 5, 5};
  return p;
}

// The reference is converged (doubling its resolution moves e by < 1e-8, far
// below the 2.5e-4 tolerance used below) and is Hertz theory for beta = 0.
TEST(Stiffness, ReferenceIsConvergedAndHertzian) {
  const kdem_test::Rebound elastic = kdem_test::hertz_rebound(0.0, 400000);
  EXPECT_NEAR(elastic.restitution, 1.0, 1e-9);
  EXPECT_NEAR(elastic.duration, hertz_time_constant(), 1e-6);
  EXPECT_NEAR(elastic.peak, 1.0, 1e-9);
  EXPECT_NEAR(hertz_time_constant(), 2.9432752, 1e-7);
  for (double beta : {0.02, 0.2, 1.0}) {
    const auto a = kdem_test::hertz_rebound(beta, 200000), b = kdem_test::hertz_rebound(beta, 400000);
    EXPECT_NEAR(a.restitution, b.restitution, 1e-8) << beta;
    EXPECT_LT(b.restitution, 1.0 - beta / 10) << beta;  // the damping dissipates
  }
}

// run.dt = "auto" is dt_fraction t_c for the lightest, smallest pair at twice the
// fastest initial speed: for the unit pair at relative speed v, exactly t_c(v) / 50,
// t_c = 2.9432752 D / v, D the Hertz peak of meff = 1/2, R* = 1/4; and the stable
// limit is above it by the same factor for every kn (both scale as kn^(-2/5)).
TEST(Stiffness, AdvisedDtIsAFiftiethOfTheContactTimeForEveryKn) {
  const double v = 1.0;
  double ratio0 = 0.0;
  for (double kn : kSweep) {
    const kdem::TimestepEstimate e = auto_dt(law(kn, 0.0), unit_pair(v));
    const double tc = hertz_time_constant() * kdem_test::hertz_peak(kn, 0.5, 0.25, v) / v;
    EXPECT_NEAR(e.contact_time / tc, 1.0, 1e-6) << kn;
    EXPECT_NEAR(e.advised_dt / (tc / 50.0), 1.0, 1e-6) << kn;
    if (ratio0 == 0.0) ratio0 = e.stable_dt / e.advised_dt;
    EXPECT_NEAR(e.stable_dt / e.advised_dt, ratio0, 1e-9 * ratio0) << kn;
  }
  EXPECT_GT(ratio0, 10.0);  // the advised dt is well inside the stable limit
}

// (a) Restitution over the sweep. Three dampings: gamma_n = 0 (e = 1 exactly, and
// t_c analytic); the study's gamma_n = 50 (beta falls as kn^(-3/5), so e rises
// towards 1 with kn: LAMMPS' law, reproduced); and gamma_n scaled as kn^(3/5) to hold
// beta = 0.3 (e = 0.744 for every kn). Tolerance, the same for all kn since dt/t_c is:
// velocity Verlet's energy error over a contact is ~ (w dt)^2 / 8, w = pi / t_c, and
// e = sqrt(E_out / E_in), so |e - e_ref| <= (pi dt / t_c)^2 / 16 = 2.5e-4 at t_c/50
// (the derivation of test_collision.cpp, which holds with damping too: the half-step
// lag of the damping force is conservative to leading order). Measured: at most
// 3.7e-5 (1 - e = 2.5e-5 for the elastic case at every kn).
// The peak overlap (sampled at steps) is within (w dt)^2 / 4 plus the first-order
// stiffening by that lag, 0.4 gamma_n dt sqrt(peak R*) / 2 (test_collision.cpp);
// in these units gamma_n sqrt(D R*) dt = beta dt v / D = beta 2.9432752 / 50.
TEST(Stiffness, RestitutionAtAdvisedDtMatchesReferenceForEveryKn) {
  const double v = 1.0;
  const double tol = std::pow(kdem_test::kPi / 50.0, 2) / 16.0;
  const kdem_test::Sphere unit{1.0, kUnitDensity};
  double scaled_e0 = -1.0, worst = 0.0;
  for (double kn : kSweep) {
    const double dt = auto_dt(law(kn, 0.0), unit_pair(v)).advised_dt;
    const double d = kdem_test::hertz_peak(kn, 0.5, 0.25, v), tc = hertz_time_constant() * d / v;
    // gamma_n giving beta = 0.3: beta = gamma_n sqrt(R*) D^(3/2) / v.
    const double gamma_scaled = 0.3 * v / (std::sqrt(0.25) * std::pow(d, 1.5));
    for (double gamma_n : {0.0, 50.0, gamma_scaled}) {
      const kdem_test::HeadOn k = kdem_test::head_on(unit, unit, false, law(kn, gamma_n), v, dt);
      const double beta = kdem_test::hertz_beta(kn, gamma_n, k.meff, k.reff, v);
      const kdem_test::Rebound r = kdem_test::hertz_rebound(beta, 200000);
      const double peak = r.peak * kdem_test::hertz_peak(kn, k.meff, k.reff, v);
      std::printf(
          "kn %.0e dt %.4e t_c %.4e gamma_n %-9.4g beta %.3e: e kdem %.8f ref %.8f (diff %+.2e, tol %.2e);"
          " duration %.4f t_c (ref %.4f); peak/ref - 1 %+.2e; %ld steps\n",
          kn, dt, tc, gamma_n, beta, k.restitution, r.restitution, k.restitution - r.restitution, tol,
          k.duration / tc, r.duration * d / v / tc, k.peak / peak - 1.0, k.steps);
      EXPECT_TRUE(k.finite);
      EXPECT_NEAR(k.restitution, r.restitution, tol) << "kn=" << kn << " gamma_n=" << gamma_n;
      worst = std::max(worst, std::abs(k.restitution - r.restitution));
      // The contact lasts the reference's duration to within the step sampling
      // (one step either side) and the peak overlap matches (sampled at steps:
      // within (w dt)^2 / 4 relative, w = pi / t_c; see test_collision).
      EXPECT_NEAR(k.duration, r.duration * d / v, 2.0 * dt) << kn;
      const double lag = 0.2 * beta * hertz_time_constant() / 50.0 * std::sqrt(r.peak);
      EXPECT_NEAR(k.peak / peak, 1.0, std::pow(kdem_test::kPi / 50.0, 2) / 4.0 + lag) << kn;
      if (gamma_n == 0.0) {
        EXPECT_NEAR(k.duration, tc, 2.0 * dt) << "Hertz t_c, kn=" << kn;
      }
      if (gamma_n == gamma_scaled) {
        // Same beta and the same dt / t_c: the dimensionless problem, and so e, is
        // the same for every kn (to rounding: measured spread ~1e-13).
        if (scaled_e0 < 0) scaled_e0 = k.restitution;
        EXPECT_NEAR(k.restitution, scaled_e0, 1e-9) << kn;
        EXPECT_LT(r.restitution, 0.75);  // strongly damped: a real test of the damping
      }
    }
  }
  std::printf("largest |e - e_ref| over the sweep: %.2e (tolerance %.2e)\n", worst, tol);
}

// (b) Energy of an elastic, frictionless dense box: 125 unit spheres on a 5^3
// lattice of spacing 1.05 (gaps 0.05) in a closed elastic box, random velocities
// (sd 1) and spins. Each kn runs at its own advised dt over the same simulated time,
// so the same collisions happen (steps grow as kn^(2/5): 1230 to 48900).
// Bound: velocity Verlet is symplectic, so the error is bounded, not secular: each
// contact contributes a fixed fraction of its energy, (w dt)^2 / 8 = 5e-4 while it
// lasts and 2 (1 - e) = 5e-5 after it (measured above), both functions of dt / t_c
// alone, hence the same for every kn over the same collisions. Measured max
// |E - E0| / E0: 5.2e-5 (kn 2e5) falling to 1.5e-5 (2e9), as a stiffer contact holds
// less energy at a time; bound 1e-4 for all, and no kn above 1.5 times the softest.
struct BoxRun {
  double dt, tc, max_rel;
  long contacts;  // sampled contact count (pairs and walls)
  long steps;
};

kdem::HostParticles dense_box(double& length) {
  std::mt19937_64 rng(4242);
  std::normal_distribution<double> g(0.0, 1.0);
  kdem::HostParticles p;
  int id = 1;
  for (int i = 0; i < 5; ++i)
    for (int j = 0; j < 5; ++j)
      for (int k = 0; k < 5; ++k) {
        p.push(id++, 1, 1.0, kUnitDensity, {0.55 + 1.05 * i, 0.55 + 1.05 * j, 0.55 + 1.05 * k});
        for (int c = 0; c < 3; ++c) {
          p.v.back()[c] = g(rng);
          p.omega.back()[c] = g(rng);
        }
      }
  length = 1.1 + 4 * 1.05;
  p.box_lo = {0, 0, 0};
  p.box_hi = {length, length, length};
  return p;
}

BoxRun run_box(double kn, double duration, int samples) {
  double length = 0;
  const kdem::HostParticles p0 = dense_box(length);
  kdem::EngineOptions o;
  o.contact = law(kn, 0.0);
  o.walls = kdem_test::box_walls(length, o.contact);
  const kdem::TimestepEstimate est = auto_dt(o.contact, p0, &o.walls);
  o.dt = est.advised_dt;
  const long steps = std::lround(std::ceil(duration / o.dt)), sample_every = std::max(1L, steps / samples);
  kdem::Engine e(o, p0, {});
  e.setup();
  const double e0 = kdem_test::elastic_energy(p0, kn, length);
  BoxRun out{o.dt, est.contact_time, 0.0, 0, steps};
  for (long n = 1; n <= steps; ++n) {
    e.step();
    if (n % sample_every) continue;
    const kdem::HostParticles s = e.snapshot(0);
    out.max_rel = std::max(out.max_rel, std::abs(kdem_test::elastic_energy(s, kn, length) - e0) / e0);
    for (std::size_t i = 0; i < s.size(); ++i) {
      for (int c = 0; c < 3; ++c) out.contacts += std::min(s.x[i][c], length - s.x[i][c]) < s.radius[i];
      for (std::size_t j = i + 1; j < s.size(); ++j) {
        double r2 = 0;
        for (int c = 0; c < 3; ++c) r2 += (s.x[i][c] - s.x[j][c]) * (s.x[i][c] - s.x[j][c]);
        out.contacts += r2 < 1.0;
      }
    }
  }
  return out;
}

TEST(Stiffness, ElasticDenseBoxEnergyIsBoundedForEveryKn) {
  const double duration = 0.4;
  double soft = 0.0;
  for (double kn : kSweep) {
    const BoxRun r = run_box(kn, duration, 200);
    if (soft == 0.0) soft = r.max_rel;
    std::printf("kn %.0e: dt %.4e (t_c %.4e), max |E - E0| / E0 = %.3e over %ld steps, %ld contact samples\n",
                kn, r.dt, r.tc, r.max_rel, r.steps, r.contacts);
    EXPECT_GT(r.contacts, 50) << kn;  // the spheres did collide
    EXPECT_LT(r.max_rel, 1e-4) << kn;
    EXPECT_LE(r.max_rel, 1.5 * soft) << "the error grows with kn: " << kn;
  }
}

// (c) Refusal: a dt just above the stable limit is an InputError naming run.dt and
// the limit; at the limit it is accepted.
TEST(Stiffness, DtAboveTheStableLimitIsRefused) {
  for (double kn : kSweep) {
    kdem::Scene s;
    s.source = "sweep.toml";
    s.contact = law(kn, 50.0);
    const kdem::TimestepEstimate e = kdem::scene_timestep(s, unit_pair(1.0));
    s.run.dt = 1.01 * e.stable_dt;
    try {
      kdem::Scene t = s;
      kdem::apply_timestep_policy(t, e);
      ADD_FAILURE() << "dt above the limit accepted, kn=" << kn;
    } catch (const kdem::InputError& err) {
      const std::string m = err.what();
      char limit[32];
      std::snprintf(limit, sizeof limit, "%.4g", e.stable_dt);
      EXPECT_NE(m.find("run.dt = "), std::string::npos) << m;
      EXPECT_NE(m.find(std::string("stable limit ") + limit), std::string::npos) << m;
      EXPECT_NE(m.find("force_dt"), std::string::npos) << m;
    }
    kdem::Scene ok = s;
    ok.run.dt = e.stable_dt;
    EXPECT_NO_THROW(kdem::apply_timestep_policy(ok, e)) << kn;
    ok.run.force_dt = true;
    ok.run.dt = 4.0 * e.stable_dt;
    EXPECT_NO_THROW(kdem::apply_timestep_policy(ok, e)) << kn;
  }
}

// (c) Forced: the unit pair at speed 1 with dt = 4 x the stable limit. Unchecked,
// the first contact step would kick the spheres apart several times faster than
// they came (energy from nothing) with an overlap far below the overlap limit; the
// resolution guard stops the run at that step, before the kick is seen: every
// state the engine accepted (step + check, as kdem run does before each dump) has
// the initial energy.
TEST(Stiffness, ForcedTooLargeDtStopsBeforeGarbage) {
  const double v = 1.0;
  for (double kn : kSweep) {
    const kdem::TimestepEstimate est = auto_dt(law(kn, 50.0), unit_pair(v));
    kdem::EngineOptions o;
    o.contact = law(kn, 50.0);
    o.dt = 4.0 * est.stable_dt;
    kdem::HostParticles p = unit_pair(v);
    p.x[0][0] = -0.5 - 1.37 * v * o.dt;  // contact in the third step
    p.x[1][0] = 0.5 + 1.37 * v * o.dt;
    kdem::Engine e(o, p, {});
    e.setup();
    const double ke0 = e.kinetic_energy(0);
    std::string message;
    double ke_max = 0.0;
    try {
      for (int n = 0; n < 1000; ++n) {
        e.step();
        e.check();
        ke_max = std::max(ke_max, e.kinetic_energy(0));
      }
    } catch (const kdem::SimulationError& err) {
      message = err.what();
    }
    std::printf("kn %.0e, dt %.3e = 4 x limit: stopped at step %lld, max KE/KE0 %.6f: %s\n", kn, o.dt,
                static_cast<long long>(e.current_step()), ke_max / ke0, message.c_str());
    ASSERT_FALSE(message.empty()) << "not stopped, kn=" << kn;
    EXPECT_LE(ke_max, ke0 * (1 + 1e-12)) << kn;
    EXPECT_NE(message.find("step "), std::string::npos) << message;
    EXPECT_NE(message.find("id 1 and 2"), std::string::npos) << message;
    EXPECT_NE(message.find("under-resolved"), std::string::npos) << message;
    EXPECT_NE(message.find("Likely cause: dt"), std::string::npos) << message;
    EXPECT_TRUE(kdem_test::all_finite(e.snapshot(0)));
  }
}

// The same through `kdem run` at kn = 2e9: refused (exit 2) without force_dt, and
// with it the run stops (exit 3) with every dump frame and the summary finite and
// no frame with more energy than the start.
TEST(Stiffness, ForcedTooLargeDtThroughTheBinary) {
  const kdem_test::fs::path dir = kdem_test::scratch_dir();
  kdem::HostParticles p = unit_pair(1.0);
  p.x[0][0] = -0.51;
  p.x[1][0] = 0.51;
  kdem::write_lammps_data((dir / "pair.data").string(), p);
  kdem_test::write_text(dir / "scene.toml",
                        kdem_test::particle_scene("steps = 2000\n", "pair.data",
                                                  "[contact]\nkn = 2.0e9\ngamma_n = 50.0\nmu = 0.5\n", 1));
  kdem::Scene s;
  s.contact = law(2e9, 50.0, 0.5);
  const kdem::TimestepEstimate est = kdem::scene_timestep(s, p);
  char dt[64];
  std::snprintf(dt, sizeof dt, "%.6g", 4.0 * est.stable_dt);
  const auto refused = kdem_test::run_kdem(dir, std::string("run scene.toml --set run.dt=") + dt);
  EXPECT_EQ(refused.exit_code, 2) << refused.output;
  EXPECT_NE(refused.output.find("run.dt"), std::string::npos) << refused.output;
  EXPECT_NE(refused.output.find("stable limit"), std::string::npos) << refused.output;
  EXPECT_FALSE(kdem_test::fs::exists(dir / "out" / "summary.json"));

  const auto r =
      kdem_test::run_kdem(dir, std::string("run scene.toml --set run.force_dt=true --set run.dt=") + dt);
  EXPECT_EQ(r.exit_code, 3) << r.output;
  EXPECT_NE(r.output.find("under-resolved"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("id 1 and 2"), std::string::npos) << r.output;
  const std::string dump = kdem_test::read_text(dir / "out" / "traj.dump");
  const std::string summary = kdem_test::read_text(dir / "out" / "summary.json");
  for (const char* bad : {"nan", "inf", "NaN", "Inf"}) {
    EXPECT_EQ(dump.find(bad), std::string::npos) << bad;
    EXPECT_EQ(summary.find(bad), std::string::npos) << bad;
  }
  EXPECT_NE(summary.find("\"status\": \"failed\""), std::string::npos) << summary;
  const auto frames = kdem_test::read_dump(dir / "out" / "traj.dump");
  ASSERT_GE(frames.size(), 2u);
  for (const auto& f : frames) {
    double ke = 0;
    for (const auto& [id, a] : f.atoms) ke += 0.5 * (a[3] * a[3] + a[4] * a[4] + a[5] * a[5]);
    EXPECT_LE(ke, 0.25 * (1 + 1e-12)) << "frame at step " << f.step;  // 2 x (1/2) m (1/2)^2
  }
}

}  // namespace
