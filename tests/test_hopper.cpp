// The hopper protocol (docs/hopper.md): fill, settle, drain, measure, write,
// checkpoint/resume, thread-count independence and input errors.
//
// Every run here is a tiny quasi-2D hopper (14 x 16 x 1.2, 400 insertions, about 90
// spheres kept, opening 5): it settles and drains in seconds on 2 loaded cores. No
// expected value is copied from an earlier kdem run: each check is a contract of
// docs/hopper.md, an independent recomputation from the run's own outputs, or a
// physical bound.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include "kdem/analysis.hpp"
#include "kdem/h5.hpp"
#include "kdem/hopper.hpp"
#include "kdem/io.hpp"
#include "kdem/scene.hpp"
#include "kdem/study.hpp"
#include "run_outputs.hpp"
#include "test_util.hpp"
#include "tiny_hopper.hpp"

#if __has_include(<hdf5.h>)
#include <hdf5.h>
#else
#include <hdf5/serial/hdf5.h>  // Debian's libhdf5-dev (serial)
#endif

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdint>
#include <cstring>
#include <functional>
#include <limits>
#include <map>
#include <random>
#include <set>
#include <string>
#include <thread>
#include <vector>

extern char** environ;

namespace {

namespace fs = std::filesystem;
using kdem_test::bits_of;
using kdem_test::CommandResult;
using kdem_test::dataset_dims;
using kdem_test::expect_same_run_h5;
using kdem_test::expect_same_summary;
using kdem_test::H5Contents;
using kdem_test::read_h5;
using kdem_test::read_json;
using kdem_test::read_text;
using kdem_test::spawn_kdem;
using kdem_test::wait_exit;
using kdem_test::wait_until;
using kdem_test::write_text;
using nlohmann::json;

// The tiny hopper. By default settling ends on its time cap (the threshold is out
// of reach) after 4 tau and the drain is cut at 10 tau: enough to enter the steady
// window (N/N0 <= 0.85) and fill every accumulator. Tests change keys with --set.
const char* const kTinyScene = kdem_test::kTinyHopperScene;

constexpr double kWidth = 14.0, kHeight = 16.0, kDepth = 1.2, kOpening = 5.0, kDt = 1e-4;
constexpr double kFieldCell = 1.0, kFieldHeight = 12.0, kExitBin = 0.25;           // exit_bin: the default
constexpr std::int64_t kFill = 400, kSampleEvery = 500, kSettleCheckEvery = 1000;  // check: the default

fs::path tiny_dir() {
  const fs::path dir = kdem_test::scratch_dir();
  write_text(dir / "scene.toml", kTinyScene);
  return dir;
}

// `kdem ARGS` in dir, with passive OpenMP waiting (the cores are shared) and a
// hard time limit so that a hang fails the test instead of blocking the suite
// (exit 137 then). One thread by default: these hoppers hold ~130 spheres, so two
// threads mostly wait on each other, and on 2 loaded cores a 2-thread run is up to
// 20x slower. Thread-count independence has its own test (HopperThreads).
CommandResult kdem_cmd(const fs::path& dir, const std::string& args, int threads = 1, int limit_s = 300) {
  return kdem_test::kdem_in(dir, args, threads, limit_s);
}

kdem::HopperConfig tiny_config() {
  kdem::HopperConfig h;
  h.width = kWidth;
  h.height = kHeight;
  h.depth = kDepth;
  h.opening = kOpening;
  h.fill = kFill;
  return h;
}

// The HDF5 readers, run comparisons and child-process helpers: tests/run_outputs.hpp.

// Reads the progress of a checkpoint; false if it cannot be opened.
struct CheckpointInfo {
  std::int64_t step = -1, phase = -1, flow_samples = -1, particles = -1, track_samples = -1;
};
bool read_checkpoint_info(const fs::path& file, CheckpointInfo& info) {
  if (!fs::exists(file)) return false;
  try {
    kdem::h5::File f(file.string(), kdem::h5::File::Mode::Read);
    info.step = f.attr_int("/", "step");
    info.phase = f.attr_int("/progress", "phase");
    info.flow_samples = f.attr_int("/progress", "flow_samples");
    info.track_samples = f.attr_int("/progress", "track_samples");
    info.particles = static_cast<std::int64_t>(f.read_int("/state/id").size());
    return true;
  } catch (const std::exception&) {
    return false;
  }
}

// Mobile spheres of run.h5's /final_state over the opening (|x - width/2| < a/2,
// y < 2d: where docs/hopper.md looks for an arch), and how many of them are at
// rest (speed below 0.1 d/tau; a creeping pile moves at ~0.01, a sphere falling
// out at ~1).
struct OverOpening {
  int any = 0, resting = 0;
  std::string listing;
};
OverOpening spheres_over_opening(const fs::path& run_h5, double width, double opening) {
  kdem::h5::File f(run_h5.string(), kdem::h5::File::Mode::Read);
  const auto type = f.read_int("/final_state/type");
  const auto x = f.read_double("/final_state/x"), v = f.read_double("/final_state/v");
  OverOpening o;
  for (std::size_t i = 0; i < type.size(); ++i) {
    if (type[i] != 1) continue;
    if (!(std::abs(x[3 * i] - 0.5 * width) < 0.5 * opening && x[3 * i + 1] < 2.0)) continue;
    const double speed =
        std::sqrt(v[3 * i] * v[3 * i] + v[3 * i + 1] * v[3 * i + 1] + v[3 * i + 2] * v[3 * i + 2]);
    ++o.any;
    o.resting += speed < 0.1;
    o.listing += "  x=(" + std::to_string(x[3 * i]) + ", " + std::to_string(x[3 * i + 1]) +
                 ") |v|=" + std::to_string(speed) + "\n";
  }
  return o;
}

// ================================================================================
// 1. Fill
// ================================================================================

void expect_valid_fill(const kdem::HopperConfig& h, const kdem::HopperBuild& b) {
  const kdem::HostParticles& p = b.particles;
  const double d = h.diameter, r = 0.5 * d, xc = 0.5 * h.width;
  ASSERT_GT(b.base_count, 0);
  ASSERT_GT(p.size(), static_cast<std::size_t>(b.base_count));
  EXPECT_EQ(b.inserted, h.fill);
  // Ids unique; the base (type 2) first, then the fill (type 1).
  std::set<std::int64_t> ids(p.id.begin(), p.id.end());
  EXPECT_EQ(ids.size(), p.size());
  std::vector<double> base_x;
  std::set<double> base_z;
  std::vector<std::size_t> mobile;
  for (std::size_t i = 0; i < p.size(); ++i) {
    EXPECT_DOUBLE_EQ(p.radius[i], r) << i;
    if (static_cast<int>(i) < b.base_count) {
      ASSERT_EQ(p.type[i], 2) << "base sphere " << i;
      EXPECT_EQ(p.x[i][1], 0.0) << "base sphere " << i << " is not at y = 0";
      base_z.insert(p.x[i][2]);
      if (p.x[i][2] == *base_z.begin()) base_x.push_back(p.x[i][0]);  // the first row's
    } else {
      ASSERT_EQ(p.type[i], 1) << "fill sphere " << i;
      mobile.push_back(i);
    }
  }
  // The base: the two spheres flanking the opening leave a clear gap of exactly
  // `opening`; nothing of the base lies inside it; spacing base_spacing outwards to
  // the side walls.
  std::sort(base_x.begin(), base_x.end());
  double left = -1e300, right = 1e300;
  for (double x : base_x) {
    if (x < xc)
      left = std::max(left, x);
    else
      right = std::min(right, x);
  }
  EXPECT_NEAR((right - r) - (left + r), h.opening, 1e-12) << "clear gap of the opening";
  EXPECT_NEAR(xc - left, right - xc, 1e-12) << "opening not centred";
  for (double x : base_x)
    EXPECT_FALSE(std::abs(x - xc) < 0.5 * h.opening + r - 1e-9) << "base sphere in the gap at x=" << x;
  for (std::size_t k = 1; k < base_x.size(); ++k) {
    if (base_x[k - 1] == left) continue;  // the opening
    EXPECT_NEAR(base_x[k] - base_x[k - 1], h.base_spacing, 1e-9) << "base spacing at x=" << base_x[k];
  }
  // The rows across the depth: one centred row while a second would not fit
  // base_spacing apart, else from r to depth - r at most base_spacing apart; every
  // row the same.
  EXPECT_EQ(base_x.size() * base_z.size(), static_cast<std::size_t>(b.base_count)) << "rows differ";
  if (h.depth - d <= h.base_spacing) {
    EXPECT_EQ(base_z.size(), 1u);
    EXPECT_DOUBLE_EQ(*base_z.begin(), 0.5 * h.depth);
  } else {
    EXPECT_DOUBLE_EQ(*base_z.begin(), r);
    EXPECT_DOUBLE_EQ(*base_z.rbegin(), h.depth - r);
    for (auto z = std::next(base_z.begin()); z != base_z.end(); ++z)
      EXPECT_LE(*z - *std::prev(z), h.base_spacing + 1e-12) << "rows too far apart at z=" << *z;
  }
  EXPECT_LE(base_x.front(), h.base_spacing + 1e-9) << "the base does not reach the side wall x = 0";
  EXPECT_GE(base_x.back(), h.width - h.base_spacing - 1e-9)
      << "the base does not reach the side wall x = width";
  // Fill spheres: inside the walls, above the temporary floor, no overlap at all
  // (tolerance 0) with each other or with the base.
  for (std::size_t i : mobile) {
    const auto& c = p.x[i];
    EXPECT_TRUE(c[0] >= r && c[0] <= h.width - r) << "x=" << c[0];
    EXPECT_TRUE(c[1] >= 2 * r && c[1] <= h.height - r) << "y=" << c[1];
    EXPECT_TRUE(c[2] >= r && c[2] <= h.depth - r) << "z=" << c[2];
  }
  std::size_t overlaps = 0;
  for (std::size_t a = 0; a < p.size(); ++a)
    for (std::size_t bb = std::max<std::size_t>(a + 1, b.base_count); bb < p.size(); ++bb) {
      double dd = 0;
      for (int k = 0; k < 3; ++k) dd += (p.x[a][k] - p.x[bb][k]) * (p.x[a][k] - p.x[bb][k]);
      if (dd < d * d && overlaps++ < 5)
        ADD_FAILURE() << "spheres " << p.id[a] << " and " << p.id[bb] << " overlap: distance "
                      << std::sqrt(dd);
    }
  EXPECT_EQ(overlaps, 0u);
}

TEST(HopperFill, GeometryAndNoOverlap) {
  for (double opening : {4.0, 5.0, 6.0, 5.3}) {
    kdem::HopperConfig h = tiny_config();
    h.opening = opening;
    SCOPED_TRACE("opening " + std::to_string(opening));
    expect_valid_fill(h, kdem::build_hopper(h, 7));
  }
  kdem::HopperConfig h = tiny_config();
  h.width = 16.0;
  h.height = 20.0;
  h.fill = 600;
  h.base_spacing = 0.5;
  SCOPED_TRACE("16 x 20, base spacing 0.5");
  expect_valid_fill(h, kdem::build_hopper(h, 3));
}

// No sphere can pass the base outside the opening, at any depth: a sphere
// centred in the base plane y = 0 anywhere between the walls (x, z in [r, width -
// r] x [r, depth - r]) outside the opening's clear gap overlaps a base sphere.
TEST(HopperFill, TheBaseHasNoGapAtAnyDepth) {
  for (double depth : {1.2, 1.25, 2.0, 3.0, 5.0, 8.0}) {
    kdem::HopperConfig h = tiny_config();
    h.depth = depth;
    SCOPED_TRACE("depth " + std::to_string(depth));
    const kdem::HopperBuild b = kdem::build_hopper(h, 7);
    expect_valid_fill(h, b);
    const double r = 0.5 * h.diameter, xc = 0.5 * h.width;
    int open = 0;
    for (double x = r; x <= h.width - r; x += 0.05)
      for (double z = r; z <= h.depth - r + 1e-12; z += 0.05) {
        if (std::abs(x - xc) < 0.5 * h.opening) continue;  // the opening
        double nearest = 1e300;
        for (int i = 0; i < b.base_count; ++i) {
          const double dx = x - b.particles.x[i][0], dz = z - b.particles.x[i][2];
          nearest = std::min(nearest, dx * dx + dz * dz);
        }
        if (nearest >= 4 * r * r && open++ < 3)
          ADD_FAILURE() << "a sphere passes the base at x=" << x << " z=" << z;
      }
    EXPECT_EQ(open, 0);
  }
}

TEST(HopperFill, ReproducibleFromTheSeed) {
  const kdem::HopperConfig h = tiny_config();
  const auto a = kdem::build_hopper(h, 11), b = kdem::build_hopper(h, 11), c = kdem::build_hopper(h, 12);
  ASSERT_EQ(a.particles.size(), b.particles.size());
  EXPECT_EQ(a.particles.x, b.particles.x) << "same seed, different fill";
  EXPECT_EQ(a.particles.id, b.particles.id);
  EXPECT_EQ(a.base_count, c.base_count) << "the base does not depend on the seed";
  // Another seed: another fill (same base).
  std::size_t same = 0;
  const std::size_t n = std::min(a.particles.size(), c.particles.size());
  for (std::size_t i = a.base_count; i < n; ++i) same += a.particles.x[i] == c.particles.x[i];
  EXPECT_EQ(same, 0u) << "seeds 11 and 12 gave " << same << " identical fill positions";
  for (int i = 0; i < a.base_count; ++i) EXPECT_EQ(a.particles.x[i], c.particles.x[i]);
}

// The study's numbers: 45,000 insertions in 48 x 460 x 1.2. Sequential overlap
// deletion is random sequential addition with a fixed number of attempts. The
// centres live in a nearly 2-D region (47 x 459 d^2, only 0.2 d of z play): with an
// excluded area of about pi d^2 per kept sphere, the low-density estimate
// (A/pi)(1 - exp(-k pi/A)) gives ~6,900, and the 2-D RSA jamming coverage 0.547 caps
// it at ~15,000; overlapping exclusion zones put the real count in between, near
// 10^4 (the study: "about 10^4"; docs: ~10,400). 9,000..12,000 is that, +-15%.
TEST(HopperFill, StudySizeKeepsAboutTenThousand) {
  kdem::HopperConfig h;
  h.width = 48.0;
  h.height = 460.0;
  h.depth = 1.2;
  h.opening = 14.0;
  h.fill = 45000;
  for (std::uint64_t seed : {1u, 2u}) {
    const auto b = kdem::build_hopper(h, seed);
    const long kept = static_cast<long>(b.particles.size()) - b.base_count;
    EXPECT_GE(kept, 9000) << "seed " << seed;
    EXPECT_LE(kept, 12000) << "seed " << seed;
    EXPECT_EQ(b.inserted, 45000);
    // No overlaps here either (cell-sorted check: O(N)).
    const auto& p = b.particles;
    std::map<std::pair<int, int>, std::vector<std::size_t>> cells;
    for (std::size_t i = b.base_count; i < p.size(); ++i)
      cells[{static_cast<int>(std::floor(p.x[i][0])), static_cast<int>(std::floor(p.x[i][1]))}].push_back(i);
    std::size_t overlaps = 0;
    for (const auto& [key, list] : cells)
      for (int dx = -1; dx <= 1; ++dx)
        for (int dy = -1; dy <= 1; ++dy) {
          auto it = cells.find({key.first + dx, key.second + dy});
          if (it == cells.end()) continue;
          for (std::size_t i : list)
            for (std::size_t j : it->second) {
              if (j <= i) continue;
              double dd = 0;
              for (int k = 0; k < 3; ++k) dd += (p.x[i][k] - p.x[j][k]) * (p.x[i][k] - p.x[j][k]);
              overlaps += dd < 1.0;
            }
        }
    EXPECT_EQ(overlaps, 0u) << "seed " << seed;
  }
}

// ================================================================================
// 2. Settling
// ================================================================================

// The highest fill sphere's free-fall time to its resting height (centre at y = 1
// on the floor y = r): no pile is at rest before it.
double top_fall_time(const fs::path& initial_data) {
  const kdem::HostParticles p = kdem::read_lammps_data(initial_data.string());
  double top = 0;
  for (std::size_t i = 0; i < p.size(); ++i)
    if (p.type[i] == 1) top = std::max(top, p.x[i][1]);
  return std::sqrt(2.0 * std::max(0.0, top - 1.0));  // g = 1
}

// Checks shared by both settle outcomes: summary and /settle agree, the KE series
// is the one settling stopped on.
void expect_settle_records(const fs::path& out, double threshold) {
  const json s = read_json(out / "summary.json");
  kdem::h5::File f((out / "run.h5").string(), kdem::h5::File::Mode::Read);
  const auto t = f.read_double("/settle/t");
  const auto ke = f.read_double("/settle/ke_per_particle");
  ASSERT_FALSE(ke.empty());
  ASSERT_EQ(t.size(), ke.size());
  EXPECT_EQ(f.attr_double("/settle", "time"), s["settle_time"].get<double>());
  EXPECT_EQ(f.attr_int("/settle", "reached") != 0, s["settle_reached"].get<bool>());
  EXPECT_EQ(f.attr_double("/settle", "ke_per_particle"), s["settle_ke_per_particle"].get<double>());
  EXPECT_EQ(ke.back(), s["settle_ke_per_particle"].get<double>()) << "the reported KE is not the last check";
  EXPECT_NEAR(t.back(), s["settle_time"].get<double>(), 1e-9);
  // Settling stops at the first check below the threshold: none before it.
  for (std::size_t i = 0; i + 1 < ke.size(); ++i)
    EXPECT_GE(ke[i], threshold) << "check " << i << " at t=" << t[i];
  for (std::size_t i = 1; i < t.size(); ++i) EXPECT_LE(t[i] - t[i - 1], kSettleCheckEvery * kDt + 1e-9);
  EXPECT_EQ(s["particles_inserted"].get<long>(), kFill);
  // The drain starts with every kept sphere (none can leave while the floor is in).
  const kdem::HostParticles init = kdem::read_lammps_data((out / "initial.data").string());
  long kept = 0;
  for (int type : init.type) kept += type == 1;
  EXPECT_EQ(s["particles_initial"].get<long>(), kept);
}

TEST(HopperSettle, ReachableThresholdIsReachedAtRest) {
  const fs::path dir = tiny_dir();
  const double threshold = 1e-3;  // the pile gets there in ~15 tau (plateau ~1e-4)
  const auto r = kdem_cmd(dir,
                          "run scene.toml --set hopper.settle_ke=1e-3 --set hopper.settle_max_time=60 "
                          "--set hopper.drain_max_time=0.2");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const json s = read_json(dir / "out" / "summary.json");
  EXPECT_TRUE(s["settle_reached"].get<bool>()) << r.output;
  const double ke = s["settle_ke_per_particle"].get<double>();
  EXPECT_LT(ke, threshold);
  EXPECT_GT(ke, 0.0) << "a pile that just stopped still creeps";
  EXPECT_LT(s["settle_time"].get<double>(), 60.0);
  EXPECT_GE(s["settle_time"].get<double>(), top_fall_time(dir / "out" / "initial.data"))
      << "settled before the top sphere could have landed";
  EXPECT_NE(r.output.find("settled after"), std::string::npos) << r.output;
  expect_settle_records(dir / "out", threshold);
}

TEST(HopperSettle, UnreachableThresholdStopsAtTheCap) {
  const fs::path dir = tiny_dir();
  const double cap = 2.05;  // not a multiple of the check interval (0.1 tau)
  const auto r = kdem_cmd(dir,
                          "run scene.toml --set hopper.settle_ke=1e-9 --set hopper.settle_max_time=2.05 "
                          "--set hopper.drain_max_time=0.2");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const json s = read_json(dir / "out" / "summary.json");
  EXPECT_FALSE(s["settle_reached"].get<bool>());
  EXPECT_NEAR(s["settle_time"].get<double>(), cap, kSettleCheckEvery * kDt + 1e-9);
  EXPECT_GE(s["settle_ke_per_particle"].get<double>(), 1e-9);
  EXPECT_NE(r.output.find("NOT settled"), std::string::npos) << "the log must say so:\n" << r.output;
  EXPECT_GT(s["drain_time"].get<double>(), 0.0) << "the drain starts anyway";
  expect_settle_records(dir / "out", 1e-9);
}

// The fill starts at rest, so its mean KE is tiny for the first checks: at the
// first check (0.1 tau) every falling sphere has KE g^2 t^2 / 2 = 0.005. A threshold
// above that must not end settling while the fill is still in free fall; the pile
// cannot be at rest before its highest sphere has had time to land.
TEST(HopperSettle, DoesNotStopWhileTheFillIsStillFalling) {
  const fs::path dir = tiny_dir();
  const auto r = kdem_cmd(dir,
                          "run scene.toml --set hopper.settle_ke=1e-2 --set hopper.settle_max_time=60 "
                          "--set hopper.drain_max_time=0.2");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const json s = read_json(dir / "out" / "summary.json");
  const double fall = top_fall_time(dir / "out" / "initial.data");
  EXPECT_GE(s["settle_time"].get<double>(), fall)
      << "settling ended after " << s["settle_time"] << " tau with mean KE " << s["settle_ke_per_particle"]
      << ", but the top sphere needs " << fall << " tau to fall onto the pile";
}

// ================================================================================
// 3. Flow-rate fit
// ================================================================================

// Synthetic N(t): flat-then-accelerating start (N/N0 from 1 to 0.875), a steady
// line of slope -W down to N/N0 = 0.2, then an exponential tail; Gaussian noise.
struct Synthetic {
  std::vector<double> t, n;
};
constexpr double kN0 = 2000, kW = 12.5, kT1 = 40.0;
double synthetic_clean(double t) {
  const double n1 = kN0 - 0.5 * kW * kT1;  // 1750 at t1, slope -W there
  const double n_end = 0.2 * kN0;          // 400
  const double t2 = kT1 + (n1 - n_end) / kW;
  if (t < kT1) return kN0 - 0.5 * kW * t * t / kT1;
  if (t < t2) return n1 - kW * (t - kT1);
  return n_end * std::exp(-kW * (t - t2) / n_end);
}
Synthetic synthetic(std::mt19937_64& rng, double sigma) {
  std::normal_distribution<double> noise(0.0, sigma);
  Synthetic s;
  for (int i = 0; i <= 2400; ++i) {
    const double t = 0.1 * i;
    s.t.push_back(t);
    s.n.push_back(synthetic_clean(t) + (sigma > 0 ? noise(rng) : 0.0));
  }
  return s;
}

// The noise here is independent per sample (a measurement error on N), for which
// the OLS error is the right one: rate_err_ols is checked. A counted N(t) has no
// such noise; its fluctuations are those of the flow (correlated increments), for
// which rate_err, the batch-means error, is checked below.
TEST(HopperFlowFit, RecoversAKnownRateInTheSteadyWindow) {
  std::mt19937_64 rng(2024);
  // Noise-free: exact slope, and the window is the documented one.
  const Synthetic clean = synthetic(rng, 0.0);
  const kdem::FlowFit exact = kdem::fit_flow_rate(clean.t, clean.n, kN0, 0.85, 0.25);
  EXPECT_NEAR(exact.rate, kW, 1e-9);
  EXPECT_LT(exact.rate_err_ols, 1e-9);
  // N = 0.85 N0 = 1700 at t = 44; N = 0.25 N0 = 500 at t = 140 (both on the line).
  EXPECT_NEAR(exact.t_begin, 44.0, 0.1 + 1e-9);
  EXPECT_NEAR(exact.t_end, 140.0, 0.1 + 1e-9);
  int expected_points = 0;
  for (double v : clean.n) expected_points += v / kN0 <= 0.85 && v / kN0 >= 0.25;
  EXPECT_EQ(exact.points, expected_points);
  // The start and the tail are far from the line: a fit over everything is biased,
  // so the window is what makes the result right.
  const kdem::FlowFit all = kdem::fit_flow_rate(clean.t, clean.n, kN0, 1.0, 0.0);
  EXPECT_GT(std::abs(all.rate - kW), 0.2 * kW) << "the synthetic curve's non-linear parts are too weak";
  // steady_after: the window may start by time instead of by fill fraction. From
  // t = 40 (the end of the start-up, N/N0 = 0.875 > 0.85) the fit is still exact
  // and four tau longer; a time later than the fraction rule changes nothing.
  const kdem::FlowFit by_time = kdem::fit_flow_rate(clean.t, clean.n, kN0, 0.85, 0.25, 10, kT1);
  EXPECT_NEAR(by_time.rate, kW, 1e-9);
  EXPECT_NEAR(by_time.t_begin, kT1, 1e-9);
  EXPECT_NEAR(by_time.t_end, 140.0, 0.1 + 1e-9);
  const kdem::FlowFit late = kdem::fit_flow_rate(clean.t, clean.n, kN0, 0.85, 0.25, 10, 60.0);
  EXPECT_EQ(late.points, exact.points);
  EXPECT_EQ(late.t_begin, exact.t_begin);
  // Too early a time start takes in the transient, and the fit shows it.
  const kdem::FlowFit early = kdem::fit_flow_rate(clean.t, clean.n, kN0, 0.85, 0.25, 10, 10.0);
  EXPECT_NEAR(early.t_begin, 10.0, 1e-9);
  EXPECT_LT(early.rate, 0.99 * kW);
  EXPECT_FALSE(kdem::in_steady_window(0.9, 5.0, 0.85, 0.25, 0.0));
  EXPECT_TRUE(kdem::in_steady_window(0.9, 5.0, 0.85, 0.25, 5.0));
  EXPECT_FALSE(kdem::in_steady_window(0.2, 500.0, 0.85, 0.25, 5.0));

  // With noise: |W - W_true| < 3 sigma_err, and the reported error is the scatter of
  // the estimate over many realisations.
  const double sigma = 3.0;
  const int realisations = 500;
  std::vector<double> rates, errs;
  int outside3 = 0;
  for (int k = 0; k < realisations; ++k) {
    const Synthetic s = synthetic(rng, sigma);
    const kdem::FlowFit f = kdem::fit_flow_rate(s.t, s.n, kN0, 0.85, 0.25);
    ASSERT_GT(f.points, 900);
    ASSERT_GT(f.rate_err_ols, 0.0);
    if (k == 0) {
      EXPECT_LT(std::abs(f.rate - kW), 3 * f.rate_err_ols) << f.rate << " +- " << f.rate_err_ols;
    }
    outside3 += std::abs(f.rate - kW) > 3 * f.rate_err_ols;
    rates.push_back(f.rate);
    errs.push_back(f.rate_err_ols);
    EXPECT_NEAR(f.t_begin, 44.0, 2.0);
    EXPECT_NEAR(f.t_end, 140.0, 2.0);
  }
  double mean = 0, mean_err = 0;
  for (int k = 0; k < realisations; ++k) {
    mean += rates[k] / realisations;
    mean_err += errs[k] / realisations;
  }
  double var = 0;
  for (double r : rates) var += (r - mean) * (r - mean) / (realisations - 1);
  const double scatter = std::sqrt(var);
  // Expected error: sigma / sqrt(Sxx) for ~960 points over 96 tau.
  EXPECT_NEAR(mean_err / scatter, 1.0, 0.2) << "reported " << mean_err << ", empirical scatter " << scatter;
  // The window is chosen on the noisy N itself, so points near its edges are kept
  // or dropped with their noise: a small selection bias (about a quarter of an
  // error bar here), far below the reported error.
  EXPECT_LT(std::abs(mean - kW), 0.5 * scatter) << "biased estimate: mean " << mean;
  EXPECT_LE(outside3, realisations / 50) << "too many estimates beyond 3 reported errors (expect 0.3%)";
}

TEST(HopperFlowFit, CentralDerivativeOfALine) {
  std::vector<double> t, n;
  for (int i = 0; i < 20; ++i) {
    t.push_back(0.5 * i + (i % 3) * 0.01);  // uneven spacing
    n.push_back(100.0 - 3.0 * t.back());
  }
  const auto d = kdem::central_derivative(t, n);
  ASSERT_EQ(d.size(), t.size());
  for (double v : d) EXPECT_NEAR(v, -3.0, 1e-9);
}

// ================================================================================
// 4. Units
// ================================================================================

TEST(HopperUnits, SteelSpheresInGramsPerSecond) {
  kdem::PhysicalConfig steel;  // the defaults are the study's: steel, 2.5 mm, 7.8 g/cm^3, g = 9.81
  EXPECT_EQ(steel.diameter_m, 2.5e-3);
  EXPECT_EQ(steel.density_g_cm3, 7.8);
  EXPECT_EQ(steel.g_m_s2, 9.81);
  // Independently in SI: V = pi d^3 / 6 m^3, rho = 7800 kg/m^3, grams = 1000 kg.
  const double d = 2.5e-3, rho_si = 7800.0, g = 9.81;
  const double mass_g = 1000.0 * rho_si * (M_PI / 6.0) * d * d * d;
  const double tau_s = std::sqrt(d / g);
  EXPECT_NEAR(kdem::sphere_mass_g(steel), mass_g, 1e-12 * mass_g);
  EXPECT_NEAR(kdem::tau_seconds(steel), tau_s, 1e-12 * tau_s);
  // By hand: m = 7.8 * 0.52360 * 0.015625 = 0.063814 g, tau = sqrt(2.5484e-4) = 0.015964 s.
  EXPECT_NEAR(kdem::sphere_mass_g(steel), 0.063814, 1e-6);
  EXPECT_NEAR(kdem::tau_seconds(steel), 0.015964, 1e-6);
  EXPECT_NEAR(kdem::rate_g_per_s(1.0, steel), 3.9974, 1e-4);
  for (double w : {0.0, 1.0, 17.3, 250.0})
    EXPECT_NEAR(kdem::rate_g_per_s(w, steel), w * mass_g / tau_s, 1e-12 * (1 + w * mass_g / tau_s)) << w;
  // Scaling: m ~ rho d^3, tau ~ sqrt(d/g): rate ~ rho d^2.5 g^0.5.
  kdem::PhysicalConfig other = steel;
  other.diameter_m = 5e-3;
  other.density_g_cm3 = 2.5;
  other.g_m_s2 = 1.62;
  const double expect =
      kdem::rate_g_per_s(1.0, steel) * (2.5 / 7.8) * std::pow(2.0, 2.5) * std::sqrt(1.62 / 9.81);
  EXPECT_NEAR(kdem::rate_g_per_s(1.0, other), expect, 1e-12 * expect);
}

// ================================================================================
// 5. HDF5
// ================================================================================

TEST(HopperH5, RoundTripIsExact) {
  const fs::path dir = kdem_test::scratch_dir();
  const fs::path file = dir / "t.h5";
  const double nan = std::numeric_limits<double>::quiet_NaN(), inf = std::numeric_limits<double>::infinity();
  const std::vector<double> doubles = {0.0, -0.0, 1.0 / 3.0, -2.5e-310, 1e308, nan, inf, -inf, M_PI};
  const std::vector<std::int64_t> ints = {0, -1, 42, std::numeric_limits<std::int64_t>::max(),
                                          std::numeric_limits<std::int64_t>::min()};
  std::vector<double> matrix;  // 4 x 3
  for (int i = 0; i < 12; ++i) matrix.push_back(std::sqrt(2.0) * i - 5.0);
  std::vector<std::int64_t> imatrix = {1, 2, 3, 4, 5, 6};  // 3 x 2
  {
    kdem::h5::File f(file.string(), kdem::h5::File::Mode::Create);
    f.group("/a/b/c");
    f.write("/a/b/doubles", doubles);
    f.write("/a/ints", ints);
    f.write("/m/matrix", matrix, 3);
    f.write("/m/imatrix", imatrix, 2);
    f.write("/empty", std::vector<double>{});
    f.write("/over", std::vector<double>{1, 2, 3});
    f.write("/over", std::vector<double>{9});  // overwrite
    f.attr("/", "name", std::string("kdem test"));
    f.attr("/", "empty_string", std::string());
    f.attr("/a/b/c", "x", 1.0 / 7.0);
    f.attr("/a/b/c", "x", -1.0 / 7.0);  // overwrite
    f.attr("/a/b/c", "n", static_cast<std::int64_t>(-123456789012345));
    f.attr("/a/b/doubles", "units", std::string("tau"));
  }
  kdem::h5::File f(file.string(), kdem::h5::File::Mode::Read);
  EXPECT_TRUE(f.exists("/a/b/c"));
  EXPECT_TRUE(f.exists("/m/matrix"));
  EXPECT_FALSE(f.exists("/nope"));
  const auto d = f.read_double("/a/b/doubles");
  ASSERT_EQ(d.size(), doubles.size());
  for (std::size_t i = 0; i < d.size(); ++i) EXPECT_EQ(bits_of(d[i]), bits_of(doubles[i])) << i;
  EXPECT_EQ(f.read_int("/a/ints"), ints);
  const auto m = f.read_double("/m/matrix");
  EXPECT_EQ(m, matrix);
  EXPECT_EQ(f.read_int("/m/imatrix"), imatrix);
  EXPECT_TRUE(f.read_double("/empty").empty());
  EXPECT_EQ(f.read_double("/over"), std::vector<double>{9});
  EXPECT_EQ(f.attr_string("/", "name"), "kdem test");
  EXPECT_EQ(f.attr_string("/", "empty_string"), "");
  EXPECT_EQ(bits_of(f.attr_double("/a/b/c", "x")), bits_of(-1.0 / 7.0));
  EXPECT_EQ(f.attr_int("/a/b/c", "n"), -123456789012345);
  EXPECT_EQ(f.attr_string("/a/b/doubles", "units"), "tau");
  EXPECT_THROW(f.read_double("/missing"), std::exception);
  EXPECT_THROW(f.attr_double("/", "missing"), std::exception);
  // Shapes: row-major rows x cols; vectors are 1-D.
  EXPECT_EQ(dataset_dims(file, "/m/matrix"), (std::vector<hsize_t>{4, 3}));
  EXPECT_EQ(dataset_dims(file, "/m/imatrix"), (std::vector<hsize_t>{3, 2}));
  EXPECT_EQ(dataset_dims(file, "/a/b/doubles"), (std::vector<hsize_t>{doubles.size()}));
  const H5Contents c = read_h5(file);
  EXPECT_FALSE(c.datasets.at("/m/matrix").integer);
  EXPECT_TRUE(c.datasets.at("/m/imatrix").integer);
  // Reading a file that is not HDF5 fails cleanly.
  write_text(dir / "not.h5", "plain text");
  EXPECT_THROW(kdem::h5::File((dir / "not.h5").string(), kdem::h5::File::Mode::Read), std::exception);
}

TEST(HopperH5, RunFileAgreesWithSummary) {
  const fs::path dir = tiny_dir();
  const auto r = kdem_cmd(dir, "run scene.toml --set hopper.mu_wall=0.45 --set run.seed=9");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const fs::path out = dir / "out";
  const json s = read_json(out / "summary.json");
  ASSERT_TRUE(s.is_object());
  kdem::h5::File f((out / "run.h5").string(), kdem::h5::File::Mode::Read);
  EXPECT_EQ(f.attr_double("/flow", "rate"), s["flow_rate"].get<double>());
  EXPECT_EQ(f.attr_double("/flow", "rate_err"), s["flow_rate_err"].get<double>());
  EXPECT_EQ(f.attr_double("/flow", "rate_g_per_s"), s["flow_rate_g_per_s"].get<double>());
  EXPECT_EQ(f.attr_double("/flow", "rate_err_g_per_s"), s["flow_rate_err_g_per_s"].get<double>());
  EXPECT_EQ(f.attr_int("/flow", "points"), s["flow_fit_points"].get<std::int64_t>());
  EXPECT_EQ(f.attr_double("/flow", "t_begin"), s["flow_fit_window"][0].get<double>());
  EXPECT_EQ(f.attr_double("/flow", "t_end"), s["flow_fit_window"][1].get<double>());
  EXPECT_EQ(f.attr_string("/", "end_reason"), s["end_reason"].get<std::string>());
  EXPECT_EQ(f.attr_double("/packing", "mean"), s["packing_fraction_outlet"].get<double>());
  EXPECT_EQ(f.attr_int("/", "threads"), s["threads"].get<std::int64_t>());
  EXPECT_EQ(f.attr_string("/", "backend"), s["backend"].get<std::string>());
  // The device it ran on and what the binary was compiled for, in both.
  EXPECT_EQ(f.attr_string("/", "device"), s["device"].get<std::string>());
  EXPECT_FALSE(s["device"].get<std::string>().empty());
  EXPECT_EQ(f.attr_string("/", "architecture"), s["architecture"].get<std::string>());
  EXPECT_EQ(s["architecture"].get<std::string>().rfind("host ", 0), 0u) << s["architecture"];
  // The overrides are what ran.
  EXPECT_EQ(f.attr_double("/parameters", "mu_wall"), 0.45);
  EXPECT_EQ(s["mu_wall"].get<double>(), 0.45);
  EXPECT_EQ(f.attr_int("/parameters", "seed"), 9);
  EXPECT_EQ(f.attr_double("/parameters", "opening"), kOpening);
  EXPECT_EQ(f.attr_int("/parameters", "fill"), kFill);
  // N(t): from particles_initial, never increasing, ending at particles_left.
  const auto t = f.read_double("/timeseries/t");
  const auto n = f.read_double("/timeseries/N");
  ASSERT_GE(n.size(), 3u);
  ASSERT_EQ(t.size(), n.size());
  EXPECT_EQ(t.front(), 0.0);
  EXPECT_EQ(n.front(), s["particles_initial"].get<double>());
  for (std::size_t i = 1; i < n.size(); ++i) {
    EXPECT_LE(n[i], n[i - 1]) << "N grew at t=" << t[i];
    EXPECT_GT(t[i], t[i - 1]);
  }
  EXPECT_EQ(n.back(), s["particles_left"].get<double>());
  EXPECT_NEAR(t.back(), s["drain_time"].get<double>(), 1e-12);
  EXPECT_LT(n.back(), n.front()) << "nothing drained";
  // /final_state: particles_left mobile spheres (type 1) plus the untouched base.
  const auto type = f.read_int("/final_state/type");
  const auto id = f.read_int("/final_state/id");
  const auto x = f.read_double("/final_state/x");
  const auto v = f.read_double("/final_state/v");
  ASSERT_EQ(x.size(), 3 * type.size());
  ASSERT_EQ(v.size(), 3 * type.size());
  EXPECT_EQ(dataset_dims(out / "run.h5", "/final_state/x"), (std::vector<hsize_t>{type.size(), 3}));
  EXPECT_TRUE(std::is_sorted(id.begin(), id.end()));
  std::int64_t mobile = 0;
  const kdem::HopperBuild built = kdem::build_hopper(tiny_config(), 9);
  std::int64_t base = 0;
  for (std::size_t i = 0; i < type.size(); ++i) {
    if (type[i] == 1) {
      ++mobile;
      EXPECT_GE(x[3 * i + 1], -1.0) << "a sphere below the outlet line was not removed";
    } else {
      ASSERT_EQ(type[i], 2);
      ++base;
      // Frozen: where the build put it, at rest.
      ASSERT_LT(static_cast<std::size_t>(id[i] - 1), built.particles.size());
      const auto& x0 = built.particles.x[id[i] - 1];
      for (int k = 0; k < 3; ++k) {
        EXPECT_EQ(x[3 * i + k], x0[k]) << "base sphere " << id[i] << " moved";
        EXPECT_EQ(v[3 * i + k], 0.0) << "base sphere " << id[i] << " moves";
      }
    }
  }
  EXPECT_EQ(mobile, s["particles_left"].get<std::int64_t>());
  EXPECT_EQ(base, built.base_count);
  EXPECT_EQ(s["particles"].get<std::int64_t>(), mobile + base);
  EXPECT_EQ(s["particles_initial"].get<std::int64_t>(),
            static_cast<std::int64_t>(built.particles.size()) - built.base_count)
      << "the run's fill is not build_hopper(seed)";
}

// ================================================================================
// 6. Resume
// ================================================================================

TEST(HopperResume, KillAndInterruptResumeBitIdentical) {
  const fs::path dir = tiny_dir();
  // A: uninterrupted.
  const auto a = kdem_cmd(dir, "run scene.toml --set output.dir=\\\"A\\\"");
  ASSERT_EQ(a.exit_code, 0) << a.output;
  ASSERT_FALSE(fs::exists(dir / "A" / "checkpoint.h5")) << "a finished run removes its checkpoint";

  // B: periodic checkpoints; SIGKILL once a checkpoint from inside the steady
  // window (drain, accumulators in use, tracked positions of 3 samples in the
  // ring: a Lagrangian a_y already summed) is on disk; resume.
  {
    const pid_t pid = spawn_kdem(
        dir, {"run", "scene.toml", "--set", "output.dir=\"B\"", "--set", "output.checkpoint_every=500"}, 1,
        dir / "B.log");
    ASSERT_GT(pid, 0);
    int status = 0;
    CheckpointInfo info;
    const bool ready = wait_until(
        pid,
        [&] {
          return read_checkpoint_info(dir / "B" / "checkpoint.h5", info) && info.flow_samples > 0 &&
                 info.track_samples >= 3;
        },
        240, status);
    if (!ready)
      FAIL() << "run B ended (status " << status << ") before a checkpoint in the steady window:\n"
             << read_text(dir / "B.log");
    EXPECT_EQ(info.phase, 1) << "accumulating outside the drain";
    kill(pid, SIGKILL);
    const int st = wait_exit(pid, 60);
    ASSERT_TRUE(WIFSIGNALED(st) && WTERMSIG(st) == SIGKILL) << "status " << st;
    // What SIGKILL left is a complete, readable checkpoint.
    CheckpointInfo left;
    ASSERT_TRUE(read_checkpoint_info(dir / "B" / "checkpoint.h5", left))
        << "the checkpoint after SIGKILL is not valid HDF5";
    EXPECT_TRUE(read_h5(dir / "B" / "checkpoint.h5").ok);
    EXPECT_GE(left.step, info.step);
    EXPECT_EQ(left.step % 500, 0) << "periodic checkpoints are at multiples of checkpoint_every";
    EXPECT_GT(left.particles, 0);
    EXPECT_FALSE(fs::exists(dir / "B" / "run.h5")) << "the killed run did not finish";
    const auto rb = kdem_cmd(dir, "run --resume B");
    ASSERT_EQ(rb.exit_code, 0) << rb.output;
    EXPECT_NE(rb.output.find("resuming at step " + std::to_string(left.step)), std::string::npos)
        << rb.output;
    EXPECT_FALSE(fs::exists(dir / "B" / "checkpoint.h5")) << "a finished run removes its checkpoint";
  }

  // C: no periodic checkpoints, 2 threads (the signal may land on a worker thread);
  // SIGINT while settling -> exit 130 with a checkpoint; resumed on 1 thread.
  {
    const pid_t pid = spawn_kdem(dir, {"run", "scene.toml", "--set", "output.dir=\"C\""}, 2, dir / "C.log");
    ASSERT_GT(pid, 0);
    int status = 0;
    const bool ready = wait_until(
        pid, [&] { return read_text(dir / "C.log").find("[fill]") != std::string::npos; }, 120, status);
    if (!ready)
      FAIL() << "run C ended (status " << status << ") before it started settling:\n"
             << read_text(dir / "C.log");
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    kill(pid, SIGINT);
    const int st = wait_exit(pid, 120);
    ASSERT_TRUE(WIFEXITED(st)) << "status " << st << "\n" << read_text(dir / "C.log");
    ASSERT_EQ(WEXITSTATUS(st), 130) << read_text(dir / "C.log");
    CheckpointInfo info;
    ASSERT_TRUE(read_checkpoint_info(dir / "C" / "checkpoint.h5", info)) << "SIGINT left no valid checkpoint";
    EXPECT_NE(read_text(dir / "C.log").find("--resume"), std::string::npos)
        << "the log should say how to go on";
    const auto rc = kdem_cmd(dir, "run --resume C");
    ASSERT_EQ(rc.exit_code, 0) << rc.output;
    EXPECT_FALSE(fs::exists(dir / "C" / "checkpoint.h5"));
  }

  // Everything but the timings is identical. list_builds (a per-process counter of
  // neighbour-list builds) has its own test below; memory_bytes(_per_particle)
  // follow the list capacities, which grow on demand within one process.
  const std::set<std::string> skip_summary = {"wall_seconds", "particle_steps_per_second", "list_builds",
                                              "memory_bytes", "memory_bytes_per_particle"};
  expect_same_run_h5(dir / "A" / "run.h5", dir / "B" / "run.h5", {}, "A vs B (SIGKILL + resume)");
  expect_same_run_h5(dir / "A" / "run.h5", dir / "C" / "run.h5", {}, "A vs C (SIGINT + resume)");
  expect_same_summary(dir / "A" / "summary.json", dir / "B" / "summary.json", skip_summary, "A vs B");
  expect_same_summary(dir / "A" / "summary.json", dir / "C" / "summary.json", skip_summary, "A vs C");
  // The runs measured something: a resume that lost the accumulators would still
  // compare equal if they were empty.
  const json s = read_json(dir / "A" / "summary.json");
  EXPECT_GT(s["flow_fit_points"].get<int>(), 10);
  kdem::h5::File f((dir / "A" / "run.h5").string(), kdem::h5::File::Mode::Read);
  EXPECT_GT(f.attr_int("/field", "samples"), 0);
  double tracked = 0;
  for (double n : f.read_double("/centreline/count_lagrangian")) tracked += n;
  EXPECT_GT(tracked, 0) << "no Lagrangian a_y summed";
}

// The Lagrangian centre line (docs/hopper.md) is the seed paper's finite
// difference of positions: computed here again from a dump written at every
// tracked sample, (y(t+T) - 2 y(t) + y(t-T)) / T^2 of each mobile sphere present
// at all three frames whose middle frame lies in the centre column, binned by
// its middle height, over the triples inside the steady window.
TEST(HopperCentreLine, LagrangianIsTheFiniteDifferenceOfTheDumpedPositions) {
  const fs::path dir = tiny_dir();
  const auto r = kdem_cmd(dir,
                          "run scene.toml --set hopper.track_every=500 --set output.dump='\"traj.dump\"' "
                          "--set output.dump_every=500");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  kdem::h5::File f((dir / "out" / "run.h5").string(), kdem::h5::File::Mode::Read);
  const auto ay = f.read_double("/centreline/ay_lagrangian"),
             n = f.read_double("/centreline/count_lagrangian");
  const double T = f.attr_double("/centreline", "track_interval");
  ASSERT_DOUBLE_EQ(T, 0.05);
  const json s = read_json(dir / "out" / "summary.json");
  const auto window = s["flow_fit_window"].get<std::vector<double>>();
  const auto drain_start = static_cast<std::int64_t>(std::llround(s["settle_time"].get<double>() / 1e-4));
  const auto frames = kdem_test::read_dump(dir / "out" / "traj.dump");
  const double xc = 7.0;  // width / 2
  std::vector<double> count(ay.size(), 0.0), sum(ay.size(), 0.0);
  for (std::size_t k = 1; k + 1 < frames.size(); ++k) {
    const auto &a = frames[k - 1], &b = frames[k], &c = frames[k + 1];
    const double ta = (a.step - drain_start) * 1e-4, tc = (c.step - drain_start) * 1e-4;
    if (b.step - a.step != 500 || c.step - b.step != 500 || ta < window[0] - 1e-9 || tc > window[1] + 1e-9)
      continue;
    for (const auto& [id, row] : b.atoms) {
      if (b.type.at(id) != 1 || !a.atoms.count(id) || !c.atoms.count(id)) continue;
      const double xm = row[0], ym = row[1];
      if ((xm - xc) * (xm - xc) >= 0.25 || ym < 0 || ym >= static_cast<double>(ay.size())) continue;
      const auto cell = static_cast<std::size_t>(ym);
      count[cell] += 1;
      sum[cell] += (c.atoms.at(id)[1] - 2 * ym + a.atoms.at(id)[1]) / (T * T);
    }
  }
  double total = 0;
  for (std::size_t cell = 0; cell < ay.size(); ++cell) {
    EXPECT_EQ(n[cell], count[cell]) << "cell " << cell;
    total += count[cell];
    if (count[cell] > 0) {
      EXPECT_NEAR(ay[cell], sum[cell] / count[cell], 1e-6) << "cell " << cell;
    }
  }
  EXPECT_GT(total, 50) << "too few tracked spheres to test anything";
  // Near the opening the spheres accelerate downwards (a_y < 0 within a few d).
  EXPECT_LT(ay[0], 0.0);
  EXPECT_NE(s["features"]["diagnostics"].dump().find("centreline_tracked"), std::string::npos);

  // 0 turns it off: neither computed nor written; a negative interval is refused.
  const auto off = kdem_cmd(dir,
                            "run scene.toml --set hopper.track_every=0 --set hopper.drain_max_time=1 --set "
                            "output.dir='\"off\"'");
  ASSERT_EQ(off.exit_code, 0) << off.output;
  kdem::h5::File g((dir / "off" / "run.h5").string(), kdem::h5::File::Mode::Read);
  EXPECT_FALSE(g.exists("/centreline/ay_lagrangian"));
  EXPECT_EQ(
      read_json(dir / "off" / "summary.json")["features"]["diagnostics"].dump().find("centreline_tracked"),
      std::string::npos);
  const auto bad = kdem_cmd(dir, "run scene.toml --set hopper.track_every=-1");
  EXPECT_EQ(bad.exit_code, 2) << bad.output;
  EXPECT_NE(bad.output.find("track_every"), std::string::npos) << bad.output;
}

// ================================================================================
// 7. Clog
// ================================================================================

TEST(HopperClog, NarrowOpeningClogsWithinTheClogTime) {
  const fs::path dir = tiny_dir();
  const double clog_time = 5.0;
  // 1.8 diameters: an arch spans it almost at once. drain_max_time is left at its
  // default (1e6 tau): only the clog rule can end this run.
  const auto r = kdem_cmd(dir,
                          "run scene.toml --set hopper.opening=1.8 --set hopper.clog_time=5 "
                          "--set hopper.settle_max_time=3 --set hopper.drain_max_time=1e6",
                          1, 240);
  ASSERT_NE(r.exit_code, 137) << "the run hung (killed after 240 s)";
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const json s = read_json(dir / "out" / "summary.json");
  EXPECT_TRUE(s["clogged"].get<bool>());
  EXPECT_EQ(s["end_reason"].get<std::string>(), "clogged");
  const long n0 = s["particles_initial"].get<long>(), left = s["particles_left"].get<long>();
  EXPECT_GT(left, 0);
  EXPECT_GT(left, n0 / 2) << "a 1.8 d opening should stop the flow early";
  // The run ends clog_time after the last sphere left: between the last two N
  // samples around that removal (+- a step either way).
  kdem::h5::File f((dir / "out" / "run.h5").string(), kdem::h5::File::Mode::Read);
  const auto t = f.read_double("/timeseries/t");
  const auto n = f.read_double("/timeseries/N");
  ASSERT_FALSE(n.empty());
  EXPECT_EQ(n.back(), static_cast<double>(left));
  std::size_t k = 0;
  while (n[k] != n.back()) ++k;  // first sample with the final count
  const double drain = s["drain_time"].get<double>();
  const double after = drain - clog_time;  // = time of the last removal
  if (k == 0) {
    EXPECT_NEAR(after, 0.0, 2 * kDt) << "nothing left, so the clog is declared at clog_time";
  } else {
    EXPECT_GT(after, t[k - 1] - 2 * kDt) << "ended less than clog_time after the last removal";
    EXPECT_LE(after, t[k] + 2 * kDt) << "ended later than clog_time after the last removal";
  }
  EXPECT_GE(drain, clog_time - 2 * kDt);
  EXPECT_NEAR(f.attr_double("/parameters", "clog_time"), clog_time, 0.0);
  EXPECT_EQ(f.attr_string("/", "end_reason"), "clogged");
  // No sample in the steady window: no fit, no packing samples (null, not NaN text).
  if (s["flow_fit_points"].get<int>() < 2) {
    EXPECT_EQ(s["flow_rate"].get<double>(), 0.0);
  }
  if (s["packing_samples"].get<int>() == 0) {
    EXPECT_TRUE(s["packing_fraction_outlet"].is_null());
  }
  // The clog is an arch: spheres at rest over the opening.
  const OverOpening o = spheres_over_opening(dir / "out" / "run.h5", kWidth, 1.8);
  EXPECT_GE(o.resting, 2) << "no arch at rest over the opening:\n" << o.listing;
}

// drain_stop_fraction ends the drain at the first step with N/N0 below it.
TEST(HopperClog, StopFractionEndsTheDrain) {
  const fs::path dir = tiny_dir();
  const auto r =
      kdem_cmd(dir, "run scene.toml --set hopper.drain_stop_fraction=0.6 --set hopper.drain_max_time=1e6");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const json s = read_json(dir / "out" / "summary.json");
  EXPECT_EQ(s["end_reason"].get<std::string>(), "stop_fraction");
  EXPECT_FALSE(s["clogged"].get<bool>());
  const double n0 = s["particles_initial"].get<double>(), left = s["particles_left"].get<double>();
  EXPECT_LT(left / n0, 0.6);
  EXPECT_GE((left + 3) / n0, 0.6) << "stopped well after N/N0 crossed 0.6";
  kdem::h5::File f((dir / "out" / "run.h5").string(), kdem::h5::File::Mode::Read);
  const auto n = f.read_double("/timeseries/N");
  ASSERT_GE(n.size(), 2u);
  EXPECT_EQ(n.back(), left);
  for (std::size_t i = 0; i + 1 < n.size(); ++i)
    EXPECT_GE(n[i] / n0, 0.6) << "sample " << i << " already below";
}

// ================================================================================
// 8. End to end
// ================================================================================

TEST(HopperEndToEnd, DrainsAndMeasures) {
  const fs::path dir = tiny_dir();
  // A settled pile (1e-3 per sphere) drains through a 5 d opening until only the
  // dead zones on the flat base are left (no removal for clog_time) or it empties.
  const auto r = kdem_cmd(dir,
                          "run scene.toml --set hopper.settle_ke=1e-3 --set hopper.settle_max_time=60 "
                          "--set hopper.drain_max_time=1e6");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const fs::path out = dir / "out";
  const json s = read_json(out / "summary.json");
  ASSERT_TRUE(s.is_object());
  const std::string reason = s["end_reason"].get<std::string>();
  EXPECT_TRUE(reason == "empty" || reason == "clogged" || reason == "stalled") << reason;
  EXPECT_EQ(s["clogged"].get<bool>(), reason == "clogged");
  const double n0 = s["particles_initial"].get<double>();
  EXPECT_LT(s["particles_left"].get<double>(), 0.25 * n0) << "a 5 d opening should drain most of the pile";

  kdem::h5::File f((out / "run.h5").string(), kdem::h5::File::Mode::Read);
  const auto t = f.read_double("/timeseries/t"), n = f.read_double("/timeseries/N");
  const auto frac = f.read_double("/timeseries/fill_fraction"), dndt = f.read_double("/timeseries/dNdt");
  ASSERT_EQ(t.size(), n.size());
  ASSERT_EQ(frac.size(), n.size());
  ASSERT_EQ(dndt.size(), n.size());
  for (std::size_t i = 0; i < n.size(); ++i) EXPECT_DOUBLE_EQ(frac[i], n[i] / n0);
  for (std::size_t i = 0; i + 1 < t.size(); ++i)
    if (i + 2 < t.size()) {
      EXPECT_NEAR(t[i + 1] - t[i], kSampleEvery * kDt, 1e-9) << "sample spacing at " << i;
    }
  // dN/dt: central differences of N(t), one-sided at the ends.
  const auto my_dndt = kdem::central_derivative(t, n);
  for (std::size_t i = 1; i + 1 < n.size(); ++i)
    EXPECT_NEAR(dndt[i], (n[i + 1] - n[i - 1]) / (t[i + 1] - t[i - 1]), 1e-9) << i;
  EXPECT_EQ(dndt, my_dndt);

  // Flow rate: positive, with an error smaller than itself; the OLS line through
  // the samples with N/N0 in [0.25, 0.85], recomputed here.
  const double w = s["flow_rate"].get<double>(), w_err = s["flow_rate_err_ols"].get<double>();
  EXPECT_GT(w, 0.0);
  EXPECT_GE(w_err, 0.0);
  EXPECT_LT(w_err, 0.2 * w);
  std::vector<double> wt, wn;
  for (std::size_t i = 0; i < n.size(); ++i)
    if (n[i] / n0 <= 0.85 && n[i] / n0 >= 0.25) {
      wt.push_back(t[i]);
      wn.push_back(n[i]);
    }
  ASSERT_GE(wt.size(), 10u);
  EXPECT_EQ(s["flow_fit_points"].get<std::size_t>(), wt.size());
  EXPECT_EQ(s["flow_fit_window"][0].get<double>(), wt.front());
  EXPECT_EQ(s["flow_fit_window"][1].get<double>(), wt.back());
  double tm = 0, nm = 0;
  for (std::size_t i = 0; i < wt.size(); ++i) {
    tm += wt[i] / wt.size();
    nm += wn[i] / wt.size();
  }
  double sxx = 0, sxy = 0;
  for (std::size_t i = 0; i < wt.size(); ++i) {
    sxx += (wt[i] - tm) * (wt[i] - tm);
    sxy += (wt[i] - tm) * (wn[i] - nm);
  }
  const double slope = sxy / sxx;
  double rss = 0;
  for (std::size_t i = 0; i < wt.size(); ++i) rss += std::pow(wn[i] - nm - slope * (wt[i] - tm), 2);
  EXPECT_NEAR(w, -slope, 1e-9 * w);
  EXPECT_NEAR(w_err, std::sqrt(rss / (wt.size() - 2) / sxx), 1e-6 * w_err);
  // flow_rate_err: batch means over 10 runs of consecutive intervals, recomputed.
  {
    const std::size_t m = wt.size() - 1;
    std::vector<double> rates;
    for (std::size_t b = 0; b < 10; ++b) {
      const std::size_t lo = b * m / 10, hi = (b + 1) * m / 10;
      rates.push_back((wn[lo] - wn[hi]) / (wt[hi] - wt[lo]));
    }
    double mean = 0, var = 0;
    for (double rate : rates) mean += rate / 10;
    for (double rate : rates) var += (rate - mean) * (rate - mean) / 9;
    EXPECT_NEAR(s["flow_rate_err"].get<double>(), std::sqrt(var / 10), 1e-9 * (1 + w));
    EXPECT_EQ(s["flow_rate_batches"].get<int>(), 10);
  }
  // The line is the flow: the chord across the window agrees to 25%.
  const double chord = (wn.front() - wn.back()) / (wt.back() - wt.front());
  EXPECT_NEAR(chord / w, 1.0, 0.25) << "chord " << chord << " vs fit " << w;
  // Order of magnitude (2-D Beverloo): W = C rho_2D sqrt(g) (a - k d)^1.5 with a dense
  // monolayer rho_2D ~ 1 / d^2, k ~ 1 and C of order 1.
  const double beverloo = std::pow(kOpening - 1.0, 1.5);
  EXPECT_GT(w / beverloo, 0.2);
  EXPECT_LT(w / beverloo, 2.0);
  // In g/s with the default steel spheres.
  const kdem::PhysicalConfig steel{};
  EXPECT_NEAR(s["flow_rate_g_per_s"].get<double>(), kdem::rate_g_per_s(w, steel),
              1e-12 * kdem::rate_g_per_s(w, steel));
  EXPECT_NEAR(s["flow_rate_err_g_per_s"].get<double>(),
              kdem::rate_g_per_s(s["flow_rate_err"].get<double>(), steel), 1e-12 * (1 + w));
  EXPECT_NEAR(s["flow_rate_g_per_s"].get<double>() / w, 0.063814 / 0.015964, 1e-3 * 4.0);

  // Packing fraction at the opening: in (0, 1), and below what a monolayer can
  // hold on average (hexagonal disks in a 1.2 d slab: 0.504; z play adds ~4%).
  const auto phi = f.read_double("/packing/phi"), pt = f.read_double("/packing/t");
  ASSERT_EQ(phi.size(), pt.size());
  ASSERT_GE(phi.size(), 3u);
  EXPECT_EQ(s["packing_samples"].get<std::size_t>(), phi.size());
  double pm = 0;
  for (double v : phi) {
    EXPECT_GE(v, 0.0);
    EXPECT_LT(v, 1.0);
    pm += v / phi.size();
  }
  double pv = 0;
  for (double v : phi) pv += (v - pm) * (v - pm) / (phi.size() - 1);
  const double pack = s["packing_fraction_outlet"].get<double>();
  EXPECT_GT(pack, 0.0);
  EXPECT_LT(pack, 0.55);
  EXPECT_NEAR(pack, pm, 1e-12);
  EXPECT_NEAR(s["packing_fraction_outlet_std"].get<double>(), std::sqrt(pv), 1e-12);
  for (double v : pt) {
    EXPECT_GE(v, wt.front() - kSampleEvery * kDt - 1e-9) << "packing sample before the steady window";
    EXPECT_LE(v, wt.back() + kSampleEvery * kDt + 1e-9) << "packing sample after the steady window";
  }

  // Exit profile: ceil(a / exit_bin) bins across the opening, centred on it; h >= 0
  // where there were spheres, NaN where none; faster in the middle than at the
  // edges (the orifice velocity profile), and no more than free fall from the top.
  const fs::path h5 = out / "run.h5";
  const std::size_t bins = static_cast<std::size_t>(std::ceil(kOpening / kExitBin - 1e-9));
  EXPECT_EQ(dataset_dims(h5, "/exit/x"), (std::vector<hsize_t>{bins}));
  EXPECT_EQ(dataset_dims(h5, "/exit/h"), (std::vector<hsize_t>{bins}));
  EXPECT_EQ(dataset_dims(h5, "/exit/count"), (std::vector<hsize_t>{bins}));
  const auto ex = f.read_double("/exit/x"), eh = f.read_double("/exit/h"), ec = f.read_double("/exit/count");
  double mid_h = 0, mid_c = 0, edge_h = 0, edge_c = 0;
  for (std::size_t b = 0; b < bins; ++b) {
    EXPECT_NEAR(ex[b], -0.5 * kOpening + (b + 0.5) * kExitBin, 1e-12);
    if (ec[b] == 0) {
      EXPECT_TRUE(std::isnan(eh[b])) << b;
      continue;
    }
    EXPECT_GE(eh[b], 0.0) << b;
    EXPECT_LT(eh[b], kHeight) << b;
    (std::abs(ex[b]) < 0.25 * kOpening ? mid_h : edge_h) += eh[b] * ec[b];
    (std::abs(ex[b]) < 0.25 * kOpening ? mid_c : edge_c) += ec[b];
  }
  ASSERT_GT(mid_c, 0.0);
  ASSERT_GT(edge_c, 0.0);
  EXPECT_GT(mid_h / mid_c, edge_h / edge_c) << "exit profile not peaked in the middle";
  EXPECT_NEAR(ex[bins / 2 - 1], -ex[bins / 2], 1e-12);

  // Exit samples: every sphere counted in the profile, once per flow sample, as
  // (x from the centre, h); binned again they give the profile's counts and means
  // (the profile sums in fixed point: equal to 1e-9), and h_sd their spread.
  const auto sx = f.read_double("/exit/samples_x"), sh = f.read_double("/exit/samples_h");
  const auto hsd = f.read_double("/exit/h_sd");
  ASSERT_EQ(sx.size(), sh.size());
  EXPECT_EQ(f.attr_int("/exit", "samples_dropped"), 0);
  std::vector<double> n_bin(bins, 0), h_bin(bins, 0), h2_bin(bins, 0);
  for (std::size_t k = 0; k < sx.size(); ++k) {
    ASSERT_LT(std::abs(sx[k]), 0.5 * kOpening) << k;
    const auto b = static_cast<std::size_t>((sx[k] + 0.5 * kOpening) / kExitBin);
    n_bin[b] += 1;
    h_bin[b] += sh[k];
    h2_bin[b] += sh[k] * sh[k];
  }
  double total = 0;
  for (std::size_t b = 0; b < bins; ++b) {
    total += ec[b];
    EXPECT_EQ(n_bin[b], ec[b]) << b;
    if (n_bin[b] > 0) {
      EXPECT_NEAR(h_bin[b] / n_bin[b], eh[b], 1e-9 * (1 + eh[b])) << b;
    }
    if (n_bin[b] > 1) {
      const double var = (h2_bin[b] - h_bin[b] * h_bin[b] / n_bin[b]) / (n_bin[b] - 1);
      EXPECT_NEAR(hsd[b], std::sqrt(std::max(0.0, var)), 1e-9 * (1 + hsd[b])) << b;
    } else {
      EXPECT_TRUE(std::isnan(hsd[b])) << b;
    }
  }
  EXPECT_EQ(static_cast<double>(sx.size()), total);
  EXPECT_GT(total, 0.0);

  // Velocity field: ny x nx cells; speed = |(vx, vy)| where occupied, NaN where not;
  // the flow goes down.
  const std::size_t nx = static_cast<std::size_t>(std::ceil(kWidth / kFieldCell - 1e-9));
  const std::size_t ny = static_cast<std::size_t>(std::ceil(kFieldHeight / kFieldCell - 1e-9));
  for (const char* name : {"/field/vx", "/field/vy", "/field/speed", "/field/count"})
    EXPECT_EQ(dataset_dims(h5, name), (std::vector<hsize_t>{ny, nx})) << name;
  for (const char* name : {"/field/curve_x", "/field/curve10_y", "/field/curve50_y"})
    EXPECT_EQ(dataset_dims(h5, name), (std::vector<hsize_t>{nx})) << name;
  EXPECT_EQ(f.attr_int("/field", "nx"), static_cast<std::int64_t>(nx));
  EXPECT_EQ(f.attr_int("/field", "ny"), static_cast<std::int64_t>(ny));
  const auto vx = f.read_double("/field/vx"), vy = f.read_double("/field/vy");
  const auto sp = f.read_double("/field/speed"), fc = f.read_double("/field/count");
  double vy_sum = 0, c_sum = 0;
  for (std::size_t c = 0; c < nx * ny; ++c) {
    if (fc[c] == 0) {
      EXPECT_TRUE(std::isnan(sp[c])) << c;
      continue;
    }
    EXPECT_NEAR(sp[c], std::hypot(vx[c], vy[c]), 1e-12 * (1 + sp[c])) << c;
    vy_sum += vy[c] * fc[c];
    c_sum += fc[c];
  }
  EXPECT_GT(c_sum, 0.0);
  EXPECT_LT(vy_sum / c_sum, 0.0) << "the mean flow is not downwards";
  // Curves lie inside the field region, on cell centres, 50% not above 10%.
  const auto c10 = f.read_double("/field/curve10_y"), c50 = f.read_double("/field/curve50_y");
  for (std::size_t x = 0; x < nx; ++x) {
    if (!std::isnan(c10[x])) {
      EXPECT_GT(c10[x], 0.0);
      EXPECT_LT(c10[x], kFieldHeight);
    }
    if (!std::isnan(c50[x]) && !std::isnan(c10[x])) {
      EXPECT_LE(c50[x], c10[x]) << x;
    }
    if (!std::isnan(c50[x])) {
      EXPECT_FALSE(std::isnan(c10[x])) << "a 50% point but no 10% point at column " << x;
    }
  }

  // Centre line: ceil(field_height) 1 x 1 cells; spheres accelerate downwards into
  // the opening; a_y = v_y dv_y/dy by central differences.
  const std::size_t cn = static_cast<std::size_t>(std::ceil(kFieldHeight - 1e-9));
  for (const char* name : {"/centreline/y", "/centreline/vy", "/centreline/ay", "/centreline/count"})
    EXPECT_EQ(dataset_dims(h5, name), (std::vector<hsize_t>{cn})) << name;
  const auto cy = f.read_double("/centreline/y"), cvy = f.read_double("/centreline/vy");
  const auto cay = f.read_double("/centreline/ay"), ccount = f.read_double("/centreline/count");
  ASSERT_GT(ccount[0], 0.0);
  ASSERT_GT(ccount[1], 0.0);
  EXPECT_LT(cvy[0], 0.0);
  EXPECT_LT(cvy[0], cvy[1]) << "no faster at the opening than one diameter above";
  EXPECT_LT(cay[0], 0.0) << "no downward acceleration into the opening";
  for (std::size_t y = 0; y < cn; ++y) {
    EXPECT_DOUBLE_EQ(cy[y], y + 0.5);
    const std::size_t lo = y == 0 ? 0 : y - 1, hi = std::min(cn - 1, y + 1);
    const double expect = cvy[y] * (cvy[hi] - cvy[lo]) / (cy[hi] - cy[lo]);
    if (std::isnan(expect))
      EXPECT_TRUE(std::isnan(cay[y])) << y;
    else
      EXPECT_NEAR(cay[y], expect, 1e-12 * (1 + std::abs(expect))) << y;
  }
}

// hopper.exit_samples caps the record at whole flow samples (the first ones,
// the rest counted as dropped); 0 records none and keeps the profile.
TEST(HopperExitSamples, TheCapKeepsWholeSamplesAndZeroRecordsNone) {
  const fs::path dir = tiny_dir();
  const auto full = kdem_cmd(dir, "run scene.toml --set output.dir=full");
  ASSERT_EQ(full.exit_code, 0) << full.output;
  const auto capped = kdem_cmd(dir, "run scene.toml --set output.dir=capped --set hopper.exit_samples=40");
  ASSERT_EQ(capped.exit_code, 0) << capped.output;
  const auto none = kdem_cmd(dir, "run scene.toml --set output.dir=none --set hopper.exit_samples=0");
  ASSERT_EQ(none.exit_code, 0) << none.output;
  kdem::h5::File f((dir / "full" / "run.h5").string(), kdem::h5::File::Mode::Read);
  kdem::h5::File c((dir / "capped" / "run.h5").string(), kdem::h5::File::Mode::Read);
  kdem::h5::File z((dir / "none" / "run.h5").string(), kdem::h5::File::Mode::Read);
  const auto fx = f.read_double("/exit/samples_x"), cx = c.read_double("/exit/samples_x");
  ASSERT_GT(fx.size(), 40u);
  ASSERT_GT(cx.size(), 0u);
  EXPECT_LE(cx.size(), 40u);
  EXPECT_EQ(static_cast<std::size_t>(c.attr_int("/exit", "samples_dropped")) + cx.size(), fx.size());
  EXPECT_TRUE(std::equal(cx.begin(), cx.end(), fx.begin())) << "the first samples, whole";
  EXPECT_TRUE(z.read_double("/exit/samples_x").empty());
  const auto zh = z.read_double("/exit/h"), fh = f.read_double("/exit/h");  // NaN in empty bins: bits
  ASSERT_EQ(zh.size(), fh.size());
  EXPECT_EQ(std::memcmp(zh.data(), fh.data(), zh.size() * sizeof(double)), 0)
      << "the profile does not depend on the samples";
  const auto bad = kdem_cmd(dir, "run scene.toml --set output.dir=bad --set hopper.exit_samples=-1");
  EXPECT_EQ(bad.exit_code, 2) << bad.output;
  EXPECT_NE(bad.output.find("hopper.exit_samples must be >= 0"), std::string::npos) << bad.output;
}

// end_reason against the final state it was decided on (docs/hopper.md): "clogged"
// means an arch, spheres resting over the opening; "stalled" means none there (the
// flat base's stagnant zones are all that is left); "empty" means none at all.
// Same run as DrainsAndMeasures: a 5 d opening that drains to its dead zones.
TEST(HopperEndToEnd, EndReasonMatchesTheFinalState) {
  const fs::path dir = tiny_dir();
  const auto r = kdem_cmd(dir,
                          "run scene.toml --set hopper.settle_ke=1e-3 --set hopper.settle_max_time=60 "
                          "--set hopper.drain_max_time=1e6");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const json s = read_json(dir / "out" / "summary.json");
  const std::string reason = s["end_reason"].get<std::string>();
  const OverOpening o = spheres_over_opening(dir / "out" / "run.h5", kWidth, kOpening);
  if (reason == "clogged") {
    EXPECT_GE(o.resting, 1) << "reported clogged, but no sphere rests over the opening (" << o.any
                            << " moving through it):\n"
                            << o.listing;
  } else if (reason == "stalled") {
    // Stalled: nothing rests in or over the opening (a sphere may still be
    // rolling off a stagnant zone into it when the clog time runs out).
    EXPECT_EQ(o.resting, 0) << o.listing;
  } else {
    EXPECT_EQ(reason, "empty");
    EXPECT_EQ(s["particles_left"].get<int>(), 0);
  }
}

TEST(HopperEndToEnd, PlotWritesTheSevenFigures) {
  const fs::path dir = tiny_dir();
  const auto r = kdem_cmd(dir, "run scene.toml");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const auto p = kdem_cmd(dir, "plot out");
  EXPECT_EQ(p.exit_code, 0) << p.output;
  for (const char* name : {"fill.png", "dndt.png", "exit_profile.png", "exit_scatter.png",
                           "velocity_field.png", "centreline_acceleration.png", "packing_fraction.png"}) {
    const fs::path png = dir / "out" / "plots" / name;
    ASSERT_TRUE(fs::exists(png)) << name << "\n" << p.output;
    const std::string head = read_text(png).substr(0, 8);
    EXPECT_EQ(head, std::string("\x89PNG\r\n\x1a\n", 8)) << name << " is not a PNG";
    EXPECT_GT(fs::file_size(png), 1000u) << name;
  }
  // The plot script starts without a shell: a folder named like a command runs none.
  const std::string hostile = "a';touch PWNED;'$(touch PWNED2)`touch PWNED3`";
  fs::copy(dir / "out", dir / hostile, fs::copy_options::recursive);
  fs::remove_all(dir / hostile / "plots");
  std::vector<std::string> args = {"plot", hostile};
  const pid_t pid = spawn_kdem(dir, args, 1, dir / "hostile.log");
  const int st = wait_exit(pid, 300);
  EXPECT_TRUE(WIFEXITED(st) && WEXITSTATUS(st) == 0) << read_text(dir / "hostile.log");
  EXPECT_TRUE(fs::exists(dir / hostile / "plots" / "fill.png")) << read_text(dir / "hostile.log");
  for (const char* f : {"PWNED", "PWNED2", "PWNED3"}) EXPECT_FALSE(fs::exists(dir / f)) << f;
}

// ================================================================================
// 9. Thread count
// ================================================================================

TEST(HopperThreads, OneAndTwoThreadsBitIdentical) {
  const fs::path dir = tiny_dir();
  // Shorter than the default (2-thread runs are slow on loaded cores), still well
  // into the steady window.
  const std::string keys = "run scene.toml --set hopper.settle_max_time=2 --set hopper.drain_max_time=7 ";
  const auto one = kdem_cmd(dir, keys + "--set output.dir=\\\"T1\\\"", 1);
  ASSERT_EQ(one.exit_code, 0) << one.output;
  const auto two = kdem_cmd(dir, keys + "--set output.dir=\\\"T2\\\"", 2);
  ASSERT_EQ(two.exit_code, 0) << two.output;
  const json j1 = read_json(dir / "T1" / "summary.json"), j2 = read_json(dir / "T2" / "summary.json");
  ASSERT_EQ(j1["threads"].get<int>(), 1) << "OMP_NUM_THREADS=1 was not honoured";
  ASSERT_EQ(j2["threads"].get<int>(), 2) << "OMP_NUM_THREADS=2 was not honoured";
  expect_same_run_h5(dir / "T1" / "run.h5", dir / "T2" / "run.h5", {"/:threads"}, "1 vs 2 threads");
  expect_same_summary(dir / "T1" / "summary.json", dir / "T2" / "summary.json",
                      {"wall_seconds", "particle_steps_per_second", "threads"}, "1 vs 2 threads");
  EXPECT_GT(j1["flow_fit_points"].get<int>(), 10) << "the comparison covered no measurement";
}

// ================================================================================
// 10. Bad input
// ================================================================================

class HopperBadInput : public ::testing::Test {
 protected:
  fs::path dir;
  void SetUp() override { dir = tiny_dir(); }
  void expect_input_error(const std::string& args, const std::string& expected) {
    const auto r = kdem_cmd(dir, args, 1, 60);
    EXPECT_EQ(r.exit_code, 2) << args << "\n" << r.output;
    EXPECT_NE(r.output.find(expected), std::string::npos) << args << ": expected '" << expected << "' in:\n"
                                                          << r.output;
    EXPECT_FALSE(fs::exists(dir / "out" / "summary.json")) << args;
  }
};

TEST_F(HopperBadInput, HopperKeysAreChecked) {
  const std::pair<std::string, std::string> cases[] = {
      {"--set hopper.opening=14.0", "hopper.opening"},  // = width
      {"--set hopper.opening=20", "hopper.opening"},    // > width
      {"--set hopper.opening=12.5", "hopper.opening"},  // leaves < 1 d of base per side
      {"--set hopper.opening=0", "hopper.opening"},
      {"--set hopper.mu_wall=-0.1", "hopper.mu_wall"},
      {"--set hopper.mu_side=-1", "hopper.mu_side"},
      {"--set hopper.fill=0", "hopper.fill"},
      {"--set hopper.depth=0.5", "hopper.depth"},
      {"--set hopper.width=-3", "hopper.width"},
      {"--set hopper.settle_ke=0", "hopper.settle_ke"},
      {"--set hopper.settle_max_time=-1", "hopper.settle_max_time"},
      {"--set hopper.clog_time=0", "hopper.clog_time"},
      {"--set hopper.sample_every=0", "hopper.sample_every"},
      {"--set hopper.steady_to=0.9", "steady_to"},
      {"--set hopper.steady_after=-1", "hopper.steady_after"},
      {"--set hopper.widht=3", "hopper.widht"},
      {"--set hopper.fill=2.5", "hopper.fill"},
      {"--set hopper.drain_stop_fraction=1", "hopper.drain_stop_fraction"},
      {"--set hopper.drain_stop_fraction=-0.1", "hopper.drain_stop_fraction"},
  };
  for (const auto& [set, key] : cases) expect_input_error("run scene.toml " + set, key);
}

TEST_F(HopperBadInput, HopperSceneSections) {
  write_text(dir / "p.data", "");
  write_text(dir / "with_particles.toml", std::string(kTinyScene) + "\n[particles]\ndata = \"p.data\"\n");
  expect_input_error("run with_particles.toml", "[particles]");
  write_text(dir / "with_walls.toml", std::string(kTinyScene) + "\n[[walls]]\nplane = \"y\"\nlo = 0.0\n");
  expect_input_error("run with_walls.toml", "[[walls]]");
}

TEST_F(HopperBadInput, ResumeNeedsACheckpoint) {
  fs::create_directories(dir / "empty");
  expect_input_error("run --resume empty", "checkpoint.h5");
  expect_input_error("run --resume does_not_exist", "does_not_exist");
  expect_input_error("run scene.toml --resume empty", "--resume");
  expect_input_error("plot empty", "run.h5");
  // A checkpoint that is not HDF5: an error naming the file, and no run.
  fs::create_directories(dir / "broken");
  write_text(dir / "broken" / "checkpoint.h5", "not an HDF5 file");
  const auto r = kdem_cmd(dir, "run --resume broken", 1, 60);
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("checkpoint.h5"), std::string::npos) << r.output;
  EXPECT_FALSE(fs::exists(dir / "broken" / "run.h5"));
  // An HDF5 file without kdem's seal (tests/test_reliability.cpp has the damage
  // of every kind), and a sealed one of another kind (a settled pile's).
  fs::create_directories(dir / "unsealed");
  {
    kdem::h5::File f((dir / "unsealed" / "checkpoint.h5").string(), kdem::h5::File::Mode::Create);
    f.attr("/", "kind", std::string("kdem hopper checkpoint"));
  }
  expect_input_error("run --resume unsealed", "unsealed/checkpoint.h5: it has no kdem seal");
  fs::create_directories(dir / "pile");
  kdem::h5::write_sealed((dir / "pile" / "checkpoint.h5").string(),
                         [](kdem::h5::File& f) { f.attr("/", "kind", std::string("kdem hopper pile")); });
  expect_input_error("run --resume pile", "pile/checkpoint.h5: it is not a kdem hopper checkpoint");
  EXPECT_FALSE(fs::exists(dir / "pile" / "run.h5"));
}

