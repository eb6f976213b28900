// A LAMMPS script of several runs (include/kdem/lammps_run.hpp) against Debian's
// lmp on the same file: a pile settles on a floor in chunks until the thermo
// keyword ke is below a threshold (the study's settle-until-quiet loop, as
// written), the floor is unfixed, an outlet added, and the pile drains. The
// thermo lines, the printed lines and the dump frames are compared.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <sstream>
#include <string>
#include <vector>

#include "test_util.hpp"

namespace {

namespace fs = std::filesystem;
using kdem_test::CommandResult;
using kdem_test::have_lammps;
using kdem_test::marked_lines;
using kdem_test::read_dump;
using kdem_test::read_text;
using kdem_test::run_command;
using kdem_test::run_kdem;
using kdem_test::scratch_dir;
using kdem_test::write_text;

// Three staggered rows of unit spheres across a quasi-2D box 10.05 wide: tight
// enough that the settled pile cannot roll for ever.
std::string pile_data() {
  std::ostringstream os;
  std::vector<std::array<double, 2>> xy;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < (r % 2 ? 9 : 10); ++c)
      xy.push_back({0.5 + c * 1.002 + (r % 2 ? 0.5 : 0.0), 0.52 + r * 0.9});
  os << "pile\n\n"
     << xy.size() << " atoms\n1 atom types\n\n0 10.05 xlo xhi\n-5 20 ylo yhi\n0 1.2 zlo zhi\n\n"
     << "Atoms # sphere\n\n";
  char row[160];
  for (std::size_t i = 0; i < xy.size(); ++i) {
    std::snprintf(row, sizeof row, "%zu 1 1 1 %.17g %.17g 0.6\n", i + 1, xy[i][0], xy[i][1]);
    os << row;
  }
  return os.str();
}

const char* const kScript = R"LMP(units lj
atom_style sphere
boundary f f f
comm_modify vel yes
read_data pile.data
neighbor 0.2 bin
neigh_modify delay 0 every 1 check yes
pair_style gran/hertz/history 200000 NULL 2000 NULL 0.5 0
pair_coeff * *
timestep 0.0001
fix integ all nve/sphere
fix grav all gravity 1 vector 0 -1 0
fix sides all wall/gran hertz/history 200000 NULL 2000 NULL 0.3 0 xplane 0 10.05
fix faces all wall/gran hertz/history 200000 NULL 2000 NULL 0.3 0 zplane 0 1.2
fix floor all wall/gran hertz/history 200000 NULL 2000 NULL 0.3 0 yplane 0 NULL
thermo 1000
thermo_style custom step atoms ke time
dump d all custom 2000 pile.dump id type x y z vx vy vz omegax omegay omegaz
dump_modify d sort id format float %.17g
variable ke equal ke
variable chunks loop 40
label settle
run 1000
if "${ke} < 1.5e-5" then "jump SELF settled"
next chunks
jump SELF settle
label settled
print "> settled at step $(step) with $(atoms) atoms"
unfix floor
region outlet block INF INF INF -2 INF INF units box
fix evap all evaporate 1 100000 outlet 1234
thermo_modify lost ignore
run 25000
print "> drained to $(atoms) atoms at step $(step)"
)LMP";

// The thermo table lines (those starting with a step number) and the heads.
std::vector<std::vector<double>> thermo_rows(const std::string& text, int& heads) {
  std::vector<std::vector<double>> rows;
  heads = 0;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);) {
    if (line == "Step Atoms KinEng Time ") ++heads;
    std::istringstream words(line);
    std::vector<double> row;
    for (double v; words >> v;) row.push_back(v);
    if (row.size() == 4 && words.eof()) rows.push_back(row);
  }
  return rows;
}

