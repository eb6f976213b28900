// The coarse-grained slab stress (docs/hopper.md, "Stress"): kernel checks against
// independent references (a static pile's weight, a dilute gas's momentum flux),
// the Janssen fit on synthetic profiles, thread-count independence and the keys.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <nlohmann/json.hpp>
#include <random>
#include <string>
#include <vector>

#include "hopper/kernels.hpp"
#include "kdem/engine.hpp"
#include "kdem/h5.hpp"
#include "kdem/stress.hpp"
#include "test_util.hpp"
#include "tiny_hopper.hpp"

namespace {

namespace fs = std::filesystem;
using kdem_test::read_text;
using kdem_test::write_text;

constexpr double kDensity = 6.0 / M_PI;  // mass 1 for d = 1
constexpr int kXX = 0, kYY = 4;

struct SlabStress {
  std::vector<double> contact, kinetic, mass;  // one sample: slabs x 9, slabs x 9, slabs
};

// One sample of the kernel, as plain doubles.
SlabStress measure(const kdem::Engine& engine, const kdem::kernels::StressProbe& probe) {
  kdem::kernels::StressAccumulators<kdem::MemSpace> acc;
  acc.allocate(probe);
  kdem::kernels::accumulate_stress<kdem::ExecSpace>(kdem::ExecSpace(), engine.device_particles(), 0,
                                                    engine.total_particles(), engine.device_pairs(), probe,
                                                    acc);
  auto get = [](const auto& view) {
    auto h = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), view);
    std::vector<double> out(view.extent(0));
    for (std::size_t i = 0; i < out.size(); ++i)
      out[i] = static_cast<double>(h(i)) / kdem::kernels::kFixedScale;
    return out;
  };
  return {get(acc.contact), get(acc.kinetic), get(acc.mass)};
}

kdem::WallParams plane_pair(int axis, double lo, double hi, bool upper, const kdem::ContactParams& c) {
  kdem::WallParams w;
  w.axis = axis;
  w.has_lo = true;
  w.has_hi = upper;
  w.lo = lo;
  w.hi = hi;
  w.contact = c;
  w.contact.mu = 0.0;  // frictionless: walls carry no vertical load
  return w;
}

