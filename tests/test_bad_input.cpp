// Bad input is an error that names the key or file, with a non-zero exit; a run
// that goes wrong stops with a reason and keeps what it wrote.
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <string>

#include "kdem/io.hpp"
#include "kdem/scene.hpp"
#include "test_util.hpp"

namespace {

using kdem_test::fs::path;

const char* kScene = R"(
[run]
dt = 1e-4
steps = 10
[particles]
data = "scene.data"
[contact]
kn = 2.0e5
gamma_n = 50.0
mu = 0.5
[gravity]
g = [0.0, -1.0, 0.0]
[[walls]]
plane = "y"
lo = 0.0
[output]
dir = "out"
dump = "traj.dump"
dump_every = 5
)";

void write_two_spheres(const path& file) {
  kdem::HostParticles p;
  p.push(1, 1, 1.0, 1.9098593171027443, {0.0, 0.6, 0.0});
  p.push(2, 1, 1.0, 1.9098593171027443, {1.5, 0.6, 0.0});
  p.box_lo = {-5, -5, -5};
  p.box_hi = {5, 5, 5};
  kdem::write_lammps_data(file.string(), p);
}

struct Case {
  const char* name;
  std::string set;       // --set arguments (may be empty)
  std::string expected;  // text the error message must contain
};

class BadInput : public ::testing::Test {
 protected:
  path dir;
  void SetUp() override {
    dir = kdem_test::scratch_dir();
    kdem_test::write_text(dir / "scene.toml", kScene);
    write_two_spheres(dir / "scene.data");
  }
  void expect_input_error(const std::string& args, const std::string& expected) {
    const auto r = kdem_test::run_kdem(dir, "run scene.toml " + args);
    EXPECT_EQ(r.exit_code, 2) << args << "\n" << r.output;
    EXPECT_NE(r.output.find(expected), std::string::npos) << "expected '" << expected << "' in:\n"
                                                          << r.output;
  }
};

TEST_F(BadInput, ValidSceneRuns) {
  const auto r = kdem_test::run_kdem(dir, "run scene.toml");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_TRUE(kdem_test::fs::exists(dir / "out" / "summary.json"));
}

TEST_F(BadInput, OverrideErrorsNameTheKey) {
  const Case cases[] = {
      {"unknown key", "--set contact.kk=3", "contact.kk"},
      {"unknown section", "--set foo.bar=1", "[foo]"},
      {"dt zero", "--set run.dt=0", "run.dt"},
      {"dt negative", "--set run.dt=-1e-4", "run.dt"},
      {"dt not a number", "--set run.dt=fast", "run.dt"},
      {"negative steps", "--set run.steps=-3", "run.steps"},
      {"steps not integer", "--set run.steps=2.5", "run.steps"},
      {"precision unknown", "--set run.precision=\"\\\"single\\\"\"", "run.precision"},
      {"no key", "--set steps=3", "section.key"},
      {"no value", "--set run.steps", "KEY=VALUE"},
      {"negative mu", "--set contact.mu=-0.1", "contact.mu"},
      {"zero kn", "--set contact.kn=0", "contact.kn"},
      {"unknown law", "--set 'contact.law=\"hertz\"'",
       "contact.law must be \"hertz/history\", \"hooke/history\" or \"hooke\""},
      {"unknown wall law", "--set 'walls.0.law=\"hooke/hertz\"'", "walls[0].law"},
      {"bad gravity", "--set gravity.g=[0,1]", "gravity.g"},
      {"bad plane", "--set walls.0.plane=w", "walls[0].plane"},
      {"wall index out of range", "--set walls.3.mu=0.1", "walls"},
      {"wall bounds reversed", "--set walls.0.hi=-1", "walls[0].lo"},
      {"dump path", "--set output.dump=a/b.dump", "output.dump"},
      {"missing data", "--set particles.data=nothere.data", "nothere.data"},
      {"bad skin", "--set neighbor.skin=0", "neighbor.skin"},
      {"bad overlap limit", "--set safety.max_overlap_fraction=2", "safety.max_overlap_fraction"},
      {"frozen type not an int", "--set particles.frozen_types=[1e10]", "at most 10^6"},
      {"frozen type not whole", "--set particles.frozen_types=[1.5]", "positive integer types"},
      // Keys a particle run would ignore are errors (hopper scenes only).
      {"checkpoint in a particle run", "--set output.checkpoint_every=100", "output.checkpoint_every"},
      {"snapshots in a particle run", "--set output.snapshots_h5=true", "output.snapshots_h5"},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.name);
    expect_input_error(c.set, c.expected);
  }
}