TEST(LammpsRuns, TheSettleLoopUnfixAndDrainRunAsInLammps) {
  ASSERT_TRUE(have_lammps()) << "lmp (Debian lammps) is needed";
  const fs::path dir = scratch_dir();
  write_text(dir / "pile.data", pile_data());
  write_text(dir / "in.pile", kScript);
  const CommandResult l =
      run_command(std::string("'") + KDEM_LMP + "' -in in.pile -log none -screen lmp.txt", dir);
  ASSERT_EQ(l.exit_code, 0) << l.output << read_text(dir / "lmp.txt");
  const std::string lmp = read_text(dir / "lmp.txt");
  const CommandResult k = run_kdem(dir, "lammps in.pile --out kdem-out > kdem.txt", 1);
  const std::string kdem = read_text(dir / "kdem.txt");
  ASSERT_EQ(k.exit_code, 0) << k.output << kdem;

  // The loop ends in the middle (not at its first chunk, not when the loop
  // variable runs out), and spheres leave through the outlet: the test
  // exercises both, and N at the end is the same in both codes.
  const std::vector<std::string> printed = marked_lines(lmp);
  ASSERT_EQ(printed.size(), 2u) << lmp;
  EXPECT_EQ(marked_lines(kdem), printed);
  int settled_at = 0;
  ASSERT_EQ(std::sscanf(printed[0].c_str(), "> settled at step %d", &settled_at), 1);
  EXPECT_GT(settled_at, 5000);
  EXPECT_LT(settled_at, 40000);
  int left = -1, at = 0;
  ASSERT_EQ(std::sscanf(printed[1].c_str(), "> drained to %d atoms at step %d", &left, &at), 2);
  EXPECT_EQ(at, settled_at + 25000);
  EXPECT_GE(left, 0);
  EXPECT_LT(left, 29) << "nothing drained";

  int heads_l = 0, heads_k = 0;
  const auto rows_l = thermo_rows(lmp, heads_l), rows_k = thermo_rows(kdem, heads_k);
  EXPECT_EQ(heads_k, heads_l);
  EXPECT_EQ(heads_l, settled_at / 1000 + 1) << "one table per run";
  ASSERT_EQ(rows_k.size(), rows_l.size());
  double worst = 0.0;
  for (std::size_t r = 0; r < rows_l.size(); ++r) {
    EXPECT_EQ(rows_k[r][0], rows_l[r][0]) << "row " << r;  // step
    EXPECT_EQ(rows_k[r][1], rows_l[r][1]) << "row " << r;  // atoms
    EXPECT_NEAR(rows_k[r][3], rows_l[r][3], 1e-9) << "row " << r;
    worst = std::max(worst, std::abs(rows_k[r][2] - rows_l[r][2]) / std::max(1e-6, std::abs(rows_l[r][2])));
  }
  // ke is printed with 8 digits; the trajectories agree far closer (the frames).
  EXPECT_LT(worst, 2e-7);

  const auto frames_l = read_dump(dir / "pile.dump"), frames_k = read_dump(dir / "kdem-out" / "pile.dump");
  ASSERT_EQ(frames_k.size(), frames_l.size());
  ASSERT_GT(frames_l.size(), 10u);
  for (std::size_t f = 0; f < frames_l.size(); ++f) {
    ASSERT_EQ(frames_k[f].step, frames_l[f].step);
    EXPECT_LT(kdem_test::max_relative_difference(frames_k[f], frames_l[f]), 1e-8)
        << "frame at step " << frames_l[f].step;
  }
}

// What the checks find stops the script before its first step; what only the
// real pass reaches is refused at its line.
TEST(LammpsRuns, BadCommandsAfterTheFirstRunAreRefused) {
  const fs::path dir = scratch_dir();
  write_text(dir / "pile.data", pile_data());
  const std::string head = std::string(kScript).substr(0, std::string(kScript).find("variable ke"));
  const auto error_of = [&](const std::string& tail) {
    write_text(dir / "in.bad", head + tail);
    fs::remove_all(dir / "bad-out");
    const CommandResult r = run_kdem(dir, "lammps in.bad --out bad-out", 1);
    EXPECT_EQ(r.exit_code, 2) << r.output;
    return r.output;
  };
  // Found by the dry pass: no step has run, nothing is written.
  std::string out = error_of("run 100\ntimestep 0.0002\nrun 100\n");
  EXPECT_NE(out.find("in.bad:21: timestep 0.0002: after the first run kdem lammps changes walls"),
            std::string::npos)
      << out;
  EXPECT_FALSE(fs::exists(dir / "bad-out")) << "the refused script ran";
  out = error_of("run 100\nunfix grav\nrun 100\n");
  EXPECT_NE(
      out.find("in.bad:21: unfix grav: after the first run kdem lammps can unfix walls and the outlet only"),
      std::string::npos)
      << out;
  out = error_of("run 100 start 0\n");
  EXPECT_NE(out.find("in.bad:20: run: 'start' is not a keyword kdem reads"), std::string::npos) << out;
  out = error_of("print \"$(elapsed)\"\nrun 10\n");
  EXPECT_NE(out.find("in.bad:20: thermo keyword elapsed"), std::string::npos) << out;
  // LAMMPS leaves a type that is neither integrated nor frozen in place; kdem
  // refuses it rather than integrate it.
  const std::string unmoved = "group two type 2\nfix integ two nve/sphere\n";
  const std::string integ = "fix integ all nve/sphere\n";
  write_text(dir / "in.bad", head.substr(0, head.find(integ)) + unmoved +
                                 head.substr(head.find(integ) + integ.size()) + "run 100\n");
  const CommandResult unmoving = run_kdem(dir, "lammps in.bad --out bad-out", 1);
  EXPECT_EQ(unmoving.exit_code, 2);
  EXPECT_NE(unmoving.output.find(
                "in.bad:21: run 100: atom type 1 is neither integrated (fix nve/sphere) nor frozen"),
            std::string::npos)
      << unmoving.output;
  // Found only by the real pass (the dry pass reads ke as 0 and takes the other
  // branch): refused at its line, after the runs before it.
  out = error_of("run 10\nif \"$(ke) > 0\" then \"fix late all nve/sphere\"\n");
  EXPECT_NE(out.find("in.bad:21: fix late all nve/sphere: after the first run"), std::string::npos) << out;
  EXPECT_TRUE(fs::exists(dir / "bad-out")) << "the first run ran";
}

}  // namespace