// The command line as a new user tries it: kdem's own help (not Kokkos'), and an
// unknown subcommand or option is bad input (exit 2) that names it.
TEST_F(HopperBadInput, CommandLineHelpAndUnknownWords) {
  const auto help = kdem_cmd(dir, "--help", 1, 60);
  EXPECT_EQ(help.exit_code, 0) << help.output;
  EXPECT_NE(help.output.find("kdem: discrete-element"), std::string::npos) << help.output;
  EXPECT_NE(help.output.find("study"), std::string::npos) << help.output;
  EXPECT_EQ(help.output.find("--kokkos-help"), std::string::npos) << "Kokkos' help block printed:\n"
                                                                  << help.output;
  const auto run_help = kdem_cmd(dir, "run --help", 1, 60);
  EXPECT_EQ(run_help.exit_code, 0) << run_help.output;
  EXPECT_NE(run_help.output.find("--resume"), std::string::npos) << run_help.output;
  EXPECT_EQ(run_help.output.find("--kokkos-help"), std::string::npos) << run_help.output;
  const auto bogus = kdem_cmd(dir, "bogus", 1, 60);
  EXPECT_EQ(bogus.exit_code, 2) << bogus.output;
  EXPECT_NE(bogus.output.find("unknown subcommand 'bogus'"), std::string::npos) << bogus.output;
  const auto option = kdem_cmd(dir, "run --bogus-option", 1, 60);
  EXPECT_EQ(option.exit_code, 2) << option.output;
  EXPECT_NE(option.output.find("--bogus-option"), std::string::npos) << option.output;
  const auto none = kdem_cmd(dir, "", 1, 60);
  EXPECT_EQ(none.exit_code, 2) << none.output;
  // Kokkos still gets its own arguments, the thread count in either Kokkos
  // spelling (3.4 knows only --kokkos-threads, 4.3 and later only
  // --kokkos-num-threads; compat.hpp passes on the one this Kokkos knows).
  const auto spelled = kdem_cmd(dir, "version --kokkos-num-threads=1", 2, 60);
  EXPECT_EQ(spelled.exit_code, 0) << spelled.output;
  EXPECT_NE(spelled.output.find("threads 1\n"), std::string::npos) << spelled.output;
  const auto threads = kdem_cmd(dir, "version --kokkos-threads=1", 2, 60);
  EXPECT_EQ(threads.exit_code, 0) << threads.output;
  EXPECT_NE(threads.output.find("threads 1\n"), std::string::npos) << threads.output;
  // `kdem version` names the backend, the device and what the binary was built for.
  for (const char* line : {"\nbackend ", "\ndevice ", "\narchitecture host "})
    EXPECT_NE(threads.output.find(line), std::string::npos) << line << " missing in:\n" << threads.output;
}

}  // namespace