// 1. A pile at rest in a box with frictionless walls. Across a horizontal plane at
// height y the contacts carry the weight of the spheres above it, so the slab's
// sigma_yy = (1/(h A)) integral over the slab of g M_above(y) dy
//          = (1/(h A)) sum_p m g clamp(y_p - y_lo, 0, h),
// a reference built from masses and positions only. Statics is exact up to the
// spheres' residual net forces F_p (the pile is not perfectly still): the kernel's
// value differs from the reference by (1/(h A)) sum_p F_p,y clamp(...), which the
// test adds from the measured forces (to 1e-7), and the pile is required to carry
// its weight to 1%.
TEST(Stress, StaticPileCarriesTheWeightAbove) {
  const double width = 8.0, depth = 1.0, g = 1.0, slab = 1.0;
  kdem::EngineOptions opt;
  opt.dt = 1e-4;
  opt.contact.mu = 0.5;  // frictional pairs: the identity does not need frictionless grains
  opt.gravity[1] = -g;
  opt.walls.count = 3;
  opt.walls.wall[0] = plane_pair(0, 0.0, width, true, opt.contact);
  opt.walls.wall[1] = plane_pair(2, 0.0, depth, true, opt.contact);
  opt.walls.wall[2] = plane_pair(1, 0.0, 0.0, false, opt.contact);  // the floor y = 0
  // A planar triangular packing (depth = d, rows 0.87 apart: just out of contact):
  // it lands at once; strong damping brings it close to rest in a few tau. (A
  // disordered pile in a thicker box keeps rearranging for tens of tau.)
  opt.contact.gamma_n = 3000.0;
  opt.contact.gamma_t = 1000.0;  // the tangential springs too (undamped, they ring for ever)
  kdem::HostParticles p;
  std::int64_t id = 1;
  const int rows = 12;
  for (int row = 0; row < rows; ++row) {
    const double off = row % 2 ? 1.0 : 0.5;
    for (double x = off; x <= width - 0.5 + 1e-9; x += 1.0)
      p.push(id++, 1, 1.0, kDensity, {x, 0.51 + 0.87 * row, 0.5});
  }
  p.box_lo = {0, 0, 0};
  p.box_hi = {width, 2.0 * rows, depth};
  kdem::Engine engine(opt, p, {});
  engine.setup();
  for (int s = 0; s < 50000; ++s) engine.step();  // 5 tau: the landing
  // The column still rings in its slow modes (weakly damped at Hertz overlaps of
  // 1e-3): average over 5 more tau, as the hopper averages over its window. The
  // time-averaged net force is then the momentum change over the window, ~0.
  const kdem::kernels::StressProbe probe{0.0, slab, rows, width * depth};
  kdem::kernels::StressAccumulators<kdem::MemSpace> acc;
  acc.allocate(probe);
  const double volume = slab * width * depth;
  std::vector<double> ref(rows, 0.0), residual(rows, 0.0);
  double top = 0, ke = 0;
  const int samples = 200;
  for (int n = 0; n < samples; ++n) {
    for (int s = 0; s < 250; ++s) engine.step();
    kdem::kernels::accumulate_stress<kdem::ExecSpace>(kdem::ExecSpace(), engine.device_particles(), 0,
                                                      engine.total_particles(), engine.device_pairs(), probe,
                                                      acc);
    const kdem::EngineState st = engine.save_state();
    const kdem::HostParticles& q = st.particles;
    for (int k = 0; k < rows; ++k)
      for (std::size_t i = 0; i < q.size(); ++i) {
        const double w = std::clamp(q.x[i][1] - k * slab, 0.0, slab);
        ref[k] += q.mass[i] * g * w / volume / samples;
        residual[k] += st.force[i][1] * w / volume / samples;  // signed: it averages out
      }
    for (const auto& x : q.x) top = std::max(top, x[1]);
    ke += engine.kinetic_energy(0) / engine.total_particles() / samples;
  }
  auto mean = [&](const auto& view) {
    auto h = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), view);
    std::vector<double> out(view.extent(0));
    for (std::size_t i = 0; i < out.size(); ++i)
      out[i] = static_cast<double>(h(i)) / kdem::kernels::kFixedScale / samples;
    return out;
  };
  const std::vector<double> contact = mean(acc.contact), kinetic = mean(acc.kinetic);
  int checked = 0;
  double worst_rel = 0;
  for (int k = 1; (k + 1) * slab < top - 1.0;
       ++k) {  // slab 0 holds the floor contacts; stop below the top layer
    const double got = contact[k * 9 + kYY];
    // The exact identity: kernel = weight above + the residual net forces' moment,
    // up to fixed-point rounding (half a unit per contribution, ~30 per slab and
    // sample: < 1e-7).
    EXPECT_NEAR(got, ref[k] + residual[k], 1e-7) << "slab " << k << ": identity with the residual forces";
    // Physics: at rest the contacts carry the weight above. 1%: the window's mean
    // net force is bounded by the momentum change of a column ringing at ~1e-5 of
    // its weight's energy.
    EXPECT_NEAR(got, ref[k], 0.01 * ref[k]) << "slab " << k << ": the pile does not carry its weight";
    EXPECT_LT(std::abs(kinetic[k * 9 + kYY]), 1e-3 * ref[k])
        << "slab " << k << ": kinetic part of a pile at rest";
    EXPECT_GT(contact[k * 9 + kXX], 0.0) << "slab " << k << ": lateral stress is compressive";
    worst_rel = std::max(worst_rel, std::abs(got - ref[k]) / ref[k]);
    ++checked;
  }
  EXPECT_GE(checked, 6);
  std::printf(
      "[static pile] %d spheres, mean KE per sphere %.3g; %d slabs checked, worst |sigma_yy - W/A| / (W/A) "
      "= %.3g; slab 1: sigma_yy = %.6g (kinetic %.3g), weight above per area %.6g, sigma_xx %.4g\n",
      engine.total_particles(), ke, checked, worst_rel, contact[9 + kYY], kinetic[9 + kYY], ref[1],
      contact[9 + kXX]);
}

