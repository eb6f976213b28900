// Determinism: the same scene gives byte-identical outputs on 1 and 2 OpenMP
// threads (and on repeated 2-thread runs). kdem sums every particle's contact
// forces in an order fixed by the particle state, never by thread scheduling, so
// nothing may depend on the thread count: not the trajectory, not which particles
// leave through the outlet, not the end-state data file.
//
// The scene has every feature that involves parallel reductions, scans or
// compaction: ~1000 polydisperse frictional spheres, frictional walls, a frozen
// base (type 2) with two openings, and an outlet that deletes the spheres falling
// through them.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cstdio>
#include <random>
#include <regex>
#include <sstream>
#include <string>
#include <vector>

#include "test_util.hpp"

namespace {

using namespace kdem_test;

std::string num(double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}

struct Atom {
  int id, type;
  double diameter;
  std::array<double, 3> x, v, w;
};

// Frozen plate at y = 0 (unit grid, 20 x 6) with openings at x in (4, 6) and
// (13, 16); ~900 mobile spheres above it and inside the openings, falling.
std::vector<Atom> make_scene_atoms(int n_mobile) {
  std::vector<Atom> atoms;
  for (int k = 0; k < 6; ++k)
    for (int i = 0; i < 20; ++i) {
      const double x = 0.5 + i;
      if ((x > 4 && x < 6) || (x > 13 && x < 16)) continue;
      atoms.push_back({static_cast<int>(atoms.size()) + 1, 2, 1.0, {x, 0.0, 0.5 + k}, {0, 0, 0}, {0, 0, 0}});
    }
  std::mt19937 rng(1234567u);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const std::size_t target = atoms.size() + static_cast<std::size_t>(n_mobile);
  for (long attempt = 0; atoms.size() < target && attempt < 2000000L; ++attempt) {
    const double d = 0.7 + 0.2 * u(rng), r = 0.5 * d;
    const std::array<double, 3> x = {r + (20.0 - d) * u(rng), -0.5 + r + (8.0 - d) * u(rng),
                                     r + (6.0 - d) * u(rng)};
    bool ok = true;
    for (const Atom& b : atoms) {
      double d2 = 0;
      for (int c = 0; c < 3; ++c) d2 += (x[c] - b.x[c]) * (x[c] - b.x[c]);
      const double sep = r + 0.5 * b.diameter + 0.01;
      if (d2 < sep * sep) {
        ok = false;
        break;
      }
    }
    if (!ok) continue;
    const std::array<double, 3> v = {0.5 * (u(rng) - 0.5), -2.0, 0.5 * (u(rng) - 0.5)};
    const std::array<double, 3> w = {2.0 * (u(rng) - 0.5), 2.0 * (u(rng) - 0.5), 2.0 * (u(rng) - 0.5)};
    atoms.push_back({static_cast<int>(atoms.size()) + 1, 1, d, x, v, w});
  }
  return atoms;
}

std::string data_file(const std::vector<Atom>& atoms) {
  std::ostringstream os;
  os << "kdem determinism scene\n\n"
     << atoms.size() << " atoms\n2 atom types\n\n"
     << "-1 21 xlo xhi\n-3 10 ylo yhi\n-1 7 zlo zhi\n\nAtoms # sphere\n\n";
  for (const Atom& a : atoms)
    os << a.id << " " << a.type << " " << num(a.diameter) << " 1 " << num(a.x[0]) << " " << num(a.x[1]) << " "
       << num(a.x[2]) << "\n";
  os << "\nVelocities\n\n";
  for (const Atom& a : atoms)
    os << a.id << " " << num(a.v[0]) << " " << num(a.v[1]) << " " << num(a.v[2]) << " " << num(a.w[0]) << " "
       << num(a.w[1]) << " " << num(a.w[2]) << "\n";
  return os.str();
}

constexpr const char* kScene = R"([run]
dt = 2e-4
steps = 3000
seed = 1

[particles]
data = "scene.data"
frozen_types = [2]

[contact]
kn = 2.0e5
gamma_n = 50.0
gamma_t = 20.0
mu = 0.6

[gravity]
g = [0.0, -9.81, 0.0]

[[walls]]
plane = "x"
lo = 0.0
hi = 20.0
mu = 0.3

[[walls]]
plane = "z"
lo = 0.0
hi = 6.0
mu = 0.4

[outlet]
below_y = -1.0

[output]
dir = "out"
dump = "traj.dump"
dump_every = 500
final_data = "final.data"
)";