// ================================================================================
// Snapshots: OVITO (LAMMPS dump) and ParaView (HDF5 + XDMF)
// ================================================================================

TEST(HopperSnapshots, DumpAndXdmfDescribeTheSameFrames) {
  const fs::path dir = tiny_dir();
  const auto r = kdem_cmd(dir,
                          "run scene.toml --set output.dump='\"traj.dump\"' --set output.dump_every=20000 "
                          "--set output.snapshots_h5=true");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const auto frames = kdem_test::read_dump(dir / "out" / "traj.dump");
  ASSERT_GE(frames.size(), 3u);
  const std::string xdmf = read_text(dir / "out" / "snapshots.xdmf");
  std::size_t grids = 0;
  for (std::size_t at = xdmf.find("GridType=\"Uniform\""); at != std::string::npos;
       at = xdmf.find("GridType=\"Uniform\"", at + 1))
    ++grids;
  EXPECT_EQ(grids, frames.size()) << "one XDMF grid per dump frame";
  for (const auto& f : frames) {
    char name[64];
    std::snprintf(name, sizeof name, "snapshots/step_%012lld.h5", static_cast<long long>(f.step));
    EXPECT_NE(xdmf.find(name), std::string::npos) << name << " is not indexed";
    kdem::h5::File h((dir / "out" / name).string(), kdem::h5::File::Mode::Read);
    EXPECT_EQ(h.attr_int("/", "step"), f.step);
    const auto id = h.read_int("/id");
    const auto x = h.read_double("/position");
    ASSERT_EQ(id.size(), f.atoms.size());
    ASSERT_EQ(x.size(), 3 * id.size());
    for (std::size_t i = 0; i < id.size(); ++i) {  // the same positions as the dump frame
      const auto& row = f.atoms.at(id[i]);
      for (int c = 0; c < 3; ++c) EXPECT_EQ(x[3 * i + c], row[c]);
    }
    EXPECT_NE(xdmf.find("NumberOfElements=\"" + std::to_string(id.size()) + "\""), std::string::npos);
  }
}

