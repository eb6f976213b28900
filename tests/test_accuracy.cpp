// `kdem accuracy`: the work-precision report (docs/accuracy.md). The convergence
// tests run the library in-process on single contacts (milliseconds per run); the
// report tests run the built binary with small configurations.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <tuple>
#include <vector>

#include "kdem/accuracy.hpp"
#include "kdem/reference.hpp"
#include "test_util.hpp"

namespace {

constexpr double kPi = 3.14159265358979323846;
using kdem_test::fs::path;

const kdem::AccuracyOrder& order_of(const kdem::AccuracyReport& r, const std::string& c, const std::string& m,
                                    const std::string& precision = "double") {
  for (const auto& o : r.orders)
    if (o.case_name == c && o.metric == m && o.precision == precision) return o;
  throw std::runtime_error("no order for " + c + " " + m);
}

// The rows of one case and metric, finest dt first.
std::vector<kdem::AccuracyRow> series(const kdem::AccuracyReport& r, const std::string& c,
                                      const std::string& m, const std::string& precision = "double") {
  std::vector<kdem::AccuracyRow> out;
  for (const auto& row : r.rows)
    if (row.case_name == c && row.metric == m && row.precision == precision) out.push_back(row);
  std::sort(out.begin(), out.end(), [](const auto& a, const auto& b) { return a.dt < b.dt; });
  return out;
}

kdem::AccuracyReport collisions(const std::vector<std::string>& extra) {
  std::vector<std::string> o = {"accuracy.cases=[\"collision\"]", "accuracy.speeds=[1.0, 10.0]",
                                "accuracy.dt_fractions=[0.02, 0.01, 0.005, 0.002]"};
  o.insert(o.end(), extra.begin(), extra.end());
  return kdem::compute_accuracy(kdem::load_accuracy("", o));
}

// Elastic collision (gamma_n = 0): the Hertz problem, where velocity Verlet's
// error is clean. Measured orders over dt/t_c = 0.05 ... 0.001: contact duration
// 1.99, peak overlap 1.96 (second order: the trajectory error), restitution 2.53.
// The restitution is better than second order because Verlet is symplectic: the
// energy error of a smooth oscillation does not accumulate over the contact and
// what remains comes from where the force law is not smooth, the onset and end of
// the contact, where F ~ delta^(3/2) (integration of t^(3/2) kinks: dt^(5/2)).
// Bands: 2 +- 0.2 and 2.5 +- 0.3. The finest-dt errors stay below the derived
// bounds of tests/test_collision.cpp: (pi dt/t_c)^2/16 for e, (pi dt/t_c)^2/4 for the
// trajectory quantities (the duration is located by interpolating the gap, which
// is exact to O(dt^2) at the ends, so the same bound applies).
TEST(Accuracy, ElasticCollisionConvergesAtSecondOrder) {
  const kdem::AccuracyReport r = collisions({"contact.gamma_n=0"});
  for (const char* c : {"collision_v1", "collision_v10"}) {
    for (const char* m : {"contact_duration", "peak_overlap", "restitution"}) {
      const auto o = order_of(r, c, m);
      const auto s = series(r, c, m);
      std::printf("%s %s: order %.3f; errors", c, m, o.order);
      for (const auto& row : s) std::printf(" %.3e@%.3g", row.error, row.dt_over_tc);
      std::printf("\n");
      ASSERT_EQ(o.points, 4);
      const double expected = std::string(m) == "restitution" ? 2.5 : 2.0;
      const double band = std::string(m) == "restitution" ? 0.3 : 0.2;
      EXPECT_NEAR(o.order, expected, band) << c << " " << m;
      for (std::size_t i = 1; i < s.size(); ++i) EXPECT_LT(s[i - 1].error, s[i].error) << c << " " << m;
      const double f = s.front().dt_over_tc;
      const double bound = std::pow(kPi * f, 2) / (std::string(m) == "restitution" ? 16.0 : 4.0);
      EXPECT_LT(s.front().error, bound) << c << " " << m;
    }
  }
}

// run.precision = "mixed": float contact geometry and forces. Against double on
// the same contact, every measured quantity moves by float rounding, no more
// (relative 1e-7 per operation, accumulated over the ~50-500 steps of a contact:
// measured 1e-6 or less), and it does move (the float path really runs).
TEST(Accuracy, MixedPrecisionDiffersFromDoubleByFloatRounding) {
  kdem::ContactParams c;
  for (double v : {1.0, 10.0}) {
    const double tc = kdem::reference::hertz_contact_time(c.kn, 0.5, 0.25, v);
    const auto d = kdem::engine_collision(c, v, 0.01 * tc, kdem::Precision::Double);
    const auto m = kdem::engine_collision(c, v, 0.01 * tc, kdem::Precision::Mixed);
    std::printf("collision v %g: restitution %.12g (double) %.12g (mixed); duration %.12g %.12g\n", v,
                d.restitution, m.restitution, d.duration, m.duration);
    EXPECT_NE(d.restitution, m.restitution);
    EXPECT_LT(std::abs(m.restitution / d.restitution - 1.0), 1e-5);
    EXPECT_LT(std::abs(m.duration / d.duration - 1.0), 1e-5);
    EXPECT_LT(std::abs(m.peak / d.peak - 1.0), 1e-5);
    kdem::ContactParams w = c;
    w.mu = 0.3;
    const auto dw = kdem::engine_wall_impact(w, v, v, 0.0, 0.01 * tc, kdem::Precision::Double);
    const auto mw = kdem::engine_wall_impact(w, v, v, 0.0, 0.01 * tc, kdem::Precision::Mixed);
    std::printf("wall v %g: vn %.12g %.12g; vx %.12g %.12g; wz %.12g %.12g\n", v, dw.vn, mw.vn, dw.vx, mw.vx,
                dw.wz, mw.wz);
    EXPECT_NE(dw.vn, mw.vn);
    for (auto [a, b] : {std::pair{dw.vn, mw.vn}, std::pair{dw.vx, mw.vx}, std::pair{dw.wz, mw.wz}})
      EXPECT_LT(std::abs(b / a - 1.0), 1e-5) << a << " " << b;
  }
}

// The study's law (gamma_n = 50). As in LAMMPS the damping force uses the half-step
// velocity, a first-order lag which to leading order is conservative: it stiffens
// the contact by gamma_n dt sqrt(delta R*) / 2, changing the peak overlap and the
// duration (both ~ stiffness^(-2/5)) at first order, but not e (tests/test_collision.cpp).
// So the duration converges at an order between 1 and 2 (measured 1.2 - 1.3), and at
// the finest dt the duration and peak errors stay below (pi dt/t_c)^2/4 +
// 0.4 gamma_n dt sqrt(delta_max R*)/2 (the test_collision peak tolerance; measured at
// 0.6-0.8 of it), and e below (pi dt/t_c)^2/16. The peak's order is left out: its
// first- and second-order terms have opposite signs and cancel near dt/t_c = 0.02-0.05.
TEST(Accuracy, DampedCollisionMatchesDerivedBounds) {
  const kdem::AccuracyReport r = collisions({});
  for (const auto& [c, v] : {std::pair{"collision_v1", 1.0}, std::pair{"collision_v10", 10.0}}) {
    const auto dur = order_of(r, c, "contact_duration");
    std::printf("%s: duration order %.3f\n", c, dur.order);
    EXPECT_GT(dur.order, 1.0) << c;
    EXPECT_LT(dur.order, 2.0) << c;
    const double peak = kdem::reference::hertz_peak_overlap(2.0e5, 0.5, 0.25, v);
    for (const char* m : {"contact_duration", "peak_overlap", "restitution"}) {
      const kdem::AccuracyRow finest = series(r, c, m).front();
      const double f = finest.dt_over_tc;
      const double bound =
          std::string(m) == "restitution"
              ? std::pow(kPi * f, 2) / 16.0
              : std::pow(kPi * f, 2) / 4.0 + 0.4 * 50.0 * finest.dt * std::sqrt(peak * 0.25) / 2.0;
      std::printf("  %s at dt/t_c = %.3g: %.3e (bound %.3e)\n", m, f, finest.error, bound);
      EXPECT_LT(finest.error, bound) << c << " " << m;
      EXPECT_GT(series(r, c, m).back().error, finest.error) << c << " " << m;  // it fell with dt
    }
  }
}

// Oblique wall impact at 45 degrees (mu 0.3: the contact point sticks, then slips).
// The spring is advanced with the half-step slip velocity (s += u(n+1/2) dt, as
// LAMMPS), a first-order lag (tests/test_wall_impact.cpp): rebound tangential
// velocity and spin converge at first order (measured 0.97-0.99 on the fine
// ladder, band 1 +- 0.1); the spin error is the tangential one times 2.5/R over the
// rebound spin, so the two orders agree.
TEST(Accuracy, WallImpactTangentialIsFirstOrder) {
  const kdem::AccuracyReport r = kdem::compute_accuracy(
      kdem::load_accuracy("", {"accuracy.cases=[\"wall_impact\"]", "accuracy.speeds=[1.0, 10.0]",
                               "accuracy.dt_fractions=[0.01, 0.005, 0.002, 0.001]"}));
  for (const char* c : {"wall_impact_v1", "wall_impact_v10"})
    for (const char* m : {"rebound_tangential_velocity", "rebound_spin"}) {
      const auto o = order_of(r, c, m);
      std::printf("%s %s: order %.3f (finest 3: %.3f)\n", c, m, o.order, o.order_fine);
      EXPECT_NEAR(o.order, 1.0, 0.1) << c << " " << m;
    }
}

// ---------------------------------------------------------------------------
// The binary and its outputs
// ---------------------------------------------------------------------------
kdem_test::CommandResult kdem_accuracy(const path& dir, const std::string& args,
                                       const std::string& env = "") {
  return kdem_test::run_command(
      env + " OMP_WAIT_POLICY=passive OMP_NUM_THREADS=1 timeout -s KILL 300 '" KDEM_BINARY "' accuracy " +
          args,
      dir);
}

std::vector<std::vector<std::string>> read_csv(const path& p) {
  std::vector<std::vector<std::string>> rows;
  std::stringstream ss(kdem_test::read_text(p));
  for (std::string line; std::getline(ss, line);) {
    std::vector<std::string> cells;
    std::stringstream ls(line);
    for (std::string cell; std::getline(ls, cell, ',');) cells.push_back(cell);
    rows.push_back(cells);
  }
  return rows;
}

const std::string kFast =
    "--set 'accuracy.cases=[\"collision\",\"wall_impact\",\"energy\"]' --set 'accuracy.speeds=[1.0]' "
    "--set 'accuracy.dt_fractions=[0.1, 0.05, 0.02]' --set accuracy.energy_particles=64 "
    "--set accuracy.energy_time=0.2 --set output.dir=out";

// One row per case, precision, dt and metric, with exactly the contract's columns,
// plus the markdown (rows, orders, recommended dt), the PNG and summary.json.
TEST(Accuracy, ReportHasOneRowPerCasePrecisionDtMetric) {
  const path dir = kdem_test::scratch_dir();
  const auto res = kdem_accuracy(dir, kFast);
  ASSERT_EQ(res.exit_code, 0) << res.output;
  for (const char* f : {"accuracy.csv", "accuracy.md", "accuracy.png", "summary.json"})
    EXPECT_TRUE(kdem_test::fs::exists(dir / "out" / f)) << f;
  const auto csv = read_csv(dir / "out" / "accuracy.csv");
  ASSERT_FALSE(csv.empty());
  EXPECT_EQ(csv[0], (std::vector<std::string>{"case", "precision", "dt", "metric", "error", "wall_seconds"}));
  const std::map<std::string, std::set<std::string>> metrics = {
      {"collision_v1", {"restitution", "contact_duration", "peak_overlap"}},
      {"wall_impact_v1", {"rebound_tangential_velocity", "rebound_normal_velocity", "rebound_spin"}},
      {"energy", {"energy_drift"}}};
  std::set<std::tuple<std::string, std::string, std::string, std::string>> keys;
  std::map<std::string, std::set<std::string>> dts;
  for (std::size_t i = 1; i < csv.size(); ++i) {
    const auto& row = csv[i];
    ASSERT_EQ(row.size(), 6u) << "row " << i;
    EXPECT_TRUE(keys.insert({row[0], row[1], row[2], row[3]}).second) << "duplicate row " << i;
    EXPECT_TRUE(row[1] == "double" || row[1] == "mixed") << row[1];
    ASSERT_TRUE(metrics.count(row[0])) << row[0];
    EXPECT_TRUE(metrics.at(row[0]).count(row[3])) << row[0] << " " << row[3];
    EXPECT_GT(std::stod(row[2]), 0.0);
    EXPECT_GE(std::stod(row[4]), 0.0);
    EXPECT_GT(std::stod(row[5]), 0.0);
    dts[row[0]].insert(row[2]);
  }
  EXPECT_EQ(csv.size() - 1, 2u * 3u * (3 + 3 + 1));  // 2 precisions x 3 dts of 7 case-metrics
  for (const auto& [c, set] : dts) EXPECT_EQ(set.size(), 3u) << c;
  const std::string md = kdem_test::read_text(dir / "out" / "accuracy.md");
  EXPECT_NE(md.find("| collision_v1 | double |"), std::string::npos);
  EXPECT_NE(md.find("| collision_v1 | mixed |"), std::string::npos);
  EXPECT_NE(md.find("Observed order of convergence"), std::string::npos);
  EXPECT_NE(md.find("| precision | dt/t_c | dt | limited by | cost (s) | hopper dt |"), std::string::npos);
  EXPECT_NE(md.find("Recommended: "), std::string::npos);
  EXPECT_EQ(std::count(md.begin(), md.end(), '\n') > static_cast<long>(csv.size()), true);
}

// A tiny hopper at two timesteps: flow_rate against the finest (0 there by
// definition) with its relative statistical error beside it.
TEST(Accuracy, HopperCaseReportsFlowRateAndItsNoise) {
  const path dir = kdem_test::scratch_dir();
  const auto res = kdem_accuracy(
      dir,
      "--set 'accuracy.cases=[\"hopper\"]' --set 'accuracy.hopper_dts=[4e-4, 2e-4]' --set hopper.width=14 "
      "--set hopper.height=16 --set hopper.opening=5 --set hopper.fill=400 --set hopper.settle_max_time=4 "
      "--set hopper.drain_max_time=10 --set hopper.field_height=12 --set output.dir=out");
  ASSERT_EQ(res.exit_code, 0) << res.output;
  const auto csv = read_csv(dir / "out" / "accuracy.csv");
  ASSERT_EQ(csv.size(), 9u) << kdem_test::read_text(dir / "out" / "accuracy.csv");
  std::map<std::tuple<std::string, double, std::string>, double> err;
  for (std::size_t i = 1; i < csv.size(); ++i) {
    EXPECT_EQ(csv[i][0], "hopper");
    err[{csv[i][1], std::stod(csv[i][2]), csv[i][3]}] = std::stod(csv[i][4]);
  }
  EXPECT_EQ(err.at({"double", 2e-4, "flow_rate"}), 0.0);
  EXPECT_GT(err.at({"double", 4e-4, "flow_rate"}), 0.0);  // another trajectory, another W
  // Mixed runs are measured against the finest double run: float contacts are
  // another trajectory too.
  EXPECT_GT(err.at({"mixed", 2e-4, "flow_rate"}), 0.0);
  for (const char* precision : {"double", "mixed"})
    for (double dt : {2e-4, 4e-4}) {
      const double stat = err.at({precision, dt, "flow_rate_stat_err"});
      EXPECT_GT(stat, 0.0);
      EXPECT_LT(stat, 0.5);
    }
  EXPECT_TRUE(kdem_test::fs::exists(dir / "out" / "hopper" / "dt-0.0002" / "summary.json"));
  const std::string mixed = kdem_test::read_text(dir / "out" / "hopper" / "dt-0.0002-mixed" / "summary.json");
  EXPECT_NE(mixed.find("\"precision\": \"mixed\""), std::string::npos);
  // The choice is the largest dt whose flow rate, and that at every smaller dt,
  // is within its own statistical error of the reference: the finest dt (the
  // reference itself, zero difference) always is, 4e-4 when its difference is
  // within its noise (in this small hopper it is on some builds and not on
  // others: a last-bit change of the masses moved its difference from above its
  // statistical error to below it).
  const std::string summary = kdem_test::read_text(dir / "out" / "summary.json");
  const bool coarse_within_noise =
      err.at({"double", 4e-4, "flow_rate"}) <= err.at({"double", 4e-4, "flow_rate_stat_err"});
  const std::string chosen = coarse_within_noise ? "\"hopper_dt\": 0.0004" : "\"hopper_dt\": 0.0002";
  EXPECT_NE(summary.find(chosen), std::string::npos) << chosen << "\n" << summary;
  EXPECT_NE(summary.find("\"recommended_precision\""), std::string::npos);
}

// Bad keys and values are input errors (exit 2) that name the key.
TEST(Accuracy, BadInputIsAnErrorNamingTheKey) {
  const path dir = kdem_test::scratch_dir();
  for (const auto& [set, key] : std::vector<std::pair<std::string, std::string>>{
           {"accuracy.bogus=1", "accuracy.bogus"},
           {"'accuracy.cases=[\"collision\",\"nope\"]'", "accuracy.cases"},
           {"'accuracy.precisions=[\"double\",\"quad\"]'", "accuracy.precisions"},
           {"'accuracy.precisions=[]'", "accuracy.precisions"},
           {"'run.precision=\"single\"'", "run.precision"},
           {"'accuracy.dt_fractions=[0.1, -0.01]'", "accuracy.dt_fractions"},
           {"'accuracy.speeds=\"fast\"'", "accuracy.speeds"},
           {"accuracy.energy_particles=1", "accuracy.energy_particles"},
           {"contact.kn=-5", "contact.kn"},
           {"contact.bogus=1", "contact.bogus"},
           {"hopper.opening=100", "hopper.opening"},
           {"bogus.key=1", "[bogus]"}}) {
    const auto res = kdem_accuracy(dir, "--set " + set + " --set output.dir=out");
    EXPECT_EQ(res.exit_code, 2) << set << "\n" << res.output;
    EXPECT_NE(res.output.find(key), std::string::npos) << set << "\n" << res.output;
  }
  const auto missing = kdem_accuracy(dir, "no-such-file.toml");
  EXPECT_EQ(missing.exit_code, 2) << missing.output;
  EXPECT_NE(missing.output.find("no-such-file.toml"), std::string::npos);
}

// An accuracy file changes only the keys it names (the rest from the default).
TEST(Accuracy, FileLayersOnTheDefault) {
  const path dir = kdem_test::scratch_dir();
  kdem_test::write_text(dir / "acc.toml",
                        "[accuracy]\ncases = [\"collision\"]\nspeeds = [2.0]\ndt_fractions = [0.1, 0.05]\n"
                        "[contact]\ngamma_n = 0.0\n");
  const kdem::AccuracyConfig c = kdem::load_accuracy((dir / "acc.toml").string(), {"output.dir=elsewhere"});
  EXPECT_EQ(c.cases, std::vector<std::string>{"collision"});
  EXPECT_EQ(c.speeds, std::vector<double>{2.0});
  EXPECT_EQ(c.scene.contact.gamma_n, 0.0);
  EXPECT_EQ(c.scene.contact.kn, 2.0e5);  // from the default
  EXPECT_EQ(c.wall_mu, 0.3);
  EXPECT_EQ(c.scene.output.dir, "elsewhere");
}

// Without Python/matplotlib the PNG is missing, which the exit status and the
// message say, and the tables are complete.
TEST(Accuracy, MissingPythonKeepsTables) {
  const path dir = kdem_test::scratch_dir();
  const auto res = kdem_accuracy(dir,
                                 "--set 'accuracy.cases=[\"collision\"]' --set 'accuracy.speeds=[1.0]' "
                                 "--set 'accuracy.dt_fractions=[0.1, 0.05]' --set output.dir=out",
                                 "KDEM_PYTHON=/nonexistent/python3");
  EXPECT_NE(res.exit_code, 0) << res.output;
  EXPECT_NE(res.output.find("matplotlib"), std::string::npos) << res.output;
  EXPECT_TRUE(kdem_test::fs::exists(dir / "out" / "accuracy.csv"));
  EXPECT_TRUE(kdem_test::fs::exists(dir / "out" / "accuracy.md"));
  EXPECT_TRUE(kdem_test::fs::exists(dir / "out" / "summary.json"));
  EXPECT_FALSE(kdem_test::fs::exists(dir / "out" / "accuracy.png"));
}

}  // namespace