TEST_F(BadInput, WallWithoutBound) {
  std::string text = kScene;
  text.replace(text.find("lo = 0.0"), 8, "mu = 0.1");
  kdem_test::write_text(dir / "scene.toml", text);
  expect_input_error("", "walls[0].lo");
}

// A device or a folder where a file should be: an error, never a read that goes
// on forever.
TEST_F(BadInput, ADeviceOrAFolderIsNotAnInputFile) {
  const auto scene = kdem_test::run_kdem(dir, "run /dev/zero");
  EXPECT_EQ(scene.exit_code, 2) << scene.output;
  EXPECT_NE(scene.output.find("scene file '/dev/zero' is not a regular file"), std::string::npos)
      << scene.output;
  expect_input_error("--set 'particles.data=\"/dev/zero\"'", "data file '/dev/zero' is not a regular file");
  const auto study = kdem_test::run_kdem(dir, "study /dev/zero");
  EXPECT_EQ(study.exit_code, 2) << study.output;
  EXPECT_NE(study.output.find("study file '/dev/zero' is not a regular file"), std::string::npos)
      << study.output;
}

TEST_F(BadInput, MissingSceneFile) {
  const auto r = kdem_test::run_kdem(dir, "run nothere.toml");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.output.find("nothere.toml"), std::string::npos) << r.output;
}

TEST_F(BadInput, TomlSyntaxErrorHasLine) {
  kdem_test::write_text(dir / "scene.toml", "[run]\ndt = = 3\n");
  expect_input_error("", "scene.toml:2");
}

TEST_F(BadInput, DataFileErrorsHaveLine) {
  const char* header =
      "t\n\n2 atoms\n1 atom types\n\n0 1 xlo xhi\n0 1 ylo yhi\n0 1 zlo zhi\n\nAtoms # sphere\n\n";
  const Case cases[] = {
      {"short row", "1 1 1.0 1.0 0.5 0.5\n2 1 1.0 1.0 0.5 0.5 0.5\n", "scene.data:12"},
      {"count mismatch", "1 1 1.0 1.0 0.5 0.5 0.5\n", "header says 2"},
      {"zero diameter", "1 1 0.0 1.0 0.5 0.5 0.5\n2 1 1.0 1.0 0.5 0.5 0.5\n", "diameter"},
      {"duplicate id", "1 1 1.0 1.0 0.5 0.5 0.5\n1 1 1.0 1.0 0.5 0.5 0.5\n", "duplicate atom id 1"},
      {"unknown velocity id",
       "1 1 1.0 1.0 0.5 0.5 0.5\n2 1 1.0 1.0 0.9 0.5 0.5\n\nVelocities\n\n7 0 0 0 0 0 0\n",
       "unknown atom id 7"},
      {"nan radius", "1 1 nan 1.0 0.5 0.5 0.5\n2 1 1.0 1.0 0.5 0.5 0.5\n", "scene.data:12: diameter"},
      {"negative density", "1 1 1.0 -1.0 0.5 0.5 0.5\n2 1 1.0 1.0 0.5 0.5 0.5\n", "density must be > 0"},
      {"infinite position", "1 1 1.0 1.0 inf 0.5 0.5\n2 1 1.0 1.0 0.5 0.5 0.5\n", "not finite"},
      // As in LAMMPS: a centre outside the header's box (here at 1e308) is refused.
      {"outside the box", "1 1 1.0 1.0 0.5 0.5 0.5\n2 1 1.0 1.0 1e308 0.5 0.5\n",
       "scene.data:13: atom id 2 has x = 1e+308, outside the box's xlo xhi = 0 1"},
      {"below the box", "1 1 1.0 1.0 0.5 -0.25 0.5\n2 1 1.0 1.0 0.5 0.5 0.5\n", "y = -0.25, outside"},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.name);
    kdem_test::write_text(dir / "scene.data", std::string(header) + c.set);
    expect_input_error("", c.expected);
  }
}