// ================================================================================
// 9. Batches: many hoppers as replicas of one engine (run_hopper_batch, kdem study)
// ================================================================================

namespace {

// Shorter than the tiny hopper's defaults (the batch tests run many of them); the
// stress slabs are on so that every per-replica measurement kernel is compared.
const char* const kBatchStudy = R"([study]
name = "batch"
base = "scene.toml"
seeds = 1
share_settle = false
[scene.hopper]
fill = 260
settle_max_time = 1.5
clog_time = 2.0
field_every = 100
stress_every = 500
[sweep.hopper]
opening = [4.0, 6.0]
mu_wall = [0.0, 0.9]
drain_max_time = [1.0, 3.0]
[output]
dir = "S"
)";

// Summary keys that describe the process rather than the replica's physics.
const std::set<std::string> kBatchSkipSummary = {"wall_seconds", "particle_steps_per_second", "list_builds",
                                                 "memory_bytes", "memory_bytes_per_particle"};

std::vector<std::string> batch_replica_names(const fs::path& dir) {
  std::vector<std::string> names;
  for (const auto& r : kdem::load_study((dir / "study.toml").string(), {}).replicas) names.push_back(r.name);
  return names;
}

void expect_same_replicas(const fs::path& dir, const std::string& a, const std::string& b) {
  const std::string what = a + " vs " + b;
  for (const std::string& name : batch_replica_names(dir)) {
    const fs::path ra = dir / a / "replicas" / name, rb = dir / b / "replicas" / name;
    expect_same_run_h5(ra / "run.h5", rb / "run.h5", {}, what + " " + name);
    expect_same_summary(ra / "summary.json", rb / "summary.json", kBatchSkipSummary, what + " " + name);
  }
}