// 2. A dilute gas (no contacts, no gravity): the contact part is exactly 0 and
// the kinetic part is (1/V) sum m (v - u)_a (v - u)_b per slab, u the slab's mean
// velocity, to the fixed-point resolution (half of 2^-28 per particle). With the
// velocities mirrored in pairs within each slab, u = 0 and it is (1/V) sum m v_a v_b.
void check_gas(bool mirrored) {
  const double L = 10.0, slab = 2.5;
  kdem::EngineOptions opt;
  opt.dt = 1e-4;
  kdem::HostParticles p;
  std::mt19937_64 rng(mirrored ? 5 : 3);
  std::normal_distribution<double> normal(0.0, 1.0);
  std::int64_t id = 1;
  for (int i = 0; i < 5; ++i)
    for (int j = 0; j < 5; ++j)
      for (int k = 0; k < 4; ++k) {
        p.push(id++, 1, 1.0, kDensity * (1.0 + 0.1 * k), {1.0 + 2.0 * i, 1.0 + 2.0 * j, 1.0 + 2.5 * k});
        if (mirrored && k % 2 == 1) {
          const auto& prev = p.v[p.size() - 2];
          p.v.back() = {-prev[0], -prev[1], -prev[2]};
          p.mass.back() = p.mass[p.size() - 2];
        } else {
          p.v.back() = {normal(rng), 0.5 + normal(rng), normal(rng)};
        }
      }
  p.box_lo = {0, 0, 0};
  p.box_hi = {L, L, L};
  kdem::Engine engine(opt, p, {});
  engine.setup();
  const kdem::kernels::StressProbe probe{0.0, slab, 4, L * L};
  const SlabStress m = measure(engine, probe);
  const kdem::HostParticles q = engine.snapshot(0);
  const double volume = slab * L * L;
  for (double c : m.contact) EXPECT_EQ(c, 0.0);
  for (int s = 0; s < 4; ++s) {
    double mass = 0, mom[3] = {0, 0, 0};
    int n = 0;
    for (std::size_t i = 0; i < q.size(); ++i)
      if (static_cast<int>(q.x[i][1] / slab) == s) {
        ++n;
        mass += q.mass[i];
        for (int c = 0; c < 3; ++c) mom[c] += q.mass[i] * q.v[i][c];
      }
    ASSERT_GT(n, 0);
    const double tol = n * 0.5 / kdem::kernels::kFixedScale * 4 + 1e-12;
    EXPECT_NEAR(m.mass[s], mass, tol);
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b) {
        double ref = 0;
        for (std::size_t i = 0; i < q.size(); ++i)
          if (static_cast<int>(q.x[i][1] / slab) == s) {
            const double da = q.v[i][a] - (mirrored ? 0.0 : mom[a] / mass);
            const double db = q.v[i][b] - (mirrored ? 0.0 : mom[b] / mass);
            ref += q.mass[i] * da * db / volume;
          }
        EXPECT_NEAR(m.kinetic[s * 9 + 3 * a + b], ref, tol) << "slab " << s << " component " << a << b;
        if (mirrored) {
          EXPECT_NEAR(std::abs(mom[a]), 0.0, 1e-12);
        }
      }
  }
}

TEST(Stress, DiluteGasIsPureMomentumFlux) {
  check_gas(false);
  check_gas(true);
}