// A scene that needs more memory than the machine has is refused before anything
// is allocated, with the estimate in the message: a data file's atom count, a
// hopper's fill.
TEST_F(BadInput, ASceneTooLargeForTheMemoryIsRefusedUpFront) {
  kdem_test::write_text(dir / "scene.data",
                        "t\n\n100000000000 atoms\n1 atom types\n\n0 1 xlo xhi\n0 1 ylo yhi\n0 1 zlo zhi\n\n"
                        "Atoms # sphere\n\n1 1 1.0 1.0 0.5 0.5 0.5\n");
  expect_input_error("", "scene.data:3: '100000000000 atoms': 1e+11 spheres need about");
  expect_input_error("", "GiB of this machine's free memory; use fewer spheres");
  kdem_test::write_text(dir / "hopper.toml", "[hopper]\nfill = 2000000000\n[output]\ndir = \"big\"\n");
  const auto r = kdem_test::run_kdem(dir, "run hopper.toml");
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_NE(r.output.find("hopper.toml: hopper.fill = 2000000000: 2e+09 spheres need about"),
            std::string::npos)
      << r.output;
}

// Spheres so far from the rest that the neighbour grid would put thousands in one
// cell (every list build testing millions of pairs, a hang): refused at the start.
TEST_F(BadInput, ASphereFarFromTheRestIsRefusedNotAHang) {
  kdem::HostParticles p;
  std::int64_t id = 1;
  for (int i = 0; i < 17; ++i)
    for (int j = 0; j < 17; ++j)
      for (int k = 0; k < 17; ++k) p.push(id++, 1, 1.0, 1.9, {1.01 * i, 1.0 + 1.01 * j, 1.01 * k});
  p.push(id, 1, 1.0, 1.9, {1e12, 5.0, 5.0});
  p.box_lo = {-1, -1, -1};
  p.box_hi = {2e12, 20, 20};
  kdem::write_lammps_data((dir / "scene.data").string(), p);
  expect_input_error("", "the initial spheres span x 0 .. 1e+12");
  expect_input_error("", "Likely cause: spheres placed far from the rest");
  // The same lattice without the far sphere runs.
  p.id.pop_back(), p.type.pop_back(), p.radius.pop_back(), p.mass.pop_back();
  p.x.pop_back(), p.v.pop_back(), p.omega.pop_back();
  p.box_hi = {20, 20, 20};
  kdem::write_lammps_data((dir / "scene.data").string(), p);
  const auto r = kdem_test::run_kdem(dir, "run scene.toml --set run.steps=2");
  EXPECT_EQ(r.exit_code, 0) << r.output;
}