TEST(HopperBatch, BatchedStudyEqualsSequentialStudyAndSingleRuns) {
  const fs::path dir = tiny_dir();
  write_text(dir / "study.toml", kBatchStudy);
  const auto seq = kdem_cmd(dir, "study study.toml --set study.batch_size=1 --set output.dir=\\\"SEQ\\\"");
  ASSERT_EQ(seq.exit_code, 0) << seq.output;
  const auto bat = kdem_cmd(dir, "study study.toml --set output.dir=\\\"BAT\\\"");
  ASSERT_EQ(bat.exit_code, 0) << bat.output;
  const std::vector<std::string> names = batch_replica_names(dir);
  ASSERT_EQ(names.size(), 8u);
  expect_same_replicas(dir, "SEQ", "BAT");

  // How they ran: one batch of 4 (auto size) against 4 runs alone.
  const json eb = read_json(dir / "BAT" / "study.json")["execution"];
  ASSERT_EQ(eb["batches"].size(), 1u) << eb.dump();
  EXPECT_EQ(eb["batches"][0]["replicas"], 8);
  EXPECT_EQ(eb["replicas_alone"], 0);
  EXPECT_GT(eb["batch_particle_steps_per_second"].get<double>(), 0.0);
  const json es = read_json(dir / "SEQ" / "study.json")["execution"];
  EXPECT_EQ(es["batches"].size(), 0u);
  EXPECT_EQ(es["replicas_alone"], 8);

  // The replicas ended at different steps (different openings and frictions), so
  // the later ones ran on after the earlier ones had left the engine.
  std::set<std::int64_t> steps;
  for (const std::string& name : names)
    steps.insert(read_json(dir / "BAT" / "replicas" / name / "summary.json")["steps"].get<std::int64_t>());
  EXPECT_GT(steps.size(), 1u);

  // A batched replica is a single `kdem run` of its scene.
  const kdem::Study st = kdem::load_study((dir / "study.toml").string(), {"output.dir=BAT"});
  const auto& rep = st.replicas[7];  // the last to finish
  std::string sets;
  for (const auto& o : rep.overrides)
    if (o.rfind("output.dir=", 0) != 0) sets += " --set '" + o + "'";
  const auto single = kdem_cmd(dir, "run scene.toml --set output.dir=\\\"single\\\"" + sets);
  ASSERT_EQ(single.exit_code, 0) << single.output;
  expect_same_run_h5(dir / "BAT" / "replicas" / rep.name / "run.h5", dir / "single" / "run.h5", {},
                     "batch vs run");
  expect_same_summary(dir / "BAT" / "replicas" / rep.name / "summary.json", dir / "single" / "summary.json",
                      kBatchSkipSummary, "batch vs run");

  // Interrupted once some replicas are done: exit 130, the finished ones keep
  // their outputs, the rest start again on the next `kdem study` and the results
  // are those of the uninterrupted study.
  const pid_t pid =
      spawn_kdem(dir, {"study", "study.toml", "--set", "output.dir=\"INT\""}, 1, dir / "INT.log");
  ASSERT_GT(pid, 0);
  int status = 0;
  const auto finished = [&] {
    int n = 0;
    for (const std::string& name : names) n += fs::exists(dir / "INT" / "replicas" / name / "replica.json");
    return n;
  };
  const bool ready = wait_until(
      pid, [&] { return finished() > 0; }, 240, status);
  if (!ready)
    FAIL() << "the batch ended (status " << status << ") before a replica finished:\n"
           << read_text(dir / "INT.log");
  kill(pid, SIGINT);
  const int ist = wait_exit(pid, 120);
  ASSERT_TRUE(WIFEXITED(ist)) << "status " << ist << "\n" << read_text(dir / "INT.log");
  ASSERT_EQ(WEXITSTATUS(ist), 130) << read_text(dir / "INT.log");
  const int kept = finished();
  ASSERT_GT(kept, 0);
  ASSERT_LT(kept, 8) << "the whole batch finished before the signal:\n" << read_text(dir / "INT.log");
  for (const std::string& name : names)
    if (!fs::exists(dir / "INT" / "replicas" / name / "replica.json")) {
      EXPECT_FALSE(fs::exists(dir / "INT" / "replicas" / name / "run.h5")) << name << ": half-written";
      EXPECT_FALSE(fs::exists(dir / "INT" / "replicas" / name / "checkpoint.h5")) << name;
    }
  const auto again = kdem_cmd(dir, "study study.toml --set output.dir=\\\"INT\\\"");
  ASSERT_EQ(again.exit_code, 0) << again.output;
  EXPECT_NE(
      again.output.find(std::to_string(kept) + " already finished, " + std::to_string(8 - kept) + " to run"),
      std::string::npos)
      << again.output;
  expect_same_replicas(dir, "SEQ", "INT");
}