// `kdem run` on `threads` OpenMP threads. Idle threads sleep instead of spinning
// (OMP_WAIT_POLICY=passive), which changes nothing in the arithmetic but keeps the
// 2-thread runs fast on a machine whose cores are busy with other work.
CommandResult run_kdem_threads(const fs::path& dir, const std::string& args, int threads) {
  return run_command(
      "OMP_NUM_THREADS=" + std::to_string(threads) + " OMP_WAIT_POLICY=passive '" KDEM_BINARY "' " + args,
      dir);
}

std::string summary_field(const std::string& summary, const std::string& key) {
  std::smatch m;
  if (std::regex_search(summary, m, std::regex("\"" + key + "\":\\s*([^,\\n]+)"))) return m[1];
  return "";
}

// Runs the scene on 1, 2 and again 2 threads with `extra` options and checks that
// every output is the same to the byte; returns the 1-thread final.data.
std::string check_same_bytes_on_one_and_two_threads(const std::string& extra) {
  const fs::path dir = scratch_dir();
  const std::vector<Atom> atoms = make_scene_atoms(900);
  EXPECT_EQ(atoms.size(), 990u) << "could not place the spheres without overlap";
  if (atoms.size() != 990u) return "";
  write_text(dir / "scene.data", data_file(atoms));
  write_text(dir / "scene.toml", kScene);

  struct Run {
    std::string name;
    int threads;
  };
  const std::vector<Run> runs = {{"t1", 1}, {"t2", 2}, {"t2_again", 2}};
  std::vector<std::string> dumps, finals, summaries;
  for (const Run& run : runs) {
    const CommandResult r =
        run_kdem_threads(dir, "run scene.toml --set output.dir=" + run.name + " " + extra, run.threads);
    EXPECT_EQ(r.exit_code, 0) << run.name << ":\n" << r.output;
    if (r.exit_code != 0) return "";
    dumps.push_back(read_text(dir / run.name / "traj.dump"));
    finals.push_back(read_text(dir / run.name / "final.data"));
    summaries.push_back(read_text(dir / run.name / "summary.json"));
    // The run really used the thread count asked for.
    EXPECT_EQ(summary_field(summaries.back(), "threads"), std::to_string(run.threads)) << summaries.back();
  }

  // The scene exercised what it is meant to: spheres left through the outlet, and
  // the run went to the end with every frame written.
  const std::vector<Frame> frames = read_dump(dir / "t1" / "traj.dump");
  EXPECT_EQ(frames.size(), 7u);
  if (frames.size() != 7u) return "";
  const std::size_t n0 = frames.front().atoms.size(), n1 = frames.back().atoms.size();
  EXPECT_EQ(n0, atoms.size());
  EXPECT_LT(n1 + 20, n0) << "too few spheres left through the outlet";
  EXPECT_EQ(summary_field(summaries[0], "particles_removed"), std::to_string(n0 - n1));
  EXPECT_EQ(summary_field(summaries[0], "status"), "\"ok\"");

  for (std::size_t k = 1; k < runs.size(); ++k) {
    EXPECT_FALSE(dumps[k].empty());
    // Byte for byte; on a mismatch, name the first differing frame.
    if (dumps[k] != dumps[0]) {
      const std::vector<Frame> other = read_dump(dir / runs[k].name / "traj.dump");
      for (std::size_t f = 0; f < std::min(frames.size(), other.size()); ++f) {
        const double d = max_relative_difference(frames[f], other[f], 1.0);
        if (d != 0.0) {
          ADD_FAILURE() << runs[k].name << " differs from t1 first at step " << frames[f].step
                        << " (relative difference " << d << ", -1: different atoms)";
          break;
        }
      }
    }
    EXPECT_TRUE(dumps[k] == dumps[0]) << "dump of " << runs[k].name << " is not byte-identical to t1";
    EXPECT_TRUE(finals[k] == finals[0]) << "final.data of " << runs[k].name << " is not byte-identical to t1";
    EXPECT_EQ(summary_field(summaries[k], "particles_removed"),
              summary_field(summaries[0], "particles_removed"));
    EXPECT_EQ(summary_field(summaries[k], "list_builds"), summary_field(summaries[0], "list_builds"));
  }
  return finals[0];
}

TEST(Determinism, SameBytesOnOneAndTwoThreads) {
  const std::string final_double = check_same_bytes_on_one_and_two_threads("");
  EXPECT_FALSE(final_double.empty());
}

// run.precision = "mixed" (float contacts) is deterministic in the same way; and it
// is really another arithmetic: its end state is not the double run's.
TEST(Determinism, MixedPrecisionSameBytesOnOneAndTwoThreads) {
  const std::string final_mixed = check_same_bytes_on_one_and_two_threads("--set run.precision='\"mixed\"'");
  const std::string final_double = check_same_bytes_on_one_and_two_threads("");
  ASSERT_FALSE(final_mixed.empty());
  EXPECT_NE(final_mixed, final_double);
}

}  // namespace