// Spheres that start overlapping each other or a wall beyond the overlap limit:
// the input's fault, not dt's. Exit 2, the data file and the particles named,
// and nothing written.
TEST_F(BadInput, InitialOverlapIsTheInputsFault) {
  struct Start {
    const char* name;
    std::array<double, 3> a, b;
    std::string culprit;
  };
  const Start starts[] = {
      {"two spheres", {0.0, 2.0, 0.0}, {0.3, 2.0, 0.0}, "particles id 1 and 2"},
      {"a sphere in the wall", {0.0, 0.1, 0.0}, {3.0, 2.0, 0.0}, "particle id 1 against wall 0"},
  };
  for (const Start& st : starts) {
    SCOPED_TRACE(st.name);
    kdem::HostParticles p;
    p.push(1, 1, 1.0, 1.9098593171027443, st.a);
    p.push(2, 1, 1.0, 1.9098593171027443, st.b);
    p.box_lo = {-5, -5, -5};
    p.box_hi = {5, 5, 5};
    kdem::write_lammps_data((dir / "scene.data").string(), p);
    kdem_test::fs::remove_all(dir / "out");
    const auto r = kdem_test::run_kdem(dir, "run scene.toml");
    EXPECT_EQ(r.exit_code, 2) << r.output;
    for (const std::string& want : {std::string("scene.data: the initial state"), st.culprit,
                                    std::string("The cause is the input, not dt")})
      EXPECT_NE(r.output.find(want), std::string::npos) << want << "\n" << r.output;
    EXPECT_EQ(r.output.find("Likely cause: dt"), std::string::npos) << r.output;
    EXPECT_FALSE(kdem_test::fs::exists(dir / "out")) << "an input error writes nothing";
  }
}

// The last progress line of a run shorter than thermo_every shows the kinetic
// energy (it was printed as 0).
TEST_F(BadInput, LastProgressLineShowsTheKineticEnergy) {
  const auto r = kdem_test::run_kdem(dir, "run scene.toml --set run.thermo_every=1000");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const auto at = r.output.find("[run] step 10/10");
  ASSERT_NE(at, std::string::npos) << r.output;
  const auto ke = r.output.find("KE=", at);
  ASSERT_NE(ke, std::string::npos) << r.output;
  // Two spheres falling from rest for 10 steps of 1e-4 under g = 1: KE = m (g t)^2 = 1e-6.
  EXPECT_NEAR(std::stod(r.output.substr(ke + 3)), 1e-6, 1e-8) << r.output.substr(at, 120);
}

// Two unit spheres 3 apart on the x axis, approaching head-on at 25 each.
void write_head_on_pair(const path& dir) {
  kdem::HostParticles p;
  p.push(1, 1, 1.0, 1.9098593171027443, {0.0, 2.0, 0.0});
  p.push(2, 1, 1.0, 1.9098593171027443, {3.0, 2.0, 0.0});
  p.v[0] = {25.0, 0, 0};
  p.v[1] = {-25.0, 0, 0};
  p.box_lo = {-5, -5, -5};
  p.box_hi = {5, 5, 5};
  kdem::write_lammps_data((dir / "scene.data").string(), p);
}