// One replica's simulation error stops its engine: the batch is recorded as
// failed and its other replicas complete alone, equal to their single runs.
TEST(HopperBatch, FailingReplicaDoesNotFailTheOthers) {
  const fs::path dir = tiny_dir();
  // kn = 10: the pile's weight presses the soft spheres far beyond the overlap
  // limit while settling (dt stays the batch's: the soft law is stable).
  std::string study = kBatchStudy;
  study.replace(study.find("mu_wall = [0.0, 0.9]\ndrain_max_time = [1.0, 3.0]"),
                std::string("mu_wall = [0.0, 0.9]\ndrain_max_time = [1.0, 3.0]").size(), "");
  study += "[sweep.contact]\nkn = [200000.0, 10.0]\n";
  write_text(dir / "study.toml", study);
  const auto r = kdem_cmd(dir,
                          "study study.toml --set sweep.hopper.opening=[6.0] --set hopper.drain_max_time=2.0 "
                          "--set output.dir=\\\"F\\\"");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const json ex = read_json(dir / "F" / "study.json")["execution"];
  ASSERT_EQ(ex["batches"].size(), 1u) << ex.dump();
  EXPECT_TRUE(ex["batches"][0].contains("error")) << ex.dump();
  EXPECT_EQ(ex["replicas_alone"], 2);
  const kdem::Study st =
      kdem::load_study((dir / "study.toml").string(),
                       {"sweep.hopper.opening=[6.0]", "hopper.drain_max_time=2.0", "output.dir=F"});
  ASSERT_EQ(st.replicas.size(), 2u);
  int done = 0, failed = 0;
  for (const auto& rep : st.replicas) {
    const std::string status = read_json(dir / rep.scene.output.dir / "replica.json")["status"];
    done += status == "done";
    failed += status == "failed";
  }
  EXPECT_EQ(done, 1);
  EXPECT_EQ(failed, 1);
}

