// kdem study: sweep expansion, key routing and errors; an end-to-end tiny study
// whose replicas equal single `kdem run`s of the same scenes; resume without
// redoing finished replicas; the analysis outputs.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstring>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <string>
#include <vector>

#include "kdem/h5.hpp"
#include "kdem/scene.hpp"
#include "kdem/study.hpp"
#include "test_util.hpp"
#include "tiny_hopper.hpp"

namespace {

using namespace kdem_test;
using json = nlohmann::json;

fs::path study_dir() {
  const fs::path dir = scratch_dir();
  write_text(dir / "base.toml", kTinyHopperScene);  // tests/tiny_hopper.hpp
  write_text(dir / "study.toml", kTinyStudy);       // tests/tiny_hopper.hpp
  return dir;
}

std::vector<std::string> lines_of(const fs::path& file) {
  std::ifstream in(file);
  std::vector<std::string> out;
  for (std::string l; std::getline(in, l);) out.push_back(l);
  return out;
}

TEST(StudyParse, ExpandsTheCartesianProductWithNamedReplicas) {
  const fs::path dir = study_dir();
  const kdem::Study st =
      kdem::load_study((dir / "study.toml").string(), {"output.dir=X", "hopper.height=18.0"});
  ASSERT_EQ(st.replicas.size(), 6u);  // 3 openings x 2 mu_wall x 1 seed
  ASSERT_EQ(st.axes.size(), 3u);
  EXPECT_EQ(st.axes[0].key, "hopper.mu_wall");
  EXPECT_EQ(st.axes[1].key, "hopper.opening");
  EXPECT_EQ(st.axes[2].key, "run.seed");
  EXPECT_EQ(st.out_dir, "X");
  std::set<std::string> names;
  for (const auto& r : st.replicas) {
    names.insert(r.name);
    EXPECT_EQ(r.scene.hopper->fill, 380);     // [scene] applies to all
    EXPECT_EQ(r.scene.hopper->height, 18.0);  // so does a plain --set scene key
    EXPECT_EQ(r.scene.run.seed, 1u);
    EXPECT_EQ(fs::path(r.scene.output.dir).parent_path(), fs::path("X") / "replicas");
  }
  EXPECT_EQ(names.size(), 6u);
  // Last axis fastest: replica 1 differs from replica 0 in the opening only.
  EXPECT_EQ(st.replicas[0].scene.hopper->mu_wall, 0.0);
  EXPECT_EQ(st.replicas[0].scene.hopper->opening, 4.0);
  EXPECT_EQ(st.replicas[1].scene.hopper->opening, 5.0);
  EXPECT_EQ(st.replicas[3].scene.hopper->mu_wall, 0.9);
  // Named by the settings alone (no index), so adding values keeps every name.
  EXPECT_EQ(st.replicas[0].name, "mu_wall0.0_opening4.0_seed1");
  EXPECT_EQ(st.piles[0].name, "mu_wall0.0_seed1");
  // A sweep axis replaced from the command line.
  const kdem::Study st2 = kdem::load_study((dir / "study.toml").string(), {"sweep.hopper.opening=[7.0]"});
  EXPECT_EQ(st2.replicas.size(), 2u);
  EXPECT_EQ(st2.replicas[0].scene.hopper->opening, 7.0);
}

// study.zip: the hybrid linings' two frictions step together (2 linings, not 4).
TEST(StudyParse, ZippedAxesStepTogether) {
  const fs::path dir = study_dir();
  const std::string file = (dir / "study.toml").string();
  const std::vector<std::string> zip = {"study.zip=[\"hopper.mu_wall\", \"hopper.band_mu\"]",
                                        "sweep.hopper.mu_wall=[0.3, 0.6]", "sweep.hopper.band_mu=[0.6, 0.3]",
                                        "hopper.band_height=5.0"};
  const kdem::Study st = kdem::load_study(file, zip);
  ASSERT_EQ(st.replicas.size(), 6u);  // 2 linings x 3 openings x 1 seed
  std::set<std::pair<double, double>> linings;
  for (const auto& r : st.replicas) linings.insert({r.scene.hopper->mu_wall, r.scene.hopper->band_mu});
  EXPECT_EQ(linings, (std::set<std::pair<double, double>>{{0.3, 0.6}, {0.6, 0.3}}));
  EXPECT_EQ(st.replicas[0].name, "band_mu0.6_mu_wall0.3_opening4.0_seed1");
  EXPECT_EQ(st.replicas[3].name, "band_mu0.3_mu_wall0.6_opening4.0_seed1");
  EXPECT_EQ(st.piles.size(), 2u);
  // A zipped axis may repeat a value; the points (value tuples) may not repeat.
  std::vector<std::string> four = zip;
  four[1] = "sweep.hopper.mu_wall=[0.3, 0.6, 0.3, 0.6]";
  four[2] = "sweep.hopper.band_mu=[0.6, 0.3, 0.3, 0.6]";
  EXPECT_EQ(kdem::load_study(file, four).replicas.size(), 12u);
  auto message = [&](std::vector<std::string> sets) {
    try {
      kdem::load_study(file, sets);
    } catch (const kdem::InputError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  std::vector<std::string> bad = zip;
  bad[2] = "sweep.hopper.band_mu=[0.6]";
  EXPECT_NE(message(bad).find("as many values each: hopper.mu_wall has 2, hopper.band_mu has 1"),
            std::string::npos)
      << message(bad);
  bad = zip;
  bad[0] = "study.zip=[\"hopper.mu_wall\", \"hopper.mu_side\"]";
  EXPECT_NE(message(bad).find("'hopper.mu_side', which is not a sweep axis"), std::string::npos)
      << message(bad);
  bad[0] = "study.zip=[\"hopper.mu_wall\"]";
  EXPECT_NE(message(bad).find("at least two axes"), std::string::npos) << message(bad);
  bad = zip;
  bad[1] = "sweep.hopper.mu_wall=[0.3, 0.3]";
  bad[2] = "sweep.hopper.band_mu=[0.6, 0.6]";
  EXPECT_NE(message(bad).find("study.zip repeats a point"), std::string::npos) << message(bad);
}

// A pile has no opening: a study of hoppers narrower than the base scene's
// opening allows runs with shared piles, and each drain checks its own opening.
TEST(StudyParse, NarrowHoppersShareValidPilesAndEachDrainChecksItsOpening) {
  const std::string text =
      "[study]\nseeds = 1\n[scene.hopper]\nwidth = 12.0\n[sweep.hopper]\n"
      "opening = [4.0, 6.0]\n";
  const kdem::Study st = kdem::load_study_text(text, "narrow.toml", ".", {});  // the default hopper: a = 14
  ASSERT_EQ(st.piles.size(), 1u);
  EXPECT_EQ(st.piles[0].scene.hopper->width, 12.0);
  EXPECT_EQ(st.replicas[1].scene.hopper->opening, 6.0);
  try {
    kdem::load_study_text(text, "narrow.toml", ".", {"sweep.hopper.opening=[4.0, 11.0]"});
    ADD_FAILURE() << "an opening wider than the base allows was accepted";
  } catch (const kdem::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("replica opening11.0_seed1"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("hopper.opening must be > 0"), std::string::npos) << e.what();
  }
}

TEST(StudyParse, BadInputNamesTheKey) {
  const fs::path dir = study_dir();
  const std::string file = (dir / "study.toml").string();
  auto message = [&](const std::vector<std::string>& sets) {
    try {
      kdem::load_study(file, sets);
    } catch (const kdem::InputError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_NE(message({"study.sedes=3"}).find("study.sedes"), std::string::npos);
  EXPECT_NE(message({"sweep.hopper.openin=[4.0]"}).find("openin"), std::string::npos);
  EXPECT_NE(message({"sweep.hopper.opening=[]"}).find("sweep.hopper.opening"), std::string::npos);
  EXPECT_NE(message({"sweep.hopper.opening=[4.0, 4.0]"}).find("repeats"), std::string::npos);
  EXPECT_NE(message({"hopper.opening=9.0"}).find("sweep axis"), std::string::npos);
  EXPECT_NE(message({"sweep.hopper.opening=[-1.0]"}).find("opening"), std::string::npos);
  EXPECT_NE(message({"study.base=missing.toml"}).find("missing.toml"), std::string::npos);
  EXPECT_NE(message({"study.seeds=2", "sweep.run.seed=[1,2]"}).find("alternatives"), std::string::npos);
  // seeds = 0 without a seed axis would silently run the base seed only; beside one it is accepted.
  EXPECT_NE(message({"study.seeds=0"}).find("study.seeds = 0 gives no seeds"), std::string::npos)
      << message({"study.seeds=0"});
  EXPECT_NE(message({"study.seeds=-2"}).find("study.seeds must be >= 1"), std::string::npos);
  EXPECT_EQ(message({"study.seeds=0", "sweep.run.seed=[3, 4]"}), "no error");
  EXPECT_NE(message({"output.dump=x.dump"}).find("output.dump"), std::string::npos);
  // Beyond the replica limit: refused before anything is expanded (10^12 seeds
  // made the seed axis first; found by fuzzing).
  EXPECT_NE(message({"study.seeds=1000000000000"}).find("at most 100000"), std::string::npos);
  std::string values = "[";
  for (int i = 1; i <= 100; ++i) values += std::to_string(i) + (i < 100 ? ", " : "]");
  // The tiny study's 3 openings x 2 wall frictions, x 100 band frictions x 100 seeds x 11 side frictions.
  const std::string many =
      message({"sweep.hopper.band_mu=" + values, "sweep.run.seed=" + values, "study.seeds=0",
               "sweep.hopper.mu_side=[0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1]"});
  EXPECT_NE(many.find("expands to 660000 replicas (limit 100000)"), std::string::npos) << many;
  // Through the binary: exit code 2 and the key in the message.
  const CommandResult r = run_kdem(dir, "study study.toml --set hopper.fil=3");
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_NE(r.output.find("fil"), std::string::npos) << r.output;
  write_text(dir / "particles.toml", "[run]\nsteps = 1\n[particles]\ndata = \"x.data\"\n");
  write_text(dir / "bad.toml", "[study]\nbase = \"particles.toml\"\n");
  std::ofstream(dir / "x.data") << "x\n\n0 atoms\n1 atom types\n0 1 xlo xhi\n0 1 ylo yhi\n0 1 zlo zhi\n";
  const CommandResult r2 = run_kdem(dir, "study bad.toml");
  EXPECT_EQ(r2.exit_code, 2) << r2.output;
  EXPECT_NE(r2.output.find("[hopper]"), std::string::npos) << r2.output;
}

TEST(StudyRun, ReplicasEqualSingleRunsAndTheAnalysisIsWritten) {
  const fs::path dir = study_dir();
  const CommandResult r = run_kdem(dir, "study study.toml");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const fs::path out = dir / "S";
  for (const char* f : {"exponents.csv", "fits.md", "study.h5", "study.json"})
    EXPECT_TRUE(fs::exists(out / f)) << f;
  // The seed paper's figures (docs/paper-figures.md) and the study's own.
  for (const char* f : {"fill_a14.png", "fill_mu0.png", "dndt.png", "flow_rate.png", "flow_rate_gs.png",
                        "packing.png", "packing_boxes.png", "exit_speed.png", "exit_scatter.png",
                        "exit_profiles.png", "exit_collapse.png", "collapse.png", "velocity_fields.png",
                        "velocity_deviation.png", "centreline.png", "centreline_methods.png"})
    EXPECT_TRUE(fs::exists(out / f)) << f << "\n" << r.output;

  // exponents.csv: the header and one row per wall friction, 3 openings, 1 seed.
  const auto csv = lines_of(out / "exponents.csv");
  ASSERT_EQ(csv.size(), 3u);
  EXPECT_EQ(csv[0], "mu_wall,gamma,gamma_err,n_openings,n_seeds,gamma_unweighted,gamma_unweighted_err");
  for (int k = 1; k <= 2; ++k) {
    std::stringstream ss(csv[k]);
    std::vector<std::string> cells;
    for (std::string c; std::getline(ss, c, ',');) cells.push_back(c);
    ASSERT_EQ(cells.size(), 7u) << csv[k];
    EXPECT_DOUBLE_EQ(std::stod(cells[0]), k == 1 ? 0.0 : 0.9);
    const double gamma = std::stod(cells[1]), err = std::stod(cells[2]);
    EXPECT_TRUE(std::isfinite(gamma)) << csv[k];
    // With frictionless walls W grows with the opening even in this 380-sphere
    // hopper. At mu_W = 0.9 its drains run near clogging (a / d = 4 to 6.5) and
    // W(a) is noise at this size: measured, 2.10, 4.00, 3.29 at a = 4, 5, 6.5
    // with one build, and 8.0 (from a 0.15 tau steady window), 3.29, 4.32 after
    // a last-bit change of the sphere masses, so gamma's sign there is not a
    // law this scene can show (the seed-size study shows gamma's fall with
    // mu_W, docs/study.md).
    if (k == 1) {
      EXPECT_GT(gamma, 0.5) << "W must grow with the opening: " << csv[k];
    }
    EXPECT_GE(err, 0.0);
    EXPECT_EQ(cells[3], "3");
    EXPECT_EQ(cells[4], "1");
    // One seed says nothing of the seed scatter: the headline fit is the
    // unweighted one then, to the bit.
    EXPECT_EQ(cells[5], cells[1]) << csv[k];
    EXPECT_EQ(cells[6], cells[2]) << csv[k];
  }

  // The 6 drains of the 2 shared piles ran as one batch (docs/study.md "Execution").
  const json ex = json::parse(read_text(out / "execution.json"));
  ASSERT_EQ(ex["batches"].size(), 1u) << ex.dump();
  EXPECT_EQ(ex["batches"][0]["replicas"], 6);
  EXPECT_EQ(ex["replicas_alone"], 0);

  // A replica is a single `kdem run` of its scene: run one alone and compare.
  const kdem::Study st = kdem::load_study((dir / "study.toml").string(), {});
  const auto& rep = st.replicas[4];  // mu_wall 0.9, opening 5
  std::string sets;
  for (const auto& o : rep.overrides)
    if (o.rfind("output.dir=", 0) != 0) sets += " --set '" + o + "'";
  const CommandResult single = run_kdem(dir, "run base.toml --set output.dir=single" + sets);
  ASSERT_EQ(single.exit_code, 0) << single.output;
  kdem::h5::File a((dir / rep.scene.output.dir / "run.h5").string(), kdem::h5::File::Mode::Read);
  kdem::h5::File b((dir / "single" / "run.h5").string(), kdem::h5::File::Mode::Read);
  // Bit for bit (empty bins hold NaN, which == would call different).
  for (const char* ds : {"/timeseries/N", "/exit/h", "/field/speed", "/final_state/x"}) {
    const auto va = a.read_double(ds), vb = b.read_double(ds);
    ASSERT_EQ(va.size(), vb.size()) << ds;
    EXPECT_EQ(std::memcmp(va.data(), vb.data(), va.size() * sizeof(double)), 0) << ds;
  }
  const json sa = json::parse(read_text(dir / rep.scene.output.dir / "summary.json"));
  const json sb = json::parse(read_text(dir / "single" / "summary.json"));
  EXPECT_EQ(sa["flow_rate"], sb["flow_rate"]);

  // study.h5 holds the per-replica results that the summaries hold.
  kdem::h5::File sh((out / "study.h5").string(), kdem::h5::File::Mode::Read);
  const auto w = sh.read_double("/replicas/flow_rate");
  ASSERT_EQ(w.size(), 6u);
  EXPECT_EQ(w[4], sa["flow_rate"].get<double>());
  EXPECT_EQ(sh.attr_int("/series", "count"), 2);

  // Resume: a finished study reruns nothing; a replica whose record is gone is
  // rerun alone and gives the same result.
  ASSERT_TRUE(fs::remove(dir / st.replicas[2].scene.output.dir / "replica.json"));
  const std::string before = read_text(out / "exponents.csv");
  const CommandResult again = run_kdem(dir, "study study.toml");
  ASSERT_EQ(again.exit_code, 0) << again.output;
  EXPECT_NE(again.output.find("5 already finished, 1 to run"), std::string::npos) << again.output;
  EXPECT_EQ(read_text(out / "exponents.csv"), before);
  const CommandResult third = run_kdem(dir, "study study.toml");
  EXPECT_NE(third.output.find("6 already finished, 0 to run"), std::string::npos) << third.output;
}

// A made-up study through the analysis' interface (docs/study-fits.md "Errors
// with few seeds"): the tiny study at 3 seeds, then every seed's W at a = 5 set
// to one value in the summaries (three seeds that agree exactly: a standard
// error of 0), analysed again. That point still gets the series' pooled error,
// which is checked against the formula from the replicas' own values and errors;
// the weighted and unweighted fits stand side by side; the resampling check
// fits all 3 pairs of seeds.
TEST(StudyRun, SeedsThatAgreeStillGetThePooledError) {
  const fs::path dir = study_dir();
  const std::string sets = "--set study.seeds=3 --set 'sweep.hopper.mu_wall=[0.0]'";
  ASSERT_EQ(run_kdem(dir, "study study.toml " + sets).exit_code, 0);
  const kdem::Study st =
      kdem::load_study((dir / "study.toml").string(), {"study.seeds=3", "sweep.hopper.mu_wall=[0.0]"});
  ASSERT_EQ(st.replicas.size(), 9u);
  double agreed = -1;
  for (const auto& rep : st.replicas) {
    if (rep.scene.hopper->opening != 5.0) continue;
    const fs::path file = dir / rep.scene.output.dir / "summary.json";
    json j = json::parse(read_text(file));
    if (agreed < 0) agreed = j["flow_rate"].get<double>();
    j["flow_rate"] = agreed;
    std::ofstream(file) << j.dump(2);
  }
  const CommandResult r = run_kdem(dir, "study study.toml " + sets + " --analyse");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  kdem::h5::File h((dir / "S" / "study.h5").string(), kdem::h5::File::Mode::Read);
  const auto open = h.read_double("/series/0/opening"), mean = h.read_double("/series/0/flow_rate");
  const auto sem = h.read_double("/series/0/flow_rate_sem"), err = h.read_double("/series/0/flow_rate_err");
  ASSERT_EQ(open.size(), 3u);
  EXPECT_EQ(open[1], 5.0);
  EXPECT_EQ(sem[1], 0.0) << "the three seeds agree at a = 5";
  // The pooled error by hand from /replicas: u_j the rms of the drains' own
  // errors, r^2 = sum ((W - m_j) / u_j)^2 / dof, err_j = u_j sqrt(max(r^2, 1) / 3).
  const auto ra = h.read_double("/replicas/opening"), rw = h.read_double("/replicas/flow_rate");
  const auto re = h.read_double("/replicas/flow_rate_err");
  double ss = 0;
  std::vector<double> u(3, 0.0);
  for (std::size_t j = 0; j < 3; ++j) {
    for (std::size_t i = 0; i < ra.size(); ++i)
      if (ra[i] == open[j]) u[j] += re[i] * re[i] / 3;
    u[j] = std::sqrt(u[j]);
    for (std::size_t i = 0; i < ra.size(); ++i)
      if (ra[i] == open[j]) ss += (rw[i] - mean[j]) * (rw[i] - mean[j]) / (u[j] * u[j]);
  }
  const double r2 = std::max(ss / 6, 1.0);
  for (std::size_t j = 0; j < 3; ++j) {
    ASSERT_GT(u[j], 0) << "a drain without its own error";
    EXPECT_NEAR(err[j], u[j] * std::sqrt(r2 / 3), 1e-12 * u[j]) << "a = " << open[j];
  }
  EXPECT_GT(err[1], 0.0);
  EXPECT_NEAR(h.attr_double("/series/0", "flow_rate_ratio") * h.attr_double("/series/0", "flow_rate_ratio"),
              ss / 6, 1e-9 * std::max(1.0, ss / 6));
  // Both fits, the resampling check over the 3 pairs of seeds, in every output.
  const std::string md = read_text(dir / "S" / "fits.md");
  EXPECT_NE(md.find("| mu_wall=0.0 | pooled | "), std::string::npos) << md;
  EXPECT_NE(md.find("| mu_wall=0.0 | unweighted | "), std::string::npos) << md;
  EXPECT_NE(md.find("| mu_wall=0.0 | gamma | 3 | "), std::string::npos) << md;
  EXPECT_EQ(h.attr_int("/series/0/coverage/gamma/pooled", "subsets"), 3);
  EXPECT_EQ(h.attr_int("/series/0/power_law", "points"), 3);
  EXPECT_TRUE(h.exists("/series/0/power_law_unweighted"));
  const auto csv = lines_of(dir / "S" / "exponents.csv");
  ASSERT_EQ(csv.size(), 2u);
  EXPECT_NE(csv[1].find(",3,3,"), std::string::npos) << csv[1] << ": 3 openings, 3 seeds";
}

// On a host backend the auto batch size runs alone a replica bound for more
// than 4096 particles per thread (its fill and base spheres; docs/study.md
// "Execution: batches"); one bound for fewer shares a batch.
TEST(StudyRun, OnAHostBackendReplicasThatFillTheThreadsRunAlone) {
  const fs::path dir = study_dir();
  const CommandResult big = run_kdem(dir, "study study.toml --set hopper.fill=40000 --set output.dir=BIG");
  ASSERT_EQ(big.exit_code, 0) << big.output;
  const json sb = json::parse(read_text(dir / "BIG" / "study.json"));
  const std::string backend = sb["backend"];
  if (backend != "OpenMP" && backend != "Serial" && backend != "Threads") GTEST_SKIP() << backend;
  const int threads = sb["threads"];
  ASSERT_LT(threads * 4096, 40000) << "a fill of 40000 is not above the bound at this thread count";
  EXPECT_EQ(sb["execution"]["replicas_alone"], 6) << sb["execution"]["units"].dump();
  EXPECT_EQ(sb["execution"]["batches"].size(), 0u);

  for (const int fill : {threads * 4096 + 1, threads * 4096 - 100}) {  // the tiny hopper has 16 base spheres
    const std::string out = "F" + std::to_string(fill);
    const CommandResult r = run_kdem(
        dir, "study study.toml --set hopper.fill=" + std::to_string(fill) + " --set output.dir=" + out);
    ASSERT_EQ(r.exit_code, 0) << r.output;
    const json ex = json::parse(read_text(dir / out / "study.json"))["execution"];
    const bool alone = fill > threads * 4096;
    EXPECT_EQ(ex["replicas_alone"], alone ? 6 : 0) << fill << " " << ex["units"].dump();
    EXPECT_EQ(ex["batches"].size(), alone ? 0u : 1u) << fill << " " << ex["units"].dump();
  }
}

// study.share_settle (the default): the replicas that differ only in the opening
// drain one pile, settled once; share_settle = false gives every replica its own
// settle. --plan prints the cost before anything runs, and the run records the
// plan against the actual cost.
TEST(StudyPiles, OpeningsShareOnePileAndThePlanComesFirst) {
  const fs::path dir = study_dir();
  const kdem::Study st = kdem::load_study((dir / "study.toml").string(), {});
  ASSERT_EQ(st.piles.size(), 2u) << "one pile per wall friction (1 seed)";
  for (const auto& pile : st.piles) {
    EXPECT_EQ(pile.members.size(), 3u);
    EXPECT_FALSE(pile.scene.hopper->settle_base);
    EXPECT_TRUE(pile.scene.hopper->settle_only);
    for (int m : pile.members)
      EXPECT_EQ(st.replicas[m].scene.hopper->pile, (fs::path(pile.scene.output.dir) / "settled.h5").string());
  }
  const kdem::Study own = kdem::load_study((dir / "study.toml").string(), {"study.share_settle=false"});
  EXPECT_TRUE(own.piles.empty());
  for (const auto& r : own.replicas) EXPECT_TRUE(r.scene.hopper->pile.empty());

  const CommandResult plan = run_kdem(dir, "study study.toml --plan");
  ASSERT_EQ(plan.exit_code, 0) << plan.output;
  EXPECT_NE(plan.output.find("6 replicas, 2 shared piles"), std::string::npos) << plan.output;
  EXPECT_NE(plan.output.find("particle-steps/s"), std::string::npos) << plan.output;
  const json pj = json::parse(read_text(dir / "S" / "plan.json"));
  ASSERT_EQ(pj["rows"].size(), 8u);
  EXPECT_GT(pj["calibration"]["particle_steps_per_second"].get<double>(), 0.0);
  // The fastest of 3 repeats of at least 0.25 s each (a 0.02 s calibration was
  // 200x off beside another job).
  EXPECT_EQ(pj["calibration"]["repeat_rates"].size(), 3u);
  EXPECT_GE(pj["calibration"]["seconds"].get<double>(), 0.25);
  EXPECT_GT(pj["machine"]["cores"].get<int>(), 0);
  EXPECT_GT(pj["wall_seconds"].get<double>(), 0.0);
  EXPECT_FALSE(fs::exists(dir / "S" / "replicas")) << "--plan runs nothing";

  const CommandResult r = run_kdem(dir, "study study.toml");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  for (const auto& pile : st.piles) {
    EXPECT_TRUE(fs::exists(fs::path(dir / pile.scene.output.dir) / "settled.h5")) << pile.name;
    const json pr = json::parse(read_text(dir / pile.scene.output.dir / "pile.json"));
    EXPECT_EQ(pr["status"], "done");
    // Its members started from the same settled state: the same settle record.
    std::set<double> settle_times;
    for (int m : pile.members)
      settle_times.insert(
          json::parse(read_text(dir / st.replicas[m].scene.output.dir / "summary.json"))["settle_time"]
              .get<double>());
    EXPECT_EQ(settle_times.size(), 1u) << pile.name;
  }
  const json ex = json::parse(read_text(dir / "S" / "execution.json"));
  EXPECT_EQ(ex["piles"], 2);
  EXPECT_GT(ex["plan"]["particle_steps"].get<double>(), 0.0);
  EXPECT_GT(ex["actual"]["particle_steps"].get<double>(), 0.0);
  EXPECT_EQ(ex["actual"]["runs_counted"], 8);

  // A drain key edited in the study file and a measurement key in the base
  // scene: the piles are kept, the replicas drain them again. A key a pile
  // depends on edited in the base scene (which no override shows): the piles
  // settle again, and so their members drain again.
  write_text(dir / "study.toml",
             std::string(kTinyStudy)
                 .replace(std::string(kTinyStudy).find("clog_time = 4.0"), 15, "clog_time = 4.5"));
  std::string base = kTinyHopperScene;
  EXPECT_EQ(json::parse(read_text(dir / st.replicas[0].scene.output.dir / "replica.json"))["base_text"],
            base);
  base.replace(base.find("packing_every = 1000"), 20, "packing_every = 500 ");
  write_text(dir / "base.toml", base);
  const CommandResult drain_edit = run_kdem(dir, "study study.toml");
  ASSERT_EQ(drain_edit.exit_code, 0) << drain_edit.output;
  EXPECT_NE(drain_edit.output.find("0 already finished, 6 to run"), std::string::npos) << drain_edit.output;
  EXPECT_EQ(drain_edit.output.find("[study] pile "), std::string::npos) << "no pile settles again";
  base.replace(base.find("mu = 0.86"), 9, "mu = 0.80");
  write_text(dir / "base.toml", base);
  const CommandResult base_edit = run_kdem(dir, "study study.toml");
  ASSERT_EQ(base_edit.exit_code, 0) << base_edit.output;
  EXPECT_NE(base_edit.output.find("settles again ("), std::string::npos) << base_edit.output;
  EXPECT_NE(base_edit.output.find("contact.mu = 0.860000, this scene has 0.800000"), std::string::npos)
      << base_edit.output;
  EXPECT_NE(base_edit.output.find("0 already finished, 6 to run"), std::string::npos) << base_edit.output;
  for (const auto& pile : st.piles)
    for (int m : pile.members) {
      const json rj = json::parse(read_text(dir / st.replicas[m].scene.output.dir / "replica.json"));
      EXPECT_EQ(rj["status"], "done") << "drained the new pile";
    }
}

// --plan beside a busy job (two busy loops on the cores): it says the machine
// looks loaded, and still calibrates on repeats of at least 0.25 s. The loops
// end by themselves after 2 minutes should the test be killed before it kills them.
TEST(StudyPlan, ABusyMachineIsSaidAndTheCalibrationStillRepeats) {
  const fs::path dir = study_dir();
  const CommandResult r = run_command(
      "timeout 120 sh -c 'while :; do :; done' & b1=$!; timeout 120 sh -c 'while :; do :; done' & b2=$!; "
      "sleep 0.5; "
      "OMP_NUM_THREADS=2 '" KDEM_BINARY "' study study.toml --plan; code=$?; kill $b1 $b2; exit $code",
      dir);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("warning: the machine looks loaded ("), std::string::npos) << r.output;
  const json pj = json::parse(read_text(dir / "S" / "plan.json"));
  EXPECT_TRUE(pj["machine"]["loaded"].get<bool>()) << pj["machine"].dump();
  EXPECT_GE(pj["machine"]["others_running"].get<int>(), 1) << pj["machine"].dump();
  EXPECT_EQ(pj["calibration"]["repeat_rates"].size(), 3u);
  EXPECT_GE(pj["calibration"]["seconds"].get<double>(), 0.25);
  EXPECT_GT(pj["calibration"]["particle_steps_per_second"].get<double>(), 0.0);
}

// A study that grows: openings added to a finished study run only the new
// drains; the finished replicas and piles are kept byte for byte (their names
// carry no index), --plan counts them as done, and the analysis covers all.
// Folders named by an older kdem (r0000_..., p0000_...) are adopted.
TEST(StudyGrows, AddedOpeningsRunOnlyTheirDrainsAndTheOldOutputsAreKept) {
  const fs::path dir = study_dir();
  const CommandResult first = run_kdem(dir, "study study.toml --set 'sweep.hopper.opening=[4.0, 6.5]'");
  ASSERT_EQ(first.exit_code, 0) << first.output;
  const kdem::Study grown = kdem::load_study((dir / "study.toml").string(), {});
  std::map<std::string, std::string> kept;  // file -> bytes, of the first study's outputs
  for (const auto& rep : grown.replicas)
    if (rep.scene.hopper->opening != 5.0)
      for (const char* f : {"run.h5", "summary.json", "initial.data"})
        kept[(fs::path(rep.scene.output.dir) / f).string()] = read_text(dir / rep.scene.output.dir / f);
  for (const auto& pile : grown.piles)
    kept[(fs::path(pile.scene.output.dir) / "settled.h5").string()] =
        read_text(dir / pile.scene.output.dir / "settled.h5");
  ASSERT_EQ(kept.size(), 4u * 3u + 2u);

  const CommandResult plan = run_kdem(dir, "study study.toml --plan");
  ASSERT_EQ(plan.exit_code, 0) << plan.output;
  EXPECT_NE(plan.output.find("already done in S: 4 of 6 replicas, 2 of 2 piles"), std::string::npos)
      << plan.output;
  const json pj = json::parse(read_text(dir / "S" / "plan.json"));
  int done_rows = 0;
  for (const auto& row : pj["rows"]) done_rows += row["done"].get<bool>();
  EXPECT_EQ(done_rows, 6);
  EXPECT_LT(pj["particle_steps"].get<double>(), 0.5 * pj["particle_steps_all"].get<double>())
      << "what is left: 2 of 6 drains and no pile";

  const CommandResult r = run_kdem(dir, "study study.toml");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("4 already finished, 2 to run"), std::string::npos) << r.output;
  EXPECT_EQ(r.output.find("[study] pile "), std::string::npos) << "no pile settles again\n" << r.output;
  for (const auto& [file, bytes] : kept) EXPECT_EQ(read_text(dir / file), bytes) << file;
  kdem::h5::File sh((dir / "S" / "study.h5").string(), kdem::h5::File::Mode::Read);
  EXPECT_EQ(sh.read_double("/replicas/flow_rate").size(), 6u);
  EXPECT_NE(read_text(dir / "S" / "exponents.csv").find(",3,1"), std::string::npos) << "3 openings fitted";

  // The same directory as an older kdem named it: every folder with an index,
  // the records with its paths. One replica's record is gone (it runs again).
  std::map<std::string, std::string> legacy;  // new folder -> indexed folder
  for (std::size_t k = 0; k < grown.piles.size(); ++k)
    legacy[grown.piles[k].scene.output.dir] =
        (dir / "S" / "piles" / ("p000" + std::to_string(k) + "_" + grown.piles[k].name)).string();
  for (const auto& rep : grown.replicas)
    legacy[rep.scene.output.dir] =
        (dir / "S" / "replicas" / ("r000" + std::to_string(rep.index) + "_" + rep.name)).string();
  for (const auto& rep : grown.replicas) {
    json rj = json::parse(read_text(dir / rep.scene.output.dir / "replica.json"));
    std::vector<std::string> overrides;
    for (const std::string& o : rj["overrides"].get<std::vector<std::string>>())
      overrides.push_back(
          o.rfind("output.dir=", 0) == 0 ? "output.dir=\"" + legacy[rep.scene.output.dir] + "\""
          : o.rfind("hopper.pile=", 0) == 0
              ? "hopper.pile=\"" + legacy[grown.piles[rep.pile].scene.output.dir] + "/settled.h5\""
              : o);
    rj["overrides"] = overrides;
    write_text(dir / rep.scene.output.dir / "replica.json", rj.dump(2));
  }
  for (const auto& [now, old] : legacy) fs::rename(dir / now, old);
  fs::remove(fs::path(legacy[grown.replicas[1].scene.output.dir]) / "replica.json");
  const CommandResult adopt_plan = run_kdem(dir, "study study.toml --plan");
  EXPECT_NE(adopt_plan.output.find("already done in S: 5 of 6 replicas, 2 of 2 piles"), std::string::npos)
      << adopt_plan.output;
  EXPECT_TRUE(fs::exists(legacy[grown.piles[0].scene.output.dir])) << "--plan renames nothing";
  const CommandResult adopted = run_kdem(dir, "study study.toml");
  ASSERT_EQ(adopted.exit_code, 0) << adopted.output;
  EXPECT_NE(adopted.output.find("adopted 8 folder(s) named by index"), std::string::npos) << adopted.output;
  EXPECT_NE(adopted.output.find("5 already finished, 1 to run"), std::string::npos) << adopted.output;
  for (const auto& [file, bytes] : kept) EXPECT_EQ(read_text(dir / file), bytes) << file;
  const auto& rerun = grown.replicas[1];
  EXPECT_EQ(json::parse(read_text(dir / rerun.scene.output.dir / "replica.json"))["status"], "done");

  // The finished study copied whole to another folder (its records name the
  // old one): nothing runs again there.
  fs::copy(dir / "S", dir / "T", fs::copy_options::recursive);
  const CommandResult moved = run_kdem(dir, "study study.toml --set output.dir=T");
  ASSERT_EQ(moved.exit_code, 0) << moved.output;
  EXPECT_NE(moved.output.find("6 already finished, 0 to run"), std::string::npos) << moved.output;
  EXPECT_EQ(moved.output.find("[study] pile "), std::string::npos) << "no pile settles again\n"
                                                                   << moved.output;
}

}  // namespace