// The Janssen fit recovers the parameters of an exact profile, for one free
// surface and averaged over a moving one; the surface estimate of a uniform pile.
TEST(Stress, JanssenFitRecoversAKnownProfile) {
  const double S = 7.5, lambda = 3.2;
  for (const std::vector<double>& surfaces :
       {std::vector<double>{30.0}, std::vector<double>{22.0, 25.5, 28.0, 30.0}}) {
    std::vector<double> y, sigma;
    for (int k = 0; k < 32; ++k) {
      y.push_back(k + 0.5);
      double v = 0;
      for (double ys : surfaces) v += ys > y.back() ? S * (1 - std::exp(-(ys - y.back()) / lambda)) : 0.0;
      sigma.push_back(v / surfaces.size());
    }
    const kdem::JanssenFit fit = kdem::fit_janssen_profile(y, sigma, surfaces, 2.0);
    EXPECT_TRUE(fit.ok);
    EXPECT_EQ(fit.points, 30);
    EXPECT_NEAR(fit.S, S, 1e-6 * S);
    EXPECT_NEAR(fit.lambda, lambda, 1e-6 * lambda);
  }
  // Too few points: no fit.
  EXPECT_FALSE(kdem::fit_janssen_profile({1.0, 2.0}, {1.0, 2.0}, {5.0}, 0.0).ok);
  // Ten full slabs and one half full: the surface is at 10.5 slabs.
  std::vector<double> mass(20, 0.0);
  for (int k = 0; k < 10; ++k) mass[k] = 30.0;
  mass[10] = 15.0;
  EXPECT_DOUBLE_EQ(kdem::surface_height(mass, 0.0, 0.5), 5.25);
  EXPECT_DOUBLE_EQ(kdem::surface_height(std::vector<double>(5, 0.0), 1.0, 1.0), 1.0);
}

// --- through the kdem binary: the tiny hopper of tests/test_hopper.cpp ----------
// (shortened: settling capped at 2 tau, the drain at 5 tau; still in the steady window)
const std::string kShort = " --set hopper.settle_max_time=2 --set hopper.drain_max_time=5";

kdem_test::CommandResult kdem_cmd(const fs::path& dir, const std::string& args, int threads = 1) {
  return kdem_test::run_command("OMP_WAIT_POLICY=passive OMP_NUM_THREADS=" + std::to_string(threads) +
                                    " timeout -s KILL 120 '" KDEM_BINARY "' " + args,
                                dir);
}

fs::path tiny_dir() {
  const fs::path dir = kdem_test::scratch_dir();
  write_text(dir / "scene.toml", kdem_test::kTinyHopperScene);
  return dir;
}

// 3. The stress profile (every element, to the bit) and its fit are the same on 1
// and 2 threads.
TEST(Stress, OneAndTwoThreadsBitIdentical) {
  const fs::path dir = tiny_dir();
  for (int t : {1, 2}) {
    const auto r = kdem_cmd(dir,
                            "run scene.toml --set hopper.stress_every=100" + kShort +
                                " --set output.dir=\\\"T" + std::to_string(t) + "\\\"",
                            t);
    ASSERT_EQ(r.exit_code, 0) << r.output;
  }
  kdem::h5::File a((dir / "T1" / "run.h5").string(), kdem::h5::File::Mode::Read);
  kdem::h5::File b((dir / "T2" / "run.h5").string(), kdem::h5::File::Mode::Read);
  EXPECT_EQ(a.attr_int("/", "threads"), 1);
  EXPECT_EQ(b.attr_int("/", "threads"), 2);
  const std::int64_t samples = a.attr_int("/stress", "samples");
  EXPECT_GT(samples, 10) << "the comparison covered no stress sample";
  EXPECT_EQ(samples, b.attr_int("/stress", "samples"));
  for (const char* name :
       {"/stress/y", "/stress/contact", "/stress/kinetic", "/stress/phi", "/stress/surface_y"}) {
    const auto va = a.read_double(name), vb = b.read_double(name);
    ASSERT_EQ(va.size(), vb.size()) << name;
    for (std::size_t i = 0; i < va.size(); ++i)
      EXPECT_EQ(std::memcmp(&va[i], &vb[i], sizeof(double)), 0)
          << name << "[" << i << "]: " << va[i] << " vs " << vb[i];
  }
  // The profile is not trivially zero: the lowest slab carries the pile.
  const auto contact = a.read_double("/stress/contact");
  EXPECT_GT(contact[kYY], 0.1);
  for (const char* key : {"janssen_S", "janssen_lambda"}) {
    const double x = a.attr_double("/stress", key), y = b.attr_double("/stress", key);
    EXPECT_EQ(std::memcmp(&x, &y, sizeof x), 0) << key;
  }
}