// run_hopper_batch directly: replicas that differ in opening, wall friction, seed
// and fill count (so in particle count, settling and drain time) each equal
// run_hopper of the same scene.
// A stop signal between two runs of one process (kdem study's replicas, kdem
// accuracy's ladder) is kept: the handlers stay for the process, so the signal
// neither ends it unannounced nor is lost, and the next run stops at once (130).
// In a child process (a death test), since the signal stays set for the rest of it.
TEST(HopperSignals, AStopBetweenTwoRunsStopsTheNextAtOnce) {
  ::testing::FLAGS_gtest_death_test_style = "threadsafe";
  const fs::path dir = kdem_test::scratch_dir();
  EXPECT_EXIT(
      {
        kdem::Scene s = kdem::load_scene_text(
            kTinyScene, "<tiny>",
            {"hopper.settle_max_time=0.5", "hopper.drain_max_time=0.5", "output.checkpoint_every=0",
             "output.dir=\"" + (dir / "first").string() + "\""});
        const int first = kdem::run_hopper(s, false);
        std::raise(SIGINT);  // between the two runs
        const bool seen = kdem::stop_requested();
        s.output.dir = (dir / "second").string();
        const int second = kdem::run_hopper(s, false);
        std::_Exit(first == 0 && seen && second == 130 ? 0 : 10 + first + 2 * seen);
      },
      ::testing::ExitedWithCode(0), "");
}

TEST(HopperBatch, MixedReplicasEqualTheirSingleRuns) {
  const fs::path dir = tiny_dir();
  const std::vector<std::vector<std::string>> variants = {
      {"hopper.opening=4.0", "hopper.mu_wall=0.0", "run.seed=3", "hopper.fill=200",
       "hopper.drain_max_time=2.0"},
      {"hopper.opening=6.5", "hopper.mu_wall=0.9", "run.seed=7", "hopper.fill=300",
       "hopper.drain_max_time=3.0"},
      {"hopper.opening=5.0", "hopper.mu_wall=0.3", "run.seed=11", "hopper.fill=150",
       "hopper.settle_max_time=1.0", "hopper.drain_max_time=1.5"}};
  const std::vector<std::string> common = {"hopper.settle_max_time=1.5", "hopper.clog_time=2.0",
                                           "hopper.stress_every=500"};
  std::vector<kdem::Scene> batch, single;
  for (std::size_t k = 0; k < variants.size(); ++k) {
    std::vector<std::string> o = common;
    o.insert(o.end(), variants[k].begin(), variants[k].end());
    o.push_back("output.dir=\"" + (dir / ("B" + std::to_string(k))).string() + "\"");
    batch.push_back(kdem::load_scene_text(kTinyScene, "<tiny>", o));
    o.back() = "output.dir=\"" + (dir / ("S" + std::to_string(k))).string() + "\"";
    single.push_back(kdem::load_scene_text(kTinyScene, "<tiny>", o));
  }
  std::vector<std::size_t> order;
  kdem::BatchStats stats;
  ASSERT_EQ(kdem::run_hopper_batch(batch, &stats, [&](std::size_t k) { order.push_back(k); }), 0);
  ASSERT_EQ(order.size(), variants.size());
  EXPECT_EQ(stats.replicas, 3);
  EXPECT_GT(stats.particle_steps, 0.0);
  for (std::size_t k = 0; k < variants.size(); ++k) {
    ASSERT_EQ(kdem::run_hopper(single[k], false), 0);
    const std::string what = "replica " + std::to_string(k);
    expect_same_run_h5(dir / ("B" + std::to_string(k)) / "run.h5", dir / ("S" + std::to_string(k)) / "run.h5",
                       {}, what);
    expect_same_summary(dir / ("B" + std::to_string(k)) / "summary.json",
                        dir / ("S" + std::to_string(k)) / "summary.json", kBatchSkipSummary, what);
    EXPECT_EQ(read_text(dir / ("B" + std::to_string(k)) / "initial.data"),
              read_text(dir / ("S" + std::to_string(k)) / "initial.data"));
  }
  std::set<std::int64_t> steps;
  for (std::size_t k = 0; k < variants.size(); ++k)
    steps.insert(read_json(dir / ("B" + std::to_string(k)) / "summary.json")["steps"].get<std::int64_t>());
  EXPECT_EQ(steps.size(), variants.size()) << "the replicas should finish at different steps";
  // Scenes with different timesteps cannot share a batch.
  std::vector<kdem::Scene> mixed_dt = {batch[0], batch[1]};
  mixed_dt[1].run.dt = 5e-5;
  EXPECT_THROW(kdem::run_hopper_batch(mixed_dt), kdem::InputError);
}

// ================================================================================
// 10. Issue 9: settling that ends, piles, a drain that stops when W is known
// ================================================================================

// The plateau rule: no new minimum of the mean KE per sphere for settle_window,
// counted from the free-fall floor, ends settling although the threshold is out
// of reach; the settle record shows exactly that.
TEST(HopperSettle, PlateauEndsWhenTheKineticEnergyStopsFalling) {
  const fs::path dir = tiny_dir();
  const double window = 1.0;
  const auto r = kdem_cmd(dir,
                          "run scene.toml --set hopper.settle_ke=1e-12 --set hopper.settle_window=1 "
                          "--set hopper.settle_max_time=60 --set hopper.drain_max_time=0.2");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const json s = read_json(dir / "out" / "summary.json");
  EXPECT_EQ(s["settle_reason"].get<std::string>(), "plateau") << r.output;
  EXPECT_TRUE(s["settle_reached"].get<bool>());
  const double end = s["settle_time"].get<double>();
  EXPECT_LT(end, 60.0);
  const double fall = top_fall_time(dir / "out" / "initial.data");
  kdem::h5::File f((dir / "out" / "run.h5").string(), kdem::h5::File::Mode::Read);
  const auto t = f.read_double("/settle/t"), ke = f.read_double("/settle/ke_per_particle");
  ASSERT_FALSE(t.empty());
  EXPECT_NEAR(t.back(), end, 1e-9);
  // The minimum past the floor, recomputed: it lies at least one window before the end,
  // and no check before the last one was a window past its minimum so far.
  double best = INFINITY, best_t = -1;
  for (std::size_t i = 0; i < t.size(); ++i) {
    if (t[i] + 1e-9 < fall) continue;
    if (ke[i] < best) {
      best = ke[i];
      best_t = t[i];
    }
    if (i + 1 < t.size()) {
      EXPECT_LT(t[i] - best_t, window - 1e-9) << "should have ended at t = " << t[i];
    }
  }
  EXPECT_GE(end - best_t, window - 1e-9);
  EXPECT_LT(end - best_t, window + kSettleCheckEvery * kDt + 1e-9);
  EXPECT_NE(r.output.find("plateau"), std::string::npos) << r.output;
}

double max_mobile_speed(const fs::path& run_h5) {
  kdem::h5::File f(run_h5.string(), kdem::h5::File::Mode::Read);
  const auto type = f.read_int("/final_state/type");
  const auto v = f.read_double("/final_state/v");
  double vmax = 0;
  for (std::size_t i = 0; i < type.size(); ++i)
    if (type[i] == 1)
      vmax = std::max(
          vmax, std::sqrt(v[3 * i] * v[3 * i] + v[3 * i + 1] * v[3 * i + 1] + v[3 * i + 2] * v[3 * i + 2]));
  return vmax;
}

// settle_quench: every velocity and spin is zero when the drain starts, so one
// step later no sphere moves faster than gravity and the contact forces of one
// step allow; without it the creeping pile keeps its speeds.
TEST(HopperSettle, QuenchStopsEverySphereBeforeTheDrain) {
  const fs::path dir = tiny_dir();
  const std::string args =
      "run scene.toml --set hopper.settle_ke=1e-12 --set hopper.settle_window=1 "
      "--set hopper.settle_max_time=60 --set hopper.drain_max_time=1e-4 ";
  const auto q = kdem_cmd(dir, args + "--set hopper.settle_quench=true --set output.dir=\"Q\"");
  ASSERT_EQ(q.exit_code, 0) << q.output;
  const auto n = kdem_cmd(dir, args + "--set output.dir=\"N\"");
  ASSERT_EQ(n.exit_code, 0) << n.output;
  EXPECT_EQ(read_json(dir / "Q" / "summary.json")["steps"], read_json(dir / "N" / "summary.json")["steps"]);
  // One step of at most g plus a resting contact's load (a few m g): well below 1e-3.
  EXPECT_LT(max_mobile_speed(dir / "Q" / "run.h5"), 1e-3);
  EXPECT_GT(max_mobile_speed(dir / "N" / "run.h5"), 1e-2) << "the unquenched pile should still creep";
  EXPECT_TRUE(read_json(dir / "Q" / "summary.json")["settle_quench"].get<bool>());
}