TEST_F(BadInput, UnstableRunStopsWithReasonAndKeepsFrames) {
  // Two spheres approaching at speed 50 with dt far too large for kn: the overlap
  // guard must stop the run, naming the step, the particles and dt.
  write_head_on_pair(dir);
  const auto r = kdem_test::run_kdem(dir,
                                     "run scene.toml --set run.dt=1e-2 --set run.force_dt=true --set "
                                     "run.steps=2000 --set output.dump_every=1 "
                                     "--set gravity.g=[0,0,0]");
  EXPECT_EQ(r.exit_code, 3) << r.output;
  EXPECT_NE(r.output.find("step "), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("id 1 and 2"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("dt"), std::string::npos) << r.output;
  const auto frames = kdem_test::read_dump(dir / "out" / "traj.dump");
  ASSERT_GE(frames.size(), 2u);
  for (const auto& f : frames) EXPECT_EQ(f.atoms.size(), 2u);  // every frame complete
  const std::string summary = kdem_test::read_text(dir / "out" / "summary.json");
  EXPECT_NE(summary.find("\"status\": \"failed\""), std::string::npos) << summary;
  // The same scene at a resolving dt runs through.
  const auto ok = kdem_test::run_kdem(
      dir,
      "run scene.toml --set run.dt=1e-5 --set run.steps=20000 --set output.dump_every=1000 "
      "--set gravity.g=[0,0,0] --set output.dir=out_ok");
  EXPECT_EQ(ok.exit_code, 0) << ok.output;
}

// The parser on its own: every accepted key lands where it should.
TEST(SceneParser, ReadsEveryKeyAndDefaults) {
  const path dir = kdem_test::scratch_dir();
  write_two_spheres(dir / "scene.data");
  kdem_test::write_text(dir / "scene.toml", std::string(kScene) + "\n[outlet]\nbelow_y = -5.0\n");
  const kdem::Scene s =
      kdem::load_scene((dir / "scene.toml").string(), {"contact.kn=1e6", "walls.0.mu=0.25", "run.steps=77"});
  EXPECT_EQ(s.run.steps, 77);
  EXPECT_DOUBLE_EQ(s.contact.kn, 1e6);
  EXPECT_DOUBLE_EQ(s.contact.kt, 2.0 / 7.0 * 1e6);  // kt follows kn when not given
  ASSERT_EQ(s.walls.size(), 1u);
  EXPECT_EQ(s.walls[0].axis, 1);
  EXPECT_TRUE(s.walls[0].has_lo);
  EXPECT_FALSE(s.walls[0].has_hi);
  EXPECT_DOUBLE_EQ(s.walls[0].contact.mu, 0.25);
  EXPECT_DOUBLE_EQ(s.walls[0].contact.kn, 1e6);  // wall inherits [contact]
  EXPECT_DOUBLE_EQ(s.walls[0].contact.gamma_n, 50.0);
  EXPECT_TRUE(s.outlet.enabled);
  EXPECT_DOUBLE_EQ(s.outlet.below_y, -5.0);
  EXPECT_DOUBLE_EQ(s.gravity[1], -1.0);
  EXPECT_EQ(s.particles.data, (dir / "scene.data").lexically_normal().string());
}

TEST(DataFile, RoundTripKeepsEveryValue) {
  const path dir = kdem_test::scratch_dir();
  kdem::HostParticles p;
  p.push(5, 2, 0.7, 3.1, {0.1, -0.2, 1.0 / 3.0});
  p.push(9, 1, 1.3, 1.0, {2.0, 2.5, 0.25});
  p.v[1] = {1e-17, -3.5, 2.0 / 7.0};
  p.omega[0] = {0.5, -0.25, 1e10};
  p.box_lo = {-1, -2, -3};
  p.box_hi = {4, 5, 6};
  kdem::write_lammps_data((dir / "p.data").string(), p);
  const kdem::HostParticles q = kdem::read_lammps_data((dir / "p.data").string());
  ASSERT_EQ(q.size(), 2u);
  for (std::size_t i = 0; i < 2; ++i) {
    EXPECT_EQ(q.id[i], p.id[i]);
    EXPECT_EQ(q.type[i], p.type[i]);
    EXPECT_DOUBLE_EQ(q.radius[i], p.radius[i]);
    EXPECT_NEAR(q.mass[i], p.mass[i], 1e-15 * p.mass[i]);
    for (int c = 0; c < 3; ++c) {
      EXPECT_EQ(q.x[i][c], p.x[i][c]);
      EXPECT_EQ(q.v[i][c], p.v[i][c]);
      EXPECT_EQ(q.omega[i][c], p.omega[i][c]);
    }
  }
  EXPECT_EQ(q.box_lo, p.box_lo);
  EXPECT_EQ(q.box_hi, p.box_hi);
  // A sphere that left the box (a run's end state): the written box grows to
  // its centre, on that side only, and the file reads back.
  p.x[1] = {7.5, -2.5, 0.25};
  kdem::write_lammps_data((dir / "left.data").string(), p);
  const kdem::HostParticles r = kdem::read_lammps_data((dir / "left.data").string());
  EXPECT_EQ(r.box_lo, (std::array<double, 3>{-1, -2.5, -3}));
  EXPECT_EQ(r.box_hi, (std::array<double, 3>{7.5, 5, 6}));
  EXPECT_EQ(r.x[1], p.x[1]);
}

}  // namespace