// 4. Keys: bad values are rejected naming the key; stress_every = 0 leaves the
// stress out of run.h5 and summary.json; the default writes it.
TEST(Stress, KeysAndOff) {
  const fs::path dir = tiny_dir();
  const std::pair<std::string, std::string> cases[] = {
      {"hopper.stress_every=-1", "hopper.stress_every"},
      {"hopper.stress_every=2.5", "hopper.stress_every"},
      {"hopper.stress_slab=0", "hopper.stress_slab"},
      {"hopper.stress_slab=-1", "hopper.stress_slab"},
      {"hopper.stress_slab=17", "hopper.stress_slab"},
      {"hopper.stress_slab=\\\"x\\\"", "hopper.stress_slab"},
      {"hopper.stres_every=10", "hopper.stres_every"},
  };
  for (const auto& [set, key] : cases) {
    const auto r = kdem_cmd(dir, "run scene.toml --set " + set);
    EXPECT_EQ(r.exit_code, 2) << set << "\n" << r.output;
    EXPECT_NE(r.output.find(key), std::string::npos) << set << ": expected '" << key << "' in:\n" << r.output;
  }
  const std::string quick = "run scene.toml --set hopper.settle_max_time=0.5 --set hopper.drain_max_time=1 ";
  const auto off = kdem_cmd(dir, quick + "--set hopper.stress_every=0 --set output.dir=\\\"off\\\"");
  ASSERT_EQ(off.exit_code, 0) << off.output;
  {
    kdem::h5::File f((dir / "off" / "run.h5").string(), kdem::h5::File::Mode::Read);
    EXPECT_FALSE(f.exists("/stress"));
    const auto j = nlohmann::json::parse(read_text(dir / "off" / "summary.json"));
    for (const char* key :
         {"stress_samples", "janssen_S", "janssen_lambda", "janssen_S_err", "janssen_lambda_err"})
      EXPECT_FALSE(j.contains(key)) << key;
    const auto diag = j["features"]["diagnostics"].get<std::vector<std::string>>();
    EXPECT_EQ(std::count(diag.begin(), diag.end(), "stress"), 0);
  }
  // The default interval (stress_every unset) and a half-diameter slab.
  const auto on = kdem_cmd(dir,
                           "run scene.toml --set hopper.drain_max_time=7 --set hopper.stress_slab=0.5 "
                           "--set output.dir=\\\"on\\\"");
  ASSERT_EQ(on.exit_code, 0) << on.output;
  kdem::h5::File f((dir / "on" / "run.h5").string(), kdem::h5::File::Mode::Read);
  ASSERT_TRUE(f.exists("/stress"));
  EXPECT_EQ(f.attr_int("/parameters", "stress_every"), 1000);
  EXPECT_EQ(f.read_double("/stress/y").size(), 32u);
  EXPECT_EQ(f.read_double("/stress/contact").size(), 32u * 9);
  const auto j = nlohmann::json::parse(read_text(dir / "on" / "summary.json"));
  EXPECT_GT(j["stress_samples"].get<std::int64_t>(), 0);
  EXPECT_EQ(j["stress_samples"].get<std::int64_t>(), f.attr_int("/stress", "samples"));
  EXPECT_EQ(static_cast<std::size_t>(f.attr_int("/stress", "samples")),
            f.read_double("/stress/surface_y").size());
  for (const char* key : {"janssen_S", "janssen_lambda", "janssen_S_err", "janssen_lambda_err"})
    EXPECT_TRUE(j.contains(key)) << key;
  const auto diag = j["features"]["diagnostics"].get<std::vector<std::string>>();
  EXPECT_EQ(std::count(diag.begin(), diag.end(), "stress"), 1);
}

}  // namespace