// A pile settled without the base (settle_base = false) is written to
// OUT/settled.h5; a run started from it (hopper.pile) drains bit for bit as the
// run that made it, a settle_only run writes the same pile, and another opening
// drains it too. A scene that differs in a pile key is refused, naming the key.
TEST(HopperPile, DrainFromAPileEqualsTheRunThatSettledIt) {
  const fs::path dir = tiny_dir();
  const std::string settle =
      "run scene.toml --set hopper.settle_ke=1e-12 --set hopper.settle_window=1 "
      "--set hopper.settle_max_time=30 ";
  const auto full = kdem_cmd(dir, settle + "--set hopper.settle_base=false --set output.dir=\"A\"");
  ASSERT_EQ(full.exit_code, 0) << full.output;
  ASSERT_TRUE(fs::exists(dir / "A" / "settled.h5"));
  const auto only = kdem_cmd(dir, settle +
                                      "--set hopper.settle_base=false --set hopper.settle_only=true "
                                      "--set output.dir=\"P\"");
  ASSERT_EQ(only.exit_code, 0) << only.output;
  EXPECT_EQ(read_json(dir / "P" / "summary.json")["kind"].get<std::string>(), "hopper_pile");
  EXPECT_FALSE(fs::exists(dir / "P" / "run.h5"));
  const auto from = kdem_cmd(dir, settle + "--set hopper.pile=\"P/settled.h5\" --set output.dir=\"B\"", 2);
  ASSERT_EQ(from.exit_code, 0) << from.output;
  expect_same_run_h5(dir / "A" / "run.h5", dir / "B" / "run.h5", {"/:threads", "/settle:pile"}, "pile drain");
  const json sa = read_json(dir / "A" / "summary.json"), sb = read_json(dir / "B" / "summary.json");
  EXPECT_EQ(sa["flow_rate"], sb["flow_rate"]);
  EXPECT_EQ(sa["settle_time"], sb["settle_time"]);
  EXPECT_EQ(sb["pile"].get<std::string>(), "P/settled.h5");
  // The pile has no base: its spheres are the fill, ids 1..kept.
  kdem::h5::File pf((dir / "P" / "settled.h5").string(), kdem::h5::File::Mode::Read);
  const auto ids = pf.read_int("/state/id");
  EXPECT_EQ(static_cast<std::int64_t>(ids.size()), sa["particles_initial"].get<std::int64_t>());
  EXPECT_EQ(*std::max_element(ids.begin(), ids.end()), static_cast<std::int64_t>(ids.size()));
  // Another opening drains the same pile.
  const auto wide = kdem_cmd(dir, settle +
                                      "--set hopper.pile=\"P/settled.h5\" --set hopper.opening=7 "
                                      "--set output.dir=\"C\"");
  ASSERT_EQ(wide.exit_code, 0) << wide.output;
  EXPECT_EQ(read_json(dir / "C" / "summary.json")["particles_initial"], sa["particles_initial"]);
  EXPECT_GT(read_json(dir / "C" / "summary.json")["flow_rate"].get<double>(), sa["flow_rate"].get<double>())
      << "a wider opening drains faster";
  // Refusals.
  const auto other = kdem_cmd(dir, settle +
                                       "--set hopper.pile=\"P/settled.h5\" --set hopper.mu_wall=0.6 "
                                       "--set output.dir=\"D\"");
  EXPECT_EQ(other.exit_code, 2) << other.output;
  EXPECT_NE(other.output.find("hopper.mu_wall"), std::string::npos) << other.output;
  const auto missing = kdem_cmd(dir, settle + "--set hopper.pile=\"nope/settled.h5\" --set output.dir=\"E\"");
  EXPECT_EQ(missing.exit_code, 2) << missing.output;
  EXPECT_NE(missing.output.find("does not exist"), std::string::npos) << missing.output;
  const auto both = kdem_cmd(dir, settle + "--set hopper.settle_only=true --set output.dir=\"F\"");
  EXPECT_EQ(both.exit_code, 2) << both.output;
  EXPECT_NE(both.output.find("settle_base"), std::string::npos) << both.output;
}

// A drain from a pile, killed after a checkpoint in its steady window and
// resumed, ends bit-identical to the uninterrupted drain.
TEST(HopperPile, DrainFromAPileResumesBitIdentical) {
  const fs::path dir = tiny_dir();
  const std::string settle =
      "run scene.toml --set hopper.settle_ke=1e-12 --set hopper.settle_window=1 "
      "--set hopper.settle_max_time=30 ";
  ASSERT_EQ(kdem_cmd(dir, settle + "--set hopper.settle_base=false --set hopper.settle_only=true "
                                   "--set output.dir=P")
                .exit_code,
            0);
  const std::string drain = settle + "--set hopper.pile=P/settled.h5 ";
  const auto r = kdem_cmd(dir, drain + "--set output.dir=R");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const pid_t pid =
      spawn_kdem(dir,
                 {"run", "scene.toml", "--set", "hopper.settle_ke=1e-12", "--set", "hopper.settle_window=1",
                  "--set", "hopper.settle_max_time=30", "--set", "hopper.pile=P/settled.h5", "--set",
                  "output.dir=K", "--set", "output.checkpoint_every=500"},
                 1, dir / "K.log");
  ASSERT_GT(pid, 0);
  int status = 0;
  CheckpointInfo info;
  const bool ready = wait_until(
      pid, [&] { return read_checkpoint_info(dir / "K" / "checkpoint.h5", info) && info.flow_samples > 0; },
      240, status);
  if (!ready) FAIL() << "run K ended (status " << status << ") first:\n" << read_text(dir / "K.log");
  kill(pid, SIGKILL);
  wait_exit(pid, 60);
  const auto resumed = kdem_cmd(dir, "run --resume K");
  ASSERT_EQ(resumed.exit_code, 0) << resumed.output;
  expect_same_run_h5(dir / "R" / "run.h5", dir / "K" / "run.h5", {}, "resumed pile drain");
  EXPECT_EQ(read_json(dir / "R" / "summary.json")["flow_rate"],
            read_json(dir / "K" / "summary.json")["flow_rate"]);
}

// The stop rule: the drain ends once the batch-means relative error of W is
// below flow_rate_rel_err after at least flow_rate_min_time of steady window.
TEST(HopperFlowStop, EndsWhenTheFlowRateIsKnown) {
  const fs::path dir = tiny_dir();
  const auto r = kdem_cmd(dir,
                          "run scene.toml --set hopper.settle_ke=1e-3 --set hopper.settle_max_time=60 "
                          "--set hopper.drain_max_time=1e6 --set hopper.flow_rate_rel_err=0.2 "
                          "--set hopper.flow_rate_min_time=2 --set hopper.flow_rate_batches=4");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const json s = read_json(dir / "out" / "summary.json");
  ASSERT_EQ(s["end_reason"].get<std::string>(), "flow_rate_known") << r.output;
  EXPECT_LT(s["flow_rate_rel_err"].get<double>(), 0.2);
  EXPECT_GE(s["steady_window_time"].get<double>(), 2.0 - 1e-9);
  EXPECT_EQ(s["flow_rate_batches"].get<int>(), 4);
  // One sample earlier the rule did not yet hold: recompute it on N(t) less its last sample.
  kdem::h5::File f((dir / "out" / "run.h5").string(), kdem::h5::File::Mode::Read);
  auto t = f.read_double("/timeseries/t"), n = f.read_double("/timeseries/N");
  t.pop_back();
  n.pop_back();
  const kdem::FlowFit before = kdem::fit_flow_rate(t, n, s["particles_initial"].get<double>(), 0.85, 0.25, 4);
  EXPECT_FALSE(before.batches > 0 && before.t_end - before.t_begin >= 2.0 &&
               before.rate_err < 0.2 * before.rate)
      << "the drain should have stopped one sample earlier";
}

// output.final_data on a hopper run: the end state run.h5 holds, as a LAMMPS data
// file (base included), so that the key does what it does for particle runs.
TEST(HopperOutputs, FinalDataIsTheEndState) {
  const fs::path dir = tiny_dir();
  const auto r =
      kdem_cmd(dir, "run scene.toml --set output.final_data='\"end.data\"' --set hopper.drain_max_time=1");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const kdem::HostParticles end = kdem::read_lammps_data((dir / "out" / "end.data").string());
  kdem::h5::File f((dir / "out" / "run.h5").string(), kdem::h5::File::Mode::Read);
  const auto id = f.read_int("/final_state/id");
  const auto x = f.read_double("/final_state/x");
  ASSERT_EQ(end.size(), id.size());
  std::map<std::int64_t, std::size_t> row_of;  // the data file is in engine order, run.h5 by id
  for (std::size_t i = 0; i < end.size(); ++i) row_of[end.id[i]] = i;
  for (std::size_t i = 0; i < id.size(); ++i) {
    ASSERT_EQ(row_of.count(id[i]), 1u) << "id " << id[i];
    const std::size_t k = row_of[id[i]];
    for (int c = 0; c < 3; ++c) ASSERT_EQ(end.x[k][c], x[3 * i + c]) << "id " << id[i];
  }
}

// hopper.steady_after opens the steady window by time: the fit and every averaged
// measurement (here the packing samples) start at that time although N/N0 is still
// above steady_from, so the fraction rule alone would not have opened it.
TEST(HopperFlowStop, SteadyAfterOpensTheWindowByTime) {
  const fs::path dir = tiny_dir();
  const double after = 2.0, from = 0.1;
  const auto r = kdem_cmd(dir,
                          "run scene.toml --set hopper.steady_from=0.1 --set hopper.steady_to=0 "
                          "--set hopper.steady_after=2");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const json s = read_json(dir / "out" / "summary.json");
  kdem::h5::File f((dir / "out" / "run.h5").string(), kdem::h5::File::Mode::Read);
  const auto t = f.read_double("/timeseries/t"), n = f.read_double("/timeseries/N");
  const double n0 = s["particles_initial"].get<double>();
  ASSERT_FALSE(t.empty());
  EXPECT_GT(n.back() / n0, from) << "the fraction rule must not open the window in this test";
  EXPECT_NEAR(s["flow_fit_window"][0].get<double>(), after, 1e-9);
  EXPECT_NEAR(s["flow_fit_window"][1].get<double>(), t.back(), 1e-9);
  const auto pack_t = f.read_double("/packing/t");
  ASSERT_FALSE(pack_t.empty());
  EXPECT_GE(pack_t.front(), after - 1e-9);
  EXPECT_LT(pack_t.front(), after + 0.1 + 1e-9) << "packing_every is 1000 steps (0.1 tau)";
  const kdem::FlowFit refit = kdem::fit_flow_rate(t, n, n0, from, 0.0, 10, after);
  EXPECT_EQ(refit.rate, s["flow_rate"].get<double>());
}

// The batch-means error on a synthetic outflow with correlated rate fluctuations
// (AR(1), correlation time 20 samples): over 400 realisations the scatter of the
// OLS rate matches the mean batch-means error, and the OLS error is far too small.
TEST(HopperFlowFit, BatchMeansErrorMatchesTheScatterOfCorrelatedFlows) {
  std::mt19937_64 rng(11);
  std::normal_distribution<double> gauss(0.0, 1.0);
  const double w = 10.0, dt = 0.1, phi = 0.95, sigma = 4.0;
  std::vector<double> rates, errs, ols;
  for (int k = 0; k < 400; ++k) {
    std::vector<double> t, n;
    double x = sigma * gauss(rng), count = 5000;
    for (int i = 0; i <= 3000; ++i) {
      t.push_back(i * dt);
      n.push_back(count);
      x = phi * x + std::sqrt(1 - phi * phi) * sigma * gauss(rng);
      count -= (w + x) * dt;
    }
    const kdem::FlowFit fit = kdem::fit_flow_rate(t, n, 5000, 1.0, 0.0, 10);
    rates.push_back(fit.rate);
    errs.push_back(fit.rate_err);
    ols.push_back(fit.rate_err_ols);
  }
  auto mean = [](const std::vector<double>& v) {
    double m = 0;
    for (double a : v) m += a / v.size();
    return m;
  };
  const double m = mean(rates);
  double var = 0;
  for (double r : rates) var += (r - m) * (r - m) / (rates.size() - 1);
  const double scatter = std::sqrt(var);
  EXPECT_NEAR(m, w, 4 * scatter / std::sqrt(400.0));
  EXPECT_NEAR(mean(errs) / scatter, 1.0, 0.2) << "batch means " << mean(errs) << ", scatter " << scatter;
  EXPECT_LT(mean(ols) / scatter, 0.3) << "the OLS error should underestimate correlated flows";
}

// The batch-means error of W against the scatter of W over independent seeds of a
// small hopper (12 seeds, each its own fill and settle, run as one batch). Measured
// (docs/hopper.md): scatter 0.18 spheres/tau at W = 7.5, rms batch-means error 0.33
// (conservative by 1.8x: the outflow's rate fluctuations are anti-correlated from
// batch to batch, for any batch count from 2 to 32), rms OLS error 0.010 (18x too
// small). Asserted: the batch-means error is neither too small (the scatter is at
// most 1.5 times it) nor far too large (at least 0.35 times it), and the OLS
// error falls short by more than 5x. With 12 seeds the scatter itself is known
// to about 20%.
TEST(HopperFlowFit, BatchMeansErrorMatchesTheScatterOverSeeds) {
  const fs::path dir = tiny_dir();
  std::vector<kdem::Scene> scenes;
  for (int seed = 1; seed <= 12; ++seed) {
    const std::vector<std::string> o = {
        "hopper.width=20.0",
        "hopper.height=30.0",
        "hopper.fill=1500",
        "hopper.opening=6.0",
        "hopper.settle_max_time=8.0",
        "hopper.clog_time=5.0",
        "hopper.drain_max_time=200.0",
        "hopper.drain_stop_fraction=0.3",
        "hopper.steady_to=0.35",
        "hopper.flow_rate_batches=8",
        "hopper.field_every=0",
        "hopper.packing_every=0",
        "hopper.stress_every=0",
        "hopper.sample_every=200",
        "run.seed=" + std::to_string(seed),
        "output.dir=\"" + (dir / ("s" + std::to_string(seed))).string() + "\""};
    scenes.push_back(kdem::load_scene_text(kTinyScene, "<seeds>", o));
  }
  ASSERT_EQ(kdem::run_hopper_batch(scenes), 0);
  std::vector<double> w, err, ols;
  for (int seed = 1; seed <= 12; ++seed) {
    const json s = read_json(dir / ("s" + std::to_string(seed)) / "summary.json");
    ASSERT_TRUE(s["flow_rate_err"].is_number()) << seed;
    w.push_back(s["flow_rate"].get<double>());
    err.push_back(s["flow_rate_err"].get<double>());
    ols.push_back(s["flow_rate_err_ols"].get<double>());
  }
  double m = 0, var = 0, e2 = 0, o2 = 0;
  for (double v : w) m += v / w.size();
  for (std::size_t k = 0; k < w.size(); ++k) {
    var += (w[k] - m) * (w[k] - m) / (w.size() - 1);
    e2 += err[k] * err[k] / w.size();
    o2 += ols[k] * ols[k] / w.size();
  }
  const double scatter = std::sqrt(var);
  std::printf(
      "[seeds] W = %.4g, scatter %.4g, rms batch-means error %.4g (ratio %.3g), rms OLS error %.4g "
      "(ratio %.3g)\n",
      m, scatter, std::sqrt(e2), scatter / std::sqrt(e2), std::sqrt(o2), scatter / std::sqrt(o2));
  EXPECT_GT(scatter / std::sqrt(e2), 0.35) << "the batch-means error is far too large";
  EXPECT_LT(scatter / std::sqrt(e2), 1.5) << "the batch-means error is too small";
  EXPECT_GT(scatter / std::sqrt(o2), 5.0) << "the OLS error should fall far short of the seed scatter";
}

}  // namespace