namespace {

// Two spheres approaching at 50 (relative): Hertz peak overlap and contact time
// computed here from the textbook formula, independently of kdem.
struct HertzReference {
  double tc, dmax, stable;
};
HertzReference hertz_reference(double kn, double gamma_n, double v) {
  const double meff = 0.5, reff = 0.25, k = kn * std::sqrt(reff);
  const double dmax = std::pow(5.0 * meff * v * v / (4.0 * k), 0.4);
  // t_c = 2 sqrt(pi) Gamma(7/5) / Gamma(9/10) * dmax / v
  const double tc = 2.0 * std::sqrt(M_PI) * std::tgamma(1.4) / std::tgamma(0.9) * dmax / v;
  const double omega = std::sqrt(1.5 * k * std::sqrt(dmax) / meff);
  return {tc, dmax, std::min(2.0 / omega, 2.0 / (gamma_n * std::sqrt(dmax * reff)))};
}

class Timestep : public ::testing::Test {
 protected:
  path dir;
  void SetUp() override {
    dir = kdem_test::scratch_dir();
    kdem_test::write_text(dir / "scene.toml", kScene);
    write_head_on_pair(dir);
  }
  double summary_number(const std::string& key) {
    const std::string s = kdem_test::read_text(dir / "out" / "summary.json");
    const auto at = s.find("\"" + key + "\": ");
    EXPECT_NE(at, std::string::npos) << key;
    return at == std::string::npos ? NAN : std::stod(s.substr(at + key.size() + 4));
  }
};

TEST_F(Timestep, TooLargeDtIsRefusedWithTheLimit) {
  const HertzReference ref = hertz_reference(2e5, 50.0, 50.0);
  ASSERT_LT(ref.stable, 1e-2);
  const auto r = kdem_test::run_kdem(dir, "run scene.toml --set run.dt=1e-2 --set gravity.g=[0,0,0]");
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_NE(r.output.find("run.dt"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("stable limit"), std::string::npos) << r.output;
  EXPECT_FALSE(kdem_test::fs::exists(dir / "out" / "summary.json"));  // refused before running
}

TEST_F(Timestep, AutoDtIsAFiftiethOfTheHertzContactTime) {
  const HertzReference ref = hertz_reference(2e5, 50.0, 50.0);
  std::string text = kScene;
  text.erase(text.find("steps = 10\n"), 11);
  kdem_test::write_text(dir / "scene.toml", text);
  const auto r = kdem_test::run_kdem(dir,
                                     "run scene.toml --set run.dt='\"auto\"' --set run.time=0.05 "
                                     "--set gravity.g=[0,0,0]");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const double dt = summary_number("dt");
  EXPECT_NEAR(summary_number("contact_time"), ref.tc, 1e-6 * ref.tc);
  EXPECT_NEAR(dt, ref.tc / 50.0, 1e-6 * ref.tc);
  EXPECT_NEAR(summary_number("stable_dt"), ref.stable, 1e-6 * ref.stable);
  // run.time sets the step count; the collision (speed 50, gap 2) is over by then
  // and, resolved at t_c/50, the spheres rebound apart.
  EXPECT_EQ(static_cast<long>(summary_number("steps")), static_cast<long>(std::ceil(0.05 / dt - 1e-9)));
  const auto frames = kdem_test::read_dump(dir / "out" / "traj.dump");
  ASSERT_FALSE(frames.empty());
  EXPECT_LT(frames.back().atoms.at(1)[3], 0.0);  // sphere 1 moves back to -x
  EXPECT_GT(frames.back().atoms.at(2)[3], 0.0);
}

TEST_F(Timestep, TimeAndStepsAreAlternatives) {
  const auto r = kdem_test::run_kdem(dir, "run scene.toml --set run.time=1.0");  // kScene gives steps too
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_NE(r.output.find("run.time"), std::string::npos) << r.output;
  const auto bad = kdem_test::run_kdem(dir, "run scene.toml --set run.dt='\"fast\"'");
  EXPECT_EQ(bad.exit_code, 2) << bad.output;
  EXPECT_NE(bad.output.find("run.dt"), std::string::npos) << bad.output;
}

}  // namespace
