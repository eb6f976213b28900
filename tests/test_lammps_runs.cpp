// LAMMPS scripts of several runs (include/kdem/lammps_run.hpp) against Debian's
// lmp on the same file: examples/lammps/in.pile (a pile settles on a floor in
// chunks until the thermo keyword ke is below a threshold, the study's
// settle-until-quiet loop as written; the floor is unfixed, an outlet added, and
// the pile drains), atoms the script makes, examples/lammps/in.hopper, and what
// is refused. The thermo lines, the printed lines and the dump frames are
// compared.
#include <gtest/gtest.h>

#include <array>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "kdem/io.hpp"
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
using json = nlohmann::json;

// The refusal test's pile: three staggered rows of unit spheres across a
// quasi-2D box 10.05 wide, from a data file (examples/lammps/in.pile makes the
// same rows with create_atoms).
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

// DIR/NAME run by lmp (its screen in lmp.txt) and by kdem lammps (stdout in
// kdem.txt, outputs in kdem-out): "" when both ran, else what failed.
std::string run_both(const fs::path& dir, const std::string& name) {
  const CommandResult l =
      run_command(std::string("'") + KDEM_LMP + "' -in " + name + " -log none -screen lmp.txt", dir);
  if (l.exit_code != 0) return "lmp: " + l.output + read_text(dir / "lmp.txt");
  const CommandResult k = run_kdem(dir, "lammps " + name + " --out kdem-out > kdem.txt", 1);
  if (k.exit_code != 0) return "kdem: " + k.output + read_text(dir / "kdem.txt");
  return "";
}

std::vector<std::string> lines_of(const std::string& text) {
  std::vector<std::string> lines;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);) lines.push_back(line);
  return lines;
}

// A log's lines that are the script's own echoed commands (as read, and as
// substituted), its prints ("> ...") and its thermo heads: the lines whose first
// word starts a line of the script, and the "> " and "Step " lines. Thermo rows,
// whose last digit may differ, are compared apart; LAMMPS' own notes are not
// kdem's to write.
std::vector<std::string> script_lines_of_log(const std::string& log, const std::string& script) {
  std::set<std::string> first_words;
  for (const std::string& line : lines_of(script)) {
    std::istringstream words(line);
    std::string first;
    if (words >> first && first[0] != '#') first_words.insert(first);
  }
  std::vector<std::string> kept;
  for (const std::string& line : lines_of(log)) {
    std::istringstream words(line);
    std::string first;
    if (!(words >> first) || line[0] == ' ') continue;  // LAMMPS' own notes are indented
    if (line.rfind("> ", 0) == 0 || line.rfind("Step ", 0) == 0 || first_words.count(first))
      kept.push_back(line);
  }
  return kept;
}

// examples/lammps/in.pile, as shipped; LAMMPS' log beside kdem's.
TEST(LammpsRuns, TheSettleLoopUnfixAndDrainRunAsInLammps) {
  ASSERT_TRUE(have_lammps()) << "lmp (Debian lammps) is needed";
  const fs::path dir = scratch_dir();
  write_text(dir / "in.pile", read_text(fs::path(KDEM_SOURCE_DIR) / "examples" / "lammps" / "in.pile"));
  const CommandResult l =
      run_command(std::string("'") + KDEM_LMP + "' -in in.pile -log lmp.log -screen lmp.txt", dir);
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

  // The log (log.lammps in the output folder by default): the echoed commands
  // (LAMMPS' default echo log: the settle loop's 24 passes, each substitution),
  // the prints and the thermo tables, as lmp's log has them.
  const std::string script = read_text(dir / "in.pile");
  const std::string log_l = read_text(dir / "lmp.log"), log_k = read_text(dir / "kdem-out" / "log.lammps");
  const auto echoed_l = script_lines_of_log(log_l, script), echoed_k = script_lines_of_log(log_k, script);
  EXPECT_GT(echoed_l.size(), 24u * 5u);
  EXPECT_EQ(echoed_k, echoed_l);
  int log_heads_k = 0;
  EXPECT_EQ(thermo_rows(log_k, log_heads_k), rows_k);
  EXPECT_EQ(log_heads_k, heads_l);

  const auto frames_l = read_dump(dir / "pile.dump"), frames_k = read_dump(dir / "kdem-out" / "pile.dump");
  ASSERT_EQ(frames_k.size(), frames_l.size());
  ASSERT_GT(frames_l.size(), 10u);
  for (std::size_t f = 0; f < frames_l.size(); ++f) {
    ASSERT_EQ(frames_k[f].step, frames_l[f].step);
    EXPECT_LT(kdem_test::max_relative_difference(frames_k[f], frames_l[f]), 1e-8)
        << "frame at step " << frames_l[f].step;
  }
}

// Atoms the script makes: random ones in a region (LAMMPS' generator and order of
// trials), a frozen base from a loop of single atoms, overlaps deleted (LAMMPS'
// order and IDs after it), diameters and densities set (set diameter keeps the
// mass, as LAMMPS' does). The first frame is the same to the bit; the run after
// it within the parity tolerance.
TEST(LammpsRuns, AtomsTheScriptMakesAreTheAtomsLammpsMakes) {
  ASSERT_TRUE(have_lammps()) << "lmp (Debian lammps) is needed";
  const fs::path dir = scratch_dir();
  write_text(dir / "in.atoms", R"LMP(units lj
atom_style sphere
boundary f f f
comm_modify vel yes
region box block 0 20 0 30 0 1.2 units box
create_box 2 box
region fill block 1 19 3 29 0.55 0.65 units box
create_atoms 1 random 900 4821 fill
variable i loop 19
label base
create_atoms 2 single $i 0.5 0.6 units box
next i
jump SELF base
pair_style gran/hertz/history 200000 NULL 50 NULL 0.5 0
pair_coeff * *
neighbor 0.2 bin
neigh_modify delay 0 every 1 check yes
delete_atoms overlap 0.9 all all
set type 1 density 1.9098593171027443 diameter 0.95
group mobile type 1
group base type 2
fix freeze base freeze
fix integ mobile nve/sphere
fix grav mobile gravity 1 vector 0 -1 0
fix sides mobile wall/gran hertz/history 200000 NULL 50 NULL 0.3 0 xplane 0 20
fix faces mobile wall/gran hertz/history 200000 NULL 50 NULL 0.3 0 zplane 0 1.2
timestep 0.0001
dump d all custom 2500 atoms.dump id type x y z vx vy vz omegax omegay omegaz
dump_modify d sort id format float %.17g
run 10000
)LMP");
  const CommandResult l =
      run_command(std::string("'") + KDEM_LMP + "' -in in.atoms -log none -screen none", dir);
  ASSERT_EQ(l.exit_code, 0) << l.output;
  const CommandResult k = run_kdem(dir, "lammps in.atoms --out kdem-out", 1);
  ASSERT_EQ(k.exit_code, 0) << k.output;
  const auto frames_l = read_dump(dir / "atoms.dump"), frames_k = read_dump(dir / "kdem-out" / "atoms.dump");
  ASSERT_EQ(frames_l.size(), 5u);
  ASSERT_EQ(frames_k.size(), frames_l.size());
  const std::size_t atoms = frames_l[0].atoms.size();
  EXPECT_GT(atoms, 100u);
  EXPECT_LT(atoms, 900u + 19u) << "delete_atoms overlap deleted nothing";
  EXPECT_EQ(frames_k[0].type, frames_l[0].type);
  EXPECT_EQ(kdem_test::max_relative_difference(frames_k[0], frames_l[0]), 0.0) << "the atoms differ";
  for (std::size_t f = 1; f < frames_l.size(); ++f)
    EXPECT_LT(kdem_test::max_relative_difference(frames_k[f], frames_l[f]), 1e-8)
        << "frame at step " << frames_l[f].step;
}

// examples/lammps/in.hopper at a small size. The two codes start from the same
// atoms (the fill, the overlap deletion, the base) and agree to rounding while
// the fill falls and first piles up: measured, the frames are the same to the bit
// to step 15000, and the largest position difference grows from 7e-16 at step
// 18000 to 2e-11 at 30000, then tenfold every 3000 steps, as a dense granular
// impact amplifies any rounding (LAMMPS against itself with newton on and off
// parts the same way a little later). So the frames are compared to step 30000,
// and after it what chaos leaves comparable: the settle loop ends on its
// threshold in both codes, and the spheres left after the drain are within a few
// (bench/lammps_hopper_stats.py compares W over seeds).
TEST(LammpsRuns, TheExampleHopperRunsAsInLammps) {
  ASSERT_TRUE(have_lammps()) << "lmp (Debian lammps) is needed";
  const fs::path dir = scratch_dir();
  write_text(dir / "in.hopper", read_text(fs::path(KDEM_SOURCE_DIR) / "examples" / "lammps" / "in.hopper"));
  const std::string vars =
      " -var width 14 -var height 20 -var fill 700 -var opening 6 -var drain_steps 40000 -var settle_ke 1e-5"
      " -var dump_every 3000";
  const CommandResult l =
      run_command(std::string("'") + KDEM_LMP + "' -in in.hopper -log none -screen lmp.txt" + vars, dir);
  ASSERT_EQ(l.exit_code, 0) << l.output << read_text(dir / "lmp.txt");
  const CommandResult k = run_kdem(dir, "lammps in.hopper --out kdem-out" + vars + " > kdem.txt", 1);
  ASSERT_EQ(k.exit_code, 0) << k.output << read_text(dir / "kdem.txt");
  const auto frames_l = read_dump(dir / "hopper.dump"),
             frames_k = read_dump(dir / "kdem-out" / "hopper.dump");
  ASSERT_GT(frames_l.size(), 11u);
  ASSERT_GT(frames_k.size(), 11u);
  EXPECT_GT(frames_l[0].atoms.size(), 100u);
  for (std::size_t f = 0; f <= 10; ++f) {
    ASSERT_EQ(frames_k[f].step, frames_l[f].step);
    EXPECT_LT(kdem_test::max_relative_difference(frames_k[f], frames_l[f]), 1e-8)
        << "frame at step " << frames_l[f].step;
  }
  const auto printed_l = marked_lines(read_text(dir / "lmp.txt"));
  const auto printed_k = marked_lines(read_text(dir / "kdem.txt"));
  ASSERT_EQ(printed_l.size(), 2u);
  ASSERT_EQ(printed_k.size(), 2u);
  int settled_l = 0, settled_k = 0, atoms_l = 0, atoms_k = 0, left_l = 0, left_k = 0, at = 0;
  ASSERT_EQ(std::sscanf(printed_l[0].c_str(), "> settled: step %d, %d atoms", &settled_l, &atoms_l), 2);
  ASSERT_EQ(std::sscanf(printed_k[0].c_str(), "> settled: step %d, %d atoms", &settled_k, &atoms_k), 2);
  ASSERT_EQ(std::sscanf(printed_l[1].c_str(), "> drained: step %d, %d atoms", &at, &left_l), 2);
  ASSERT_EQ(std::sscanf(printed_k[1].c_str(), "> drained: step %d, %d atoms", &at, &left_k), 2);
  EXPECT_EQ(atoms_k, atoms_l);
  // The settle step after chaos is a heavy-tailed random variable (a rattler
  // keeps ke above the threshold): measured over 11 seeds, lmp with newton on
  // and with newton off settle up to 100000 steps apart (seed 7919) and once
  // 1,750,000 (seed 303: newton off runs to the loop's cap of 2,000,000, newton
  // on settles at 250,000); kdem against lmp lies inside that spread (-50000 to
  // +170000, seed 303 aside). So the test asks what holds for every seed: the
  // loop ends on the threshold, after its first chunk and before its cap, in
  // both codes.
  EXPECT_GT(settled_k, 10000);
  EXPECT_LT(settled_k, 2000000) << "the settle loop ran to its cap";
  EXPECT_LT(settled_l, 2000000) << "lmp's settle loop ran to its cap: choose another seed";
  EXPECT_LT(left_l, atoms_l) << "nothing drained";
  EXPECT_LE(std::abs(left_k - left_l), 6) << "left " << left_k << ", lmp " << left_l;
}

// clear between simulations, as a loop over a parameter uses it: LAMMPS deletes
// the atoms and the settings but keeps the variables. Two simulations of six
// spheres pushed along a floor by tilted gravity, wall friction 0.02 (they slide) then 0.9 (they roll):
// each simulation's dump and printed kinetic energy as lmp's, and kdem's
// second simulation's files beside the first's, not over them.
TEST(LammpsRuns, ClearStartsANewSimulationAsInLammps) {
  ASSERT_TRUE(have_lammps()) << "lmp (Debian lammps) is needed";
  const fs::path dir = scratch_dir();
  write_text(dir / "in.clear",
             kdem_test::kTwoSimulations +
                 R"LMP(dump d all custom 1000 slide-${mu}.dump id type x y z vx vy vz omegax omegay omegaz
dump_modify d sort id format float %.17g
run 8000
print "> mu ${mu}: ke $(ke:%.12e) at step $(step)"
next mu
jump SELF simulation
)LMP");
  ASSERT_EQ(run_both(dir, "in.clear"), "");
  const auto printed_l = marked_lines(read_text(dir / "lmp.txt"));
  const auto printed_k = marked_lines(read_text(dir / "kdem.txt"));
  ASSERT_EQ(printed_l.size(), 2u);
  ASSERT_EQ(printed_k.size(), 2u);
  std::array<double, 2> ke_l{}, ke_k{};
  for (int s = 0; s < 2; ++s) {
    const char* format = s == 0 ? "> mu 0.02: ke %lf at step 8000" : "> mu 0.9: ke %lf at step 8000";
    ASSERT_EQ(std::sscanf(printed_l[s].c_str(), format, &ke_l[s]), 1) << printed_l[s];
    ASSERT_EQ(std::sscanf(printed_k[s].c_str(), format, &ke_k[s]), 1) << printed_k[s];
    EXPECT_NEAR(ke_k[s], ke_l[s], 1e-8 * ke_l[s]) << printed_k[s];
  }
  EXPECT_GT(ke_l[0], 1.2 * ke_l[1]) << "the floor's friction changes nothing: the test tests nothing";
  for (const char* dump : {"slide-0.02.dump", "slide-0.9.dump"}) {
    const auto frames_l = read_dump(dir / dump), frames_k = read_dump(dir / "kdem-out" / dump);
    ASSERT_EQ(frames_l.size(), 9u) << dump;
    ASSERT_EQ(frames_k.size(), frames_l.size()) << dump;
    for (std::size_t f = 0; f < frames_l.size(); ++f)
      EXPECT_LT(kdem_test::max_relative_difference(frames_k[f], frames_l[f]), 1e-8)
          << dump << " at step " << frames_l[f].step;
  }
  for (const char* file : {"summary.json", "summary-2.json", "atoms.data", "atoms-2.data"})
    EXPECT_TRUE(fs::exists(dir / "kdem-out" / file)) << file;
  EXPECT_NE(read_text(dir / "kdem-out" / "summary-2.json").find("\"steps\": 8000"), std::string::npos);
}

// kdem lammps on a script it must refuse (in DIR/in.bad): exit 2, its message.
std::string refusal(const fs::path& dir, const std::string& script) {
  write_text(dir / "in.bad", script);
  fs::remove_all(dir / "bad-out");
  const CommandResult r = run_kdem(dir, "lammps in.bad --out bad-out", 1);
  EXPECT_EQ(r.exit_code, 2) << r.output;
  return r.output;
}

// A quasi-2D box of two atom types, the head of the scripts below.
const std::string kTwoTypeBox = R"LMP(units lj
atom_style sphere
boundary f f f
comm_modify vel yes
region box block 0 10.05 -5 20 0 1.2 units box
create_box 2 box
)LMP";

// gran/hertz/history and nve/sphere at dt 1e-4, for the scripts below.
const std::string kContactLaw = R"LMP(pair_style gran/hertz/history 200000 NULL 2000 NULL 0.5 0
pair_coeff * *
timestep 0.0001
fix integ all nve/sphere
)LMP";

// The thermo table and printed lines of a script's own lines: "Step ..." heads,
// rows, "> " prints.
std::vector<std::string> table_and_prints(const std::string& text) {
  std::vector<std::string> kept;
  for (const std::string& line : lines_of(text)) {
    std::istringstream words(line);
    bool row = line.rfind(' ', 0) == 0;  // a row: numbers only, right-aligned
    int count = 0;
    for (std::string word; row && words >> word; ++count) {
      char* end = nullptr;
      std::strtod(word.c_str(), &end);
      row = *end == '\0';
    }
    row = row && count > 0;
    if (row || line.rfind("Step ", 0) == 0 || line.rfind("> ", 0) == 0) kept.push_back(line);
  }
  return kept;
}

// compute ke and erotate/sphere (of all and of a group), count() and mass() of a
// group and of a group in a region, v_NAME and c_ID thermo columns, per atom with
// norm yes and summed with norm no or in a formula (and per atom again after a
// thermo_style, which sets thermo_modify's options back to their defaults, as
// LAMMPS'): four spheres land on a floor pushed sideways, so they slide and
// start to spin; lmp's table and prints, line for line and digit for digit.
TEST(LammpsRuns, ComputesAndGroupFunctionsAreLammps) {
  ASSERT_TRUE(have_lammps()) << "lmp (Debian lammps) is needed";
  const fs::path dir = scratch_dir();
  write_text(dir / "in.computes", kTwoTypeBox + R"LMP(create_atoms 1 single 1 1 0.6 units box
create_atoms 1 single 3 1 0.6 units box
create_atoms 2 single 5 1 0.6 units box
create_atoms 2 single 7 0.5 0.6 units box
group two type 2
region low block INF INF INF 0.8 INF INF units box
)LMP" + kContactLaw + R"LMP(fix grav all gravity 1 vector 0.3 -1 0
fix floor all wall/gran hertz/history 200000 NULL 2000 NULL 0.5 0 yplane 0 NULL
compute k all ke
compute r all erotate/sphere
compute k2 two ke
compute r2 two erotate/sphere
variable n equal count(all)
variable n2 equal count(two,low)
variable kk equal c_k
thermo_style custom step atoms ke c_k c_r c_k2 c_r2 v_n v_n2 v_kk
thermo 2000
run 6000
print "> $(c_k:%.15g) $(c_r:%.15g) $(c_k2:%.15g) $(c_r2:%.15g) $(ke:%.15g) $(count(all)) $(count(two,low)) $(mass(two):%.15g) $(mass(all,low):%.15g)"
uncompute r2
thermo_style custom step atoms ke c_k c_r c_k2
thermo_modify norm no
run 0
thermo_style custom step atoms ke c_k
run 0
)LMP");
  ASSERT_EQ(run_both(dir, "in.computes"), "");
  const auto lines_l = table_and_prints(read_text(dir / "lmp.txt"));
  ASSERT_EQ(lines_l.size(), 10u) << read_text(dir / "lmp.txt");
  EXPECT_EQ(table_and_prints(read_text(dir / "kdem.txt")), lines_l);
  // The spheres spin and a group's energy is its own: the columns differ.
  EXPECT_NE(lines_l[2].find("0.0079694687 0.0079694687 3.9147599e-05 0.0027334809"), std::string::npos)
      << lines_l[2];

  const std::string head =
      read_text(dir / "in.computes").substr(0, read_text(dir / "in.computes").find("compute k all"));
  const auto error_of = [&](const std::string& tail) {
    const std::string out = refusal(dir, head + tail);
    EXPECT_FALSE(fs::exists(dir / "bad-out")) << "the refused script ran";
    return out;
  };
  std::string out = error_of("compute t all temp\nrun 10\n");
  EXPECT_NE(
      out.find(
          "in.bad:19: compute t all temp: compute style temp is not one kdem computes (ke, erotate/sphere)"),
      std::string::npos)
      << out;
  out = error_of("thermo_style custom step c_missing\nrun 10\n");
  EXPECT_NE(out.find("in.bad:20: run 10: thermo_style column c_missing: no compute missing"),
            std::string::npos)
      << out;
  out = error_of("run 10\nprint \"$(count(three))\"\n");
  EXPECT_NE(out.find("in.bad:20: count(three): no group three"), std::string::npos) << out;
  out = error_of("thermo_style custom step v_none\nrun 10\n");
  EXPECT_NE(out.find("in.bad:20: run 10: thermo_style column v_none: no equal-style variable none"),
            std::string::npos)
      << out;
}

// The largest difference between two data files' atoms (matched by id): type,
// mass, position, velocity, spin; infinity if the ids differ.
double data_difference(const fs::path& a, const fs::path& b) {
  const kdem::HostParticles p = kdem::read_lammps_data(a.string()), q = kdem::read_lammps_data(b.string());
  if (p.size() != q.size()) return INFINITY;
  std::map<std::int64_t, std::size_t> at;
  for (std::size_t j = 0; j < q.size(); ++j) at[q.id[j]] = j;
  double worst = 0.0;
  for (std::size_t i = 0; i < p.size(); ++i) {
    const auto it = at.find(p.id[i]);
    if (it == at.end() || p.type[i] != q.type[it->second]) return INFINITY;
    const std::size_t j = it->second;
    worst = std::max(worst, std::abs(p.mass[i] - q.mass[j]));
    for (int d = 0; d < 3; ++d)
      worst = std::max({worst, std::abs(p.x[i][d] - q.x[j][d]), std::abs(p.v[i][d] - q.v[j][d]),
                        std::abs(p.omega[i][d] - q.omega[j][d])});
  }
  return worst;
}

// velocity set (NULL components, sum yes, units box) and zero linear on a group
// of heavier spheres, write_data before and after the runs, undump between
// them: the data files are lmp's (the velocities, after zero linear's momentum
// sums, and the masses of set density to the bit), and no frame follows the undump.
TEST(LammpsRuns, VelocityWriteDataAndUndumpAreLammps) {
  ASSERT_TRUE(have_lammps()) << "lmp (Debian lammps) is needed";
  const fs::path dir = scratch_dir();
  write_text(dir / "in.velocity", kTwoTypeBox + R"LMP(variable k loop 8
label atoms
create_atoms $(1+(v_k>4)) single $(0.5+(v_k-1)*1.2) 3 0.6 units box
next k
jump SELF atoms
set type 2 density 2.5
group two type 2
)LMP" + kContactLaw + R"LMP(fix grav all gravity 1 vector 0 -1 0
fix floor all wall/gran hertz/history 200000 NULL 2000 NULL 0.5 0 yplane 0 NULL
fix faces all wall/gran hertz/history 200000 NULL 2000 NULL 0.3 0 zplane 0 1.2
velocity all set 0.7 NULL NULL
velocity two set 1 2 NULL sum yes units box
velocity all zero linear
write_data start.data nocoeff
dump d all custom 1000 velocity.dump id type x y z vx vy vz omegax omegay omegaz
dump_modify d sort id format float %.17g
run 5000
undump d
run 2000
write_data end.data nocoeff
)LMP");
  const CommandResult l =
      run_command(std::string("'") + KDEM_LMP + "' -in in.velocity -log none -screen none", dir);
  ASSERT_EQ(l.exit_code, 0) << l.output;
  const CommandResult k = run_kdem(dir, "lammps in.velocity --out kdem-out", 1);
  ASSERT_EQ(k.exit_code, 0) << k.output;
  EXPECT_EQ(data_difference(dir / "start.data", dir / "kdem-out" / "start.data"), 0.0);
  EXPECT_LT(data_difference(dir / "end.data", dir / "kdem-out" / "end.data"), 1e-10);
  // The set velocities are there: zero linear left the two groups moving apart.
  const kdem::HostParticles start = kdem::read_lammps_data((dir / "start.data").string());
  EXPECT_LT(start.v[0][0], -0.1);
  EXPECT_GT(start.v[7][1], 0.1);
  const auto frames_l = read_dump(dir / "velocity.dump"),
             frames_k = read_dump(dir / "kdem-out" / "velocity.dump");
  ASSERT_EQ(frames_l.size(), 6u);
  ASSERT_EQ(frames_k.size(), frames_l.size());
  EXPECT_EQ(frames_k.back().step, 5000);

  const std::string head =
      read_text(dir / "in.velocity").substr(0, read_text(dir / "in.velocity").find("velocity all"));
  const auto error_of = [&](const std::string& tail) { return refusal(dir, head + tail); };
  std::string out = error_of("velocity all scale 1.0\nrun 10\n");
  EXPECT_NE(out.find("in.bad:21: velocity all scale 1.0: velocity style scale is not one kdem runs"),
            std::string::npos)
      << out;
  out = error_of("run 10\nvelocity all set 0 0 0\nrun 10\n");
  EXPECT_NE(out.find("in.bad:22: velocity all set 0 0 0: after the first run"), std::string::npos) << out;
  out = error_of("dump e all custom 10 e.dump id type x\ndump e all custom 10 f.dump id x\nrun 10\n");
  EXPECT_NE(out.find("in.bad:22: dump e all custom 10 f.dump id x: dump e exists"), std::string::npos) << out;
  out = error_of("dump e all custom 10 e.dump id type x\ndump f all custom 10 e.dump id x\nrun 10\n");
  EXPECT_NE(out.find("dump e writes e.dump already"), std::string::npos) << out;
  out = error_of("dump e all custom 10 e.dump id type xu\nrun 10\n");
  EXPECT_NE(out.find("dump column 'xu' is not one kdem writes"), std::string::npos) << out;
  out = error_of("dump e all custom 10 e.dump id x\ndump_modify e format line \"%d %g\"\nrun 10\n");
  EXPECT_NE(out.find("kdem takes dump_modify ID sort id|off, format float FMT"), std::string::npos) << out;
  out = error_of("undump nothing\nrun 10\n");
  EXPECT_NE(out.find("in.bad:21: undump nothing: no dump nothing"), std::string::npos) << out;
  out = error_of("run 10\nwrite_data x.data pair ii\n");
  EXPECT_NE(out.find("in.bad:22: write_data keyword 'pair' is not one kdem reads"), std::string::npos) << out;
  EXPECT_FALSE(fs::exists(dir / "bad-out")) << "the refused script ran";
}

// Groups of regions, and atoms made after a group: a LAMMPS group holds the
// atoms there when it is made. A floor row (type 1) is grouped by a region and
// frozen, a row of type 2 is grouped by type; two spheres made after that join
// neither; a region over the left half then splits type 2 (and takes the late
// type-1 sphere), and set, velocity, computes and count() and mass() (before the
// run too) act on each group as lmp's do. The dumps print LAMMPS' types, and
// every row, print and data file is lmp's.
TEST(LammpsRuns, GroupsOfRegionsHoldTheAtomsThereWhenMadeAsInLammps) {
  ASSERT_TRUE(have_lammps()) << "lmp (Debian lammps) is needed";
  const fs::path dir = scratch_dir();
  write_text(dir / "in.groups", kTwoTypeBox + R"LMP(variable k loop 8
label rows
create_atoms 1 single $(0.5+(v_k-1)*1.0) 0.5 0.6 units box
create_atoms 2 single $(0.5+(v_k-1)*1.05) 1.55 0.6 units box
next k
jump SELF rows
region bottom block INF INF INF 1.0 INF INF units box
group base region bottom
group twos type 2
dump early twos custom 3000 early.dump id type x y
dump_modify early sort id
create_atoms 1 single 3.0 2.65 0.6 units box
create_atoms 2 single 5.0 2.65 0.6 units box
region left block INF 4.0 1.0 INF INF INF units box
group leftside region left
region above block INF INF 1.0 INF INF INF units box
group upper region above
print "> before the run: base $(count(base)) upper $(count(upper)) in left $(count(all,left)) mass $(mass(twos):%.15g)"
set group leftside density 2.0
print "> set: mass $(mass(leftside):%.15g) $(mass(all):%.15g) $(mass(upper,left):%.15g)"
velocity twos set 0.5 0 0
velocity leftside set NULL 0.3 NULL sum yes
pair_style gran/hertz/history 200000 NULL 2000 NULL 0.5 0
pair_coeff * *
timestep 0.0001
fix frz base freeze
fix integ upper nve/sphere
neigh_modify delay 0 every 1 check yes exclude group base base
fix grav all gravity 1 vector 0 -1 0
fix sides all wall/gran hertz/history 200000 NULL 2000 NULL 0.3 0 xplane 0 10.05
fix faces all wall/gran hertz/history 200000 NULL 2000 NULL 0.3 0 zplane 0 1.2
compute kel leftside ke
compute ket twos ke
compute keu upper ke
thermo 1000
thermo_style custom step atoms ke c_kel c_ket c_keu
thermo_modify format float %.15g
write_data start.data nocoeff
dump d all custom 1000 groups.dump id type x y z vx vy vz omegax omegay omegaz
dump_modify d sort id format float %.17g
dump lean all custom 3000 lean.dump id type x y diameter
dump_modify lean sort id
dump raw base custom 9000 raw.dump id x
run 9000
print "> count base $(count(base)) twos $(count(twos)) leftside $(count(leftside)) upper $(count(upper))"
print "> mass leftside $(mass(leftside):%.15g) twos $(mass(twos):%.15g)"
write_data end.data nocoeff
dump late upper custom 500 late.dump id x y vx radius mass
dump_modify late sort id format float %.10f
undump d
run 1000
)LMP");
  ASSERT_EQ(run_both(dir, "in.groups"), "");
  EXPECT_EQ(data_difference(dir / "start.data", dir / "kdem-out" / "start.data"), 0.0);
  EXPECT_LT(data_difference(dir / "end.data", dir / "kdem-out" / "end.data"), 1e-8);
  const auto printed_l = marked_lines(read_text(dir / "lmp.txt"));
  ASSERT_EQ(printed_l.size(), 4u);
  EXPECT_EQ(printed_l[0], "> before the run: base 8 upper 10 in left 5 mass 4.18879020478639");
  EXPECT_EQ(printed_l[2], "> count base 8 twos 8 leftside 5 upper 10");
  EXPECT_EQ(marked_lines(read_text(dir / "kdem.txt")), printed_l);
  // Every thermo row: the groups' energies (15 digits) are lmp's.
  const auto rows_l = table_and_prints(read_text(dir / "lmp.txt"));
  const auto rows_k = table_and_prints(read_text(dir / "kdem.txt"));
  ASSERT_EQ(rows_k.size(), rows_l.size());
  ASSERT_GE(rows_l.size(), 11u);
  for (std::size_t i = 0; i < rows_l.size(); ++i) {
    std::istringstream a(rows_l[i]), b(rows_k[i]);
    for (std::string x, y; a >> x && b >> y;) {
      char *ex = nullptr, *ey = nullptr;
      const double vx = std::strtod(x.c_str(), &ex), vy = std::strtod(y.c_str(), &ey);
      if (*ex || *ey)
        EXPECT_EQ(x, y) << rows_l[i];
      else
        EXPECT_NEAR(vy, vx, 1e-9 * std::max(1.0, std::fabs(vx))) << rows_l[i] << " | " << rows_k[i];
    }
  }
  // The dumps: LAMMPS' types (not kdem's split ones), the base frozen.
  const auto frames_l = read_dump(dir / "groups.dump"),
             frames_k = read_dump(dir / "kdem-out" / "groups.dump");
  ASSERT_EQ(frames_l.size(), 10u);
  ASSERT_EQ(frames_k.size(), frames_l.size());
  for (std::size_t f = 0; f < frames_l.size(); ++f) {
    EXPECT_LT(kdem_test::max_relative_difference(frames_k[f], frames_l[f]), 1e-8)
        << "step " << frames_l[f].step;
    EXPECT_EQ(frames_k[f].type, frames_l[f].type) << "step " << frames_l[f].step;
  }
  for (std::int64_t id = 1; id <= 16; id += 2)  // the floor row (odd ids) has not moved
    EXPECT_EQ(frames_k.back().atoms.at(id), frames_k.front().atoms.at(id)) << "atom " << id;
  // Three more dumps, LAMMPS' text byte for byte: one in LAMMPS' default %g, one
  // of a group made between runs, with format float (and the first undumped), and
  // one of a group whose type a later group splits (and made atoms leave out).
  for (const char* file : {"lean.dump", "late.dump", "early.dump"}) {
    ASSERT_TRUE(fs::exists(dir / file)) << file;
    EXPECT_EQ(read_text(dir / "kdem-out" / file), read_text(dir / file)) << file;
  }
  EXPECT_EQ(read_dump(dir / "kdem-out" / "groups.dump").size(), 10u) << "frames after its undump";
  const std::string screen = read_text(dir / "kdem.txt");
  EXPECT_EQ(screen.find("dump lean: kdem writes"), std::string::npos) << "dump lean is sorted: no note";
  EXPECT_NE(screen.find("in.groups:49: dump raw: kdem writes its rows sorted by id"), std::string::npos)
      << screen;
  const std::string data_k = read_text(dir / "kdem-out" / "start.data");
  EXPECT_NE(data_k.find("2 atom types"), std::string::npos) << data_k.substr(0, 200);

  const std::string head =
      read_text(dir / "in.groups").substr(0, read_text(dir / "in.groups").find("region bottom"));
  std::string out =
      refusal(dir, head + "region none block INF INF 15 INF INF INF units box\ngroup g region none\n");
  EXPECT_NE(out.find("group g region none: group g: no atom is inside region none"), std::string::npos)
      << out;
  out = refusal(dir, head + "group g type 3\n");
  EXPECT_NE(out.find("group g type 3: type 3 is not one of the box's"), std::string::npos) << out;
  out = refusal(dir, head + "group g region nowhere\n");
  EXPECT_NE(out.find("group g region nowhere"), std::string::npos) << out;
  // What LAMMPS would move and kdem would not: a frozen group integrated, with
  // gravity after the freeze (it falls in lmp); gravity on part of the moving atoms.
  const std::string script = read_text(dir / "in.groups");
  std::string bad = script;
  bad.replace(bad.find("fix integ upper"), 15, "fix integ all  ");
  out = refusal(dir, bad);
  EXPECT_NE(out.find("fix grav comes after the freeze of atom type 1 (some of its atoms: kdem type 1"),
            std::string::npos)
      << out;
  bad = script;  // LAMMPS would leave out the moving atoms' contacts with each other
  bad.replace(bad.find("exclude group base base"), 23, "exclude group twos twos");
  out = refusal(dir, bad);
  EXPECT_NE(out.find("neigh_modify exclude group twos twos holds atom type 2"), std::string::npos) << out;
  bad = script;
  bad.replace(bad.find("fix grav all"), 12, "fix grav twos");
  out = refusal(dir, bad);
  EXPECT_NE(out.find("fix grav leaves out atom type 1 (some of its atoms: kdem type 3"), std::string::npos)
      << out;
}

// velocity create, as LAMMPS' velocity.cpp: uniform draws of every atom by id
// (loop all, the default) over sqrt(m), the momentum zeroed, scaled to T by a
// compute temp of 3N - 3 degrees of freedom; gaussian draws of a group's atoms
// in order after 100 warm-up draws (loop local) added to the velocities there
// (sum yes, mom no). Each data file written after one is lmp's to the bit.
TEST(LammpsRuns, VelocityCreateIsLammpsToTheBit) {
  ASSERT_TRUE(have_lammps()) << "lmp (Debian lammps) is needed";
  const fs::path dir = scratch_dir();
  const std::string atoms = kTwoTypeBox + R"LMP(variable k loop 12
label atoms
create_atoms $(1+(v_k>6)) single $(0.5+((v_k-1)%6)*1.2) $(3+1.5*(v_k>6)) 0.6 units box
next k
jump SELF atoms
set type 2 density 2.5
group two type 2
)LMP";
  write_text(dir / "in.create", atoms + kContactLaw + R"LMP(fix grav all gravity 1 vector 0 -1 0
fix floor all wall/gran hertz/history 200000 NULL 2000 NULL 0.5 0 yplane 0 NULL
fix faces all wall/gran hertz/history 200000 NULL 2000 NULL 0.3 0 zplane 0 1.2
fix sides all wall/gran hertz/history 200000 NULL 2000 NULL 0.3 0 xplane 0 10.05
velocity all create 0.5 4928
write_data a.data nocoeff
velocity two create 0.2 111 dist gaussian loop local mom no sum yes
write_data b.data nocoeff
velocity all create 0.7 99 loop geom
write_data g1.data nocoeff
velocity two create 0.3 12345 dist gaussian loop geom mom no
write_data g2.data nocoeff
velocity all create 0.9 555 dist gaussian rot yes
write_data r1.data nocoeff
velocity two set 0.3 -0.2 0.1 sum yes
velocity all zero angular
write_data r2.data nocoeff
velocity all create 1.5 77 dist gaussian rot no units box
write_data c.data nocoeff
thermo_style custom step ke
thermo_modify format float %.15g
run 0
print "> ke $(ke:%.15g)"
run 3000
write_data d.data nocoeff
)LMP");
  ASSERT_EQ(run_both(dir, "in.create"), "");
  for (const char* file : {"a.data", "b.data", "g1.data", "g2.data", "r1.data", "r2.data", "c.data"})
    EXPECT_EQ(data_difference(dir / file, dir / "kdem-out" / file), 0.0) << file;
  EXPECT_LT(data_difference(dir / "d.data", dir / "kdem-out" / "d.data"), 1e-10);
  const auto printed = marked_lines(read_text(dir / "lmp.txt"));
  ASSERT_EQ(printed.size(), 1u);
  EXPECT_EQ(marked_lines(read_text(dir / "kdem.txt")), printed);
  // The temperature is the one asked for: ke per atom (lj norm) is (3N - 3) T / 2N,
  // 33 x 1.5 / 24 for the last create's 12 atoms at T = 1.5.
  EXPECT_EQ(printed[0], "> ke 2.0625");
  const kdem::HostParticles b = kdem::read_lammps_data((dir / "kdem-out" / "b.data").string());
  const kdem::HostParticles a = kdem::read_lammps_data((dir / "kdem-out" / "a.data").string());
  EXPECT_EQ(a.v[0], b.v[0]) << "sum yes on group two changed atom 1 (type 1)";
  EXPECT_NE(a.v[11], b.v[11]) << "group two got no velocities";

  std::string out = refusal(dir, atoms + "velocity all create 1.0 4928 temp t\nrun 10\n");
  EXPECT_NE(out.find("(no temp or bias)"), std::string::npos) << out;
  // Group two is a row of atoms: its inertia tensor is singular, where LAMMPS
  // turns to an eigen-decomposition.
  out =
      refusal(dir, atoms + "velocity two set 0 1 0\nvelocity two zero angular\n" + kContactLaw + "run 10\n");
  EXPECT_NE(out.find("velocity zero angular / rot yes: the group's inertia tensor has determinant"),
            std::string::npos)
      << out;
  out = refusal(dir, atoms + "velocity all set 1 0 0\ncreate_atoms 1 single 9 9 0.6 units box\nrun 10\n");
  EXPECT_NE(out.find("it comes after a velocity command"), std::string::npos) << out;
  out = refusal(dir, kTwoTypeBox + "create_atoms 1 single 1 1 0.6 units box\nvelocity all create 1.0 5\n" +
                         kContactLaw + "run 10\n");
  EXPECT_NE(out.find("velocity create: the group has 1 atom(s)"), std::string::npos) << out;
}

// create_atoms' keywords: units lattice (the default; LAMMPS' default lattice
// none 1.0 makes it box units), and var with set x|y|z, which keeps a random
// trial only where an equal-style formula of internal variables set to its
// coordinates is non-zero (a disc here; single atoms are not tested, as in
// LAMMPS), the internal variables keeping the last trial's. The data file and
// the printed values are lmp's to the bit.
TEST(LammpsRuns, CreateAtomsVarSetAndUnitsAreLammps) {
  ASSERT_TRUE(have_lammps()) << "lmp (Debian lammps) is needed";
  const fs::path dir = scratch_dir();
  const std::string head = kTwoTypeBox + R"LMP(variable xx internal 0.0
variable yy internal 0.0
variable below equal "v_xx < v_yy"
)LMP";
  write_text(dir / "in.create", head + R"LMP(create_atoms 1 single 1 2 0.6
create_atoms 1 single 3 2 0.6 units lattice var below set x xx set y yy
print "> ${xx} ${yy}"
create_atoms 2 random 20 4321 NULL var below set x xx set y yy
print "> ${xx} ${yy}"
variable disc equal "(v_xx-5)^2+(v_yy-7)^2 < 9"
region top block INF INF 5 INF INF INF units box
create_atoms 2 random 25 99 top var disc set y yy set x xx units box
print "> ${xx} ${yy}"
)LMP" + kContactLaw + "write_data a.data nocoeff\n");
  ASSERT_EQ(run_both(dir, "in.create"), "");
  EXPECT_EQ(data_difference(dir / "a.data", dir / "kdem-out" / "a.data"), 0.0);
  const auto printed = marked_lines(read_text(dir / "lmp.txt"));
  ASSERT_EQ(printed.size(), 3u);
  EXPECT_EQ(printed[0], "> 0 0") << "a single atom is not tested";
  EXPECT_EQ(marked_lines(read_text(dir / "kdem.txt")), printed);
  const kdem::HostParticles a = kdem::read_lammps_data((dir / "kdem-out" / "a.data").string());
  ASSERT_EQ(a.size(), 47u);
  for (std::size_t i = 2; i < 22; ++i) EXPECT_LT(a.x[i][0], a.x[i][1]) << i;
  for (std::size_t i = 22; i < 47; ++i)
    EXPECT_LT(std::pow(a.x[i][0] - 5, 2) + std::pow(a.x[i][1] - 7, 2), 9.0) << i;

  std::string out =
      refusal(dir, head + "create_atoms 1 random 5 7 NULL var below\n" + kContactLaw + "run 1\n");
  EXPECT_NE(out.find("var and set come together"), std::string::npos) << out;
  out =
      refusal(dir, head + "create_atoms 1 random 5 7 NULL var below set x below\n" + kContactLaw + "run 1\n");
  EXPECT_NE(out.find("below is not an internal-style variable"), std::string::npos) << out;
  out = refusal(dir, head + "create_atoms 1 random 5 7 NULL var xx set x xx\n" + kContactLaw + "run 1\n");
  EXPECT_NE(out.find("xx is not an equal-style variable"), std::string::npos) << out;
  out = refusal(dir, head + "create_atoms 1 random 5 7 NULL overlap 1.0\n" + kContactLaw + "run 1\n");
  EXPECT_NE(out.find("create_atoms keyword 'overlap 1.0' is not one kdem reads"), std::string::npos) << out;
  out = refusal(dir, head + "variable zz internal 1.0.0\n");
  EXPECT_NE(out.find("internal: '1.0.0' is not a number"), std::string::npos) << out;
}

// lmp -partition 2x1: the script once per partition, each with its world
// variable's value (a wall friction here: the row slides, then rolls) and
// `partition yes|no N` commands; kdem runs them one after another, partition K
// in OUT/partition-K with LAMMPS' log.lammps.K and screen.K. Each partition's
// prints, thermo rows and dump are lmp's (the rows and frames to the parity
// tolerance). A resume runs only the partitions not done.
TEST(LammpsRuns, PartitionsRunTheScriptOncePerWorldAsInLammps) {
  ASSERT_TRUE(have_lammps()) << "lmp (Debian lammps) is needed";
  if (std::string(KDEM_MPIEXEC).empty())
    GTEST_SKIP() << "no MPI launcher for lmp -partition (kdem built without MPI)";
  const fs::path dir = scratch_dir();
  const std::string script = kTwoTypeBox + R"LMP(variable mu world 0.02 0.9
variable k loop 6
label row
create_atoms 1 single $(0.5+(v_k-1)*1.2) 0.5 0.6 units box
next k
jump SELF row
)LMP" + kContactLaw + R"LMP(fix grav all gravity 1 vector 0.5 -1 0
fix floor all wall/gran hertz/history 200000 NULL 2000 NULL ${mu} 0 yplane 0 NULL
fix faces all wall/gran hertz/history 200000 NULL 2000 NULL 0.3 0 zplane 0 1.2
partition yes 2 print "> the second partition, mu ${mu}"
partition no 2* print "> not the second, mu ${mu}"
thermo 500
thermo_style custom step atoms ke time
dump d all custom 1000 dump.${mu} id type x y z vx vy vz omegax omegay omegaz
dump_modify d sort id
run 3000
print "> ke $(ke:%.12g) mu ${mu}"
)LMP";
  write_text(dir / "in.world", script);
  const CommandResult l = run_command(std::string("OMP_NUM_THREADS=1 '") + KDEM_MPIEXEC +
                                          "' --allow-run-as-root --oversubscribe -np 2 '" + KDEM_LMP +
                                          "' -partition 2x1 -in in.world",
                                      dir);
  ASSERT_EQ(l.exit_code, 0) << l.output;
  const CommandResult k = run_kdem(dir, "lammps in.world -partition 2x1 --out kdem-out", 1);
  ASSERT_EQ(k.exit_code, 0) << k.output;
  const std::array<std::string, 2> mu = {"0.02", "0.9"};
  std::array<std::string, 2> kdem_dumps;
  for (int p = 0; p < 2; ++p) {
    const std::string n = std::to_string(p);
    const fs::path out = dir / "kdem-out" / ("partition-" + n);
    const std::string log_l = read_text(dir / ("log.lammps." + n)),
                      log_k = read_text(out / ("log.lammps." + n));
    const auto printed = marked_lines(log_l);
    ASSERT_EQ(printed.size(), 2u) << log_l;
    EXPECT_EQ(printed[0], p == 1 ? "> the second partition, mu 0.9" : "> not the second, mu 0.02");
    EXPECT_EQ(marked_lines(log_k), printed) << "partition " << p;
    EXPECT_EQ(marked_lines(read_text(out / ("screen." + n))), marked_lines(read_text(dir / ("screen." + n))));
    int heads_l = 0, heads_k = 0;
    const auto rows_l = thermo_rows(log_l, heads_l), rows_k = thermo_rows(log_k, heads_k);
    ASSERT_EQ(rows_l.size(), 7u);
    ASSERT_EQ(rows_k.size(), rows_l.size());
    for (std::size_t r = 0; r < rows_l.size(); ++r)
      EXPECT_NEAR(rows_k[r][2], rows_l[r][2], 1e-7 * std::abs(rows_l[r][2]) + 1e-15) << "partition " << p;
    const auto frames_l = read_dump(dir / ("dump." + mu[p])), frames_k = read_dump(out / ("dump." + mu[p]));
    ASSERT_EQ(frames_l.size(), 4u);
    ASSERT_EQ(frames_k.size(), frames_l.size());
    for (std::size_t f = 0; f < frames_l.size(); ++f)
      EXPECT_LT(kdem_test::max_relative_difference(frames_k[f], frames_l[f]), 1e-8) << "partition " << p;
    kdem_dumps[p] = read_text(out / ("dump." + mu[p]));
  }
  EXPECT_NE(kdem_dumps[0], kdem_dumps[1]) << "both partitions ran one wall friction";

  // Partition 1 lost: the resume runs it alone, to the same bytes.
  fs::remove_all(dir / "kdem-out" / "partition-1");
  json record = json::parse(read_text(dir / "kdem-out" / "partitions.json"));
  record["done"] = json::array({0});
  write_text(dir / "kdem-out" / "partitions.json", record.dump());
  const fs::path dump0 = dir / "kdem-out" / "partition-0" / "dump.0.02";
  const auto stamp0 = fs::last_write_time(dump0);
  const CommandResult again = run_kdem(dir, "lammps --resume kdem-out", 1);
  ASSERT_EQ(again.exit_code, 0) << again.output;
  EXPECT_EQ(again.output.find("partition 0 ("), std::string::npos) << again.output;
  EXPECT_EQ(read_text(dir / "kdem-out" / "partition-1" / "dump.0.9"), kdem_dumps[1]);
  EXPECT_EQ(fs::last_write_time(dump0), stamp0);

  const std::string body = script.substr(script.find("variable k loop"));
  std::string out = refusal(dir, kTwoTypeBox + "variable mu world 0.1 0.2 0.3\n" + body);
  EXPECT_NE(out.find("world has 3 value(s), one for each of the 1 partition(s)"), std::string::npos) << out;
  write_text(dir / "in.bad", kTwoTypeBox + "variable a universe 1 2 3\n" + body);
  const CommandResult universe = run_kdem(dir, "lammps in.bad -partition 2x1 --out bad-out", 1);
  EXPECT_EQ(universe.exit_code, 2);
  EXPECT_NE(universe.output.find("universe over 2 partitions"), std::string::npos) << universe.output;
  const CommandResult bad = run_kdem(dir, "lammps in.world -partition 0x1 --out bad-out", 1);
  EXPECT_EQ(bad.exit_code, 2);
  EXPECT_NE(bad.output.find("-partition 0x1: lmp's partitions are MxP"), std::string::npos) << bad.output;
  const CommandResult scene = run_kdem(dir, "lammps in.world -partition 2x1 --to-scene", 1);
  EXPECT_EQ(scene.exit_code, 2);
  EXPECT_NE(scene.output.find("--to-scene maps one simulation"), std::string::npos) << scene.output;
}

// kdem's outlet removes every mobile atom below it and keeps frozen ones;
// LAMMPS' evaporate deletes at most N a step of its group's atoms, frozen ones
// too. Where the two would differ kdem refuses the script (exit 2, before a
// step where the dry pass sees it) or stops the run (exit 3, at the step).
TEST(LammpsRuns, TheOutletIsRefusedWhereItWouldNotDeleteWhatEvaporateDoes) {
  const fs::path dir = scratch_dir();
  // Two falling atoms side by side, of types 1 and 2, cross y = -2 in one step.
  const std::string atoms = kTwoTypeBox +
                            "create_atoms 1 single 2 1 0.6 units box\n"
                            "create_atoms 2 single 6 1 0.6 units box\n";
  const std::string head = atoms + kContactLaw +
                           "fix grav all gravity 1 vector 0 -1 0\n"
                           "group one type 1\n"
                           "velocity all set 0 -10 0\n"
                           "region out block INF INF INF -2 INF INF units box\n";
  std::string out = refusal(dir, head + "fix evap one evaporate 1 100 out 7\nrun 4000\n");
  EXPECT_NE(out.find("in.bad:18: run 4000: fix evap (in.bad:17) leaves out atom type 2, which moves: kdem's "
                     "outlet removes every moving atom below y = -2"),
            std::string::npos)
      << out;
  EXPECT_FALSE(fs::exists(dir / "bad-out")) << "the refused script ran";
  out = refusal(dir, head + "run 10\nfix evap one evaporate 1 100 out 7\nrun 4000\n");
  EXPECT_NE(out.find("in.bad:18: fix evap: fix evap (in.bad:18) leaves out atom type 2"), std::string::npos)
      << out;
  // A frozen atom below the outlet: LAMMPS' evaporate of group all deletes it.
  const std::string frozen = kTwoTypeBox +
                             "create_atoms 1 single 2 1 0.6 units box\n"
                             "create_atoms 2 single 6 -3 0.6 units box\n" +
                             kContactLaw +
                             "fix grav all gravity 1 vector 0 -1 0\n"
                             "group two type 2\n"
                             "fix hold two freeze\n"
                             "region out block INF INF INF -2 INF INF units box\n";
  out = refusal(dir, frozen + "fix evap all evaporate 1 100 out 7\nrun 100\n");
  EXPECT_NE(
      out.find("in.bad:18: run 100: fix evap (in.bad:17) holds frozen atoms of atom type 2 below y = -2"),
      std::string::npos)
      << out;
  // Leaving the frozen atom out of the group, the script runs: both codes keep it.
  write_text(dir / "in.ok", frozen + "group one type 1\nfix evap one evaporate 1 100 out 7\nrun 100\n");
  CommandResult ok = run_kdem(dir, "lammps in.ok --out ok-out", 1);
  EXPECT_EQ(ok.exit_code, 0) << ok.output;

  // N = 1 while both atoms enter in one step: LAMMPS deletes one of them, kdem
  // would take both, so the run stops at that step.
  write_text(dir / "in.most", head + "fix evap all evaporate 1 1 out 7\nrun 4000\n");
  const CommandResult most = run_kdem(dir, "lammps in.most --out most-out", 1);
  EXPECT_EQ(most.exit_code, 3) << most.output;
  EXPECT_NE(
      most.output.find("fix evap (in.most:17): 2 atoms entered its region at step 2957, more than its N = 1"),
      std::string::npos)
      << most.output;
  EXPECT_NE(read_text(dir / "most-out" / "summary.json").find("\"failed\""), std::string::npos);
  write_text(dir / "in.lmp", head +
                                 "fix evap all evaporate 1 1 out 7\nthermo_modify lost ignore\nrun 2957\n" +
                                 "print \"> left $(atoms)\"\nrun 1\nprint \"> left $(atoms)\"\n");
  const CommandResult lmp = run_command(std::string("'") + KDEM_LMP + "' -in in.lmp -log none", dir);
  EXPECT_NE(lmp.output.find("> left 1\n"), std::string::npos) << "LAMMPS deletes one at step 2957\n"
                                                              << lmp.output;
  EXPECT_NE(lmp.output.find("> left 0\n"), std::string::npos) << "and the other at 2958\n" << lmp.output;
  // With N = 2 both go, as in LAMMPS.
  write_text(dir / "in.ok", head + "fix evap all evaporate 1 2 out 7\nrun 4000\nprint \"> left $(atoms)\"\n");
  ok = run_kdem(dir, "lammps in.ok --out ok-out", 1);
  EXPECT_EQ(ok.exit_code, 0) << ok.output;
  EXPECT_NE(ok.output.find("> left 0"), std::string::npos) << ok.output;
  // A kdem scene has no such stop: --to-scene asks for N of at least the atoms.
  write_text(dir / "in.scene", atoms + kContactLaw + "fix grav all gravity 1 vector 0 -1 0\n" +
                                   "region out block INF INF INF -2 INF INF units box\n"
                                   "fix evap all evaporate 1 1 out 7\nrun 4000\n");
  const CommandResult scene = run_kdem(dir, "lammps in.scene --to-scene > scene.toml", 1);
  EXPECT_EQ(scene.exit_code, 2) << scene.output;
  EXPECT_NE(scene.output.find("in.scene:16: run 4000: fix evap (in.scene:15) deletes at most N = 1 atoms a "
                              "step, fewer than the 2 atoms"),
            std::string::npos)
      << scene.output;
}

// An atom that leaves the box through a fixed face: LAMMPS loses it at its next
// neighbour-list build. With thermo_modify lost ignore it is deleted, with warn
// deleted and warned of once at the next thermo line, as kdem's engine deletes
// it at that build (its lost box); with error (the default) LAMMPS stops at the
// next thermo line and kdem at that build (exit 3).
TEST(LammpsRuns, AnAtomLeavingTheBoxIsLostAsInLammps) {
  ASSERT_TRUE(have_lammps()) << "lmp (Debian lammps) is needed";
  const fs::path dir = scratch_dir();
  const std::string script = kTwoTypeBox +
                             "create_atoms 1 single 2 1 0.6 units box\n"
                             "create_atoms 2 single 6 1 0.6 units box\n" +
                             kContactLaw +
                             "group two type 2\n"
                             "velocity all set 0.5 0 0\n"
                             "velocity two set 0 100 0\n"
                             "thermo 25\nthermo_style custom step atoms ke\n";  // each build's count
  // ke is the temperature times dof / 2 with the dof of the run's 2 atoms, or with
  // compute_modify thermo_temp dynamic/dof yes of the one left: 3 N - 3 = 0, ke 0.
  for (const std::string& mode : {std::string("ignore"), std::string("warn"),
                                  std::string("ignore\ncompute_modify thermo_temp dynamic/dof yes")}) {
    SCOPED_TRACE(mode);
    write_text(dir / "in.lost",
               script + "thermo_modify lost " + mode + "\nrun 2500\nprint \"> left $(atoms)\"\n");
    ASSERT_EQ(run_both(dir, "in.lost"), "");
    const std::string lmp = read_text(dir / "lmp.txt"), kdem = read_text(dir / "kdem.txt");
    EXPECT_NE(lmp.find("> left 1\n"), std::string::npos) << "lmp deletes the lost atom\n" << lmp;
    EXPECT_EQ(table_and_prints(kdem), table_and_prints(lmp)) << kdem;
    const std::string warning = "WARNING: Lost atoms: original 2 current 1";
    EXPECT_EQ(lmp.find(warning) != std::string::npos, mode == "warn") << lmp;
    EXPECT_EQ(kdem.find(warning) != std::string::npos, mode == "warn") << kdem;
    const bool dynamic = mode.find("dynamic") != std::string::npos;
    EXPECT_EQ(lmp.find("    2500        1            0") != std::string::npos, dynamic) << lmp;
    EXPECT_NE(read_text(dir / "kdem-out" / "summary.json").find("\"particles_lost\": 1"), std::string::npos);
  }
  write_text(dir / "in.error", script + "run 2500\n");
  const CommandResult error = run_command(std::string("'") + KDEM_LMP + "' -in in.error -log none", dir);
  EXPECT_NE(error.output.find("Lost atoms: original 2 current 1"), std::string::npos) << error.output;
  const CommandResult k = run_kdem(dir, "lammps in.error --out error-out", 1);
  EXPECT_EQ(k.exit_code, 3) << k.output;
  EXPECT_NE(k.output.find("atom 2 is outside the box (y = 20."), std::string::npos) << k.output;
  EXPECT_NE(k.output.find("the box's -5 to 20) at step 19"), std::string::npos) << k.output;
  EXPECT_NE(read_text(dir / "error-out" / "summary.json").find("\"failed\""), std::string::npos);
}

// DIR/SCRIPT run by lmp and kdem lammps: their dumps FILE have `frames` frames
// that agree to the parity tolerance (1e-8 relative); lmp's frames in `lammps`.
void expect_dumps_agree(const fs::path& dir, const std::string& script, const std::string& file,
                        std::size_t frames, std::vector<kdem_test::Frame>& lammps) {
  ASSERT_EQ(run_both(dir, script), "");
  lammps = read_dump(dir / file);
  const auto frames_k = read_dump(dir / "kdem-out" / file);
  ASSERT_EQ(lammps.size(), frames);
  ASSERT_EQ(frames_k.size(), lammps.size());
  for (std::size_t f = 0; f < lammps.size(); ++f)
    EXPECT_LT(kdem_test::max_relative_difference(frames_k[f], lammps[f]), 1e-8) << "step " << lammps[f].step;
}

// dump custom's fx fy fz tqx tqy tqz: each atom's force and torque at the end of
// the step, after every fix's post_force (gravity and walls added, freeze's
// atoms zeroed), as lmp writes them. A row of frozen atoms under ten falling
// ones, gravity tilted so that friction spins them.
// The quasi-2D box with a row of ten type-2 atoms on its floor and ten type-1
// atoms above them at staggered heights, each a little closer than the last.
const std::string kRowOverRow = kTwoTypeBox + R"LMP(variable k loop 10
label row
create_atoms 2 single $(0.5+(v_k-1)*1.0) 0.5 0.6 units box
create_atoms 1 single $(0.6+(v_k-1)*0.98) $(1.6+0.3*(v_k%3)) 0.6 units box
next k
jump SELF row
)LMP";

TEST(LammpsRuns, ForceAndTorqueDumpsAreLammps) {
  ASSERT_TRUE(have_lammps()) << "lmp (Debian lammps) is needed";
  const fs::path dir = scratch_dir();
  const std::string atoms = kRowOverRow;
  const std::string forces =
      "fix grav all gravity 1 vector 0.2 -1 0\n"
      "fix sides all wall/gran hertz/history 200000 NULL 2000 NULL 0.3 0 xplane 0 10.05\n"
      "fix faces all wall/gran hertz/history 200000 NULL 2000 NULL 0.3 0 zplane 0 1.2\n";
  const std::string freeze = "group two type 2\nfix frz two freeze\n";
  const std::string dump =
      "dump f all custom 3000 forces.dump id type fx fy fz tqx tqy tqz\n"
      "dump_modify f sort id format float %.17g\n";
  write_text(dir / "in.forces", atoms + kContactLaw + forces + freeze + dump + "run 30000\n");
  ASSERT_EQ(run_both(dir, "in.forces"), "");
  const auto frames_l = read_dump(dir / "forces.dump"),
             frames_k = read_dump(dir / "kdem-out" / "forces.dump");
  ASSERT_EQ(frames_l.size(), 11u);
  ASSERT_EQ(frames_k.size(), frames_l.size());
  double largest_torque = 0.0;
  for (std::size_t f = 0; f < frames_l.size(); ++f) {
    // read_dump's first six columns are here fx fy fz tqx tqy tqz.
    EXPECT_LT(kdem_test::max_relative_difference(frames_k[f], frames_l[f]), 1e-8)
        << "step " << frames_l[f].step;
    EXPECT_EQ(frames_k[f].type, frames_l[f].type);
    for (const auto& [id, v] : frames_l[f].atoms) {
      largest_torque = std::max(largest_torque, std::fabs(v[5]));
      if (frames_l[f].type.at(id) == 2) {
        for (int c = 0; c < 6; ++c) EXPECT_EQ(frames_k[f].atoms.at(id)[c], 0.0) << "frozen atom " << id;
      }
    }
  }
  EXPECT_GT(largest_torque, 0.1) << "no friction torque to compare";
  // A gravity fix after the freeze adds m g to the frozen atoms' f in LAMMPS;
  // kdem's frozen atoms carry none, so their forces are refused in a dump.
  // (Only the moving atoms integrated: else that gravity is refused anyway.)
  std::string law = "group one type 1\n" + kContactLaw;
  law.replace(law.find("fix integ all"), 13, "fix integ one");
  const std::string out = refusal(dir, atoms + law + freeze + forces + dump + "run 100\n");
  EXPECT_NE(out.find("in.bad:25: run 100: dump f (in.bad:23) writes forces, and fix grav comes after the "
                     "freeze of atom type 2"),
            std::string::npos)
      << out;
  const std::string later = refusal(dir, atoms + law + freeze + forces + "run 100\n" + dump + "run 100\n");
  EXPECT_NE(later.find("in.bad:24: dump f all custom 3000 forces.dump id type fx fy fz tqx tqy tqz: dump f "
                       "(in.bad:24) writes forces"),
            std::string::npos)
      << later;
  // Without the frozen atoms in the dump, their forces are not asked for.
  std::string moving = atoms + law + freeze + forces + dump + "run 100\n";
  moving.replace(moving.find("dump f all"), 10, "dump f one");
  write_text(dir / "in.moving", moving);
  EXPECT_EQ(run_kdem(dir, "lammps in.moving --out moving-out", 1).exit_code, 0);
}

// The Hooke styles as LAMMPS reads them: gamma_t NULL is half of gamma_n (with
// dampflag 1), a wall's kt NULL is 2/7 of its own kn even when the pair gives kt
// (kdem's 2.0 / 7.0 * kn, as for the pair's NULL: 1 ulp from LAMMPS' kn * 2.0 / 7.0 here),
// and the history-free wall/gran hooke beside a hooke/history pair; then the
// run, against lmp's, to the parity tolerance.
TEST(LammpsRuns, TheHookeStylesAreLammps) {
  ASSERT_TRUE(have_lammps()) << "lmp (Debian lammps) is needed";
  const fs::path dir = scratch_dir();
  const std::string atoms = kRowOverRow;
  const std::string law = R"LMP(pair_style gran/hooke/history 20000 6000 300 NULL 0.5 1
pair_coeff * *
timestep 0.0001
group two type 2
group one type 1
fix frz two freeze
fix integ one nve/sphere
fix grav one gravity 1 vector 0.2 -1 0
fix sides one wall/gran hooke 20000 NULL 300 NULL 0.3 1 xplane 0 10.05
fix faces one wall/gran hooke/history 20000 NULL 300 NULL 0.3 1 zplane 0 1.2
dump d all custom 3000 run.dump id type x y z vx vy vz omegax omegay omegaz
dump_modify d sort id format float %.17g
run 30000
)LMP";
  write_text(dir / "in.scene", atoms + law);  // --to-scene: a scene's velocities are its data file's
  const CommandResult scene = run_kdem(dir, "lammps in.scene --to-scene > scene.toml", 1);
  ASSERT_EQ(scene.exit_code, 0) << scene.output;
  const std::string toml = read_text(dir / "scene.toml");
  for (const char* line : {"law = \"hooke/history\"\nkn = 20000\nkt = 6000\ngamma_n = 300\ngamma_t = 150\n",
                           "plane = \"x\"\nlaw = \"hooke\"\n", "plane = \"z\"\nlaw = \"hooke/history\"\n",
                           "kn = 20000\nkt = 5714.2857142857138\ngamma_n = 300\ngamma_t = 150\n"})
    EXPECT_NE(toml.find(line), std::string::npos) << line << " not in\n" << toml;
  write_text(dir / "in.hooke", atoms + "velocity all set 0.7 -0.5 0 units box\n" + law);
  std::vector<kdem_test::Frame> frames_l;
  ASSERT_NO_FATAL_FAILURE(expect_dumps_agree(dir, "in.hooke", "run.dump", 11, frames_l));
  // The spheres slid and rolled: the tangential laws were exercised.
  double spin = 0.0;
  for (const auto& [id, v] : frames_l.back().atoms) spin = std::max(spin, std::fabs(v[8]));
  EXPECT_GT(spin, 0.05) << "no spin: the tangential forces did nothing";
  // Styles kdem does not have are refused at their line, naming the ones it has.
  const std::string out = refusal(dir, atoms + "pair_style gran/hertz 1 2 3 4 5 0\n");
  EXPECT_NE(
      out.find("in.bad:13: pair_style gran/hertz 1 2 3 4 5 0: kdem's pair styles are gran/hertz/history|"
               "gran/hooke/history|gran/hooke"),
      std::string::npos)
      << out;
}

// fix gravity's spherical and chute styles (in.pour's: straight down the z axis
// through spherical 0 -180, whose x component is sin(-pi) = -1.2e-16, then tilted
// into a chute by redefining the fix between runs), against lmp.
TEST(LammpsRuns, GravityStylesAndTheirRedefinitionAreLammps) {
  ASSERT_TRUE(have_lammps()) << "lmp (Debian lammps) is needed";
  const fs::path dir = scratch_dir();
  const std::string script = R"LMP(units lj
atom_style sphere
boundary f f f
comm_modify vel yes
region box block 0 6 0 6 0 6 units box
create_box 1 box
variable k loop 18
label row
create_atoms 1 single $(0.7+((v_k-1)%6)*0.95) $(1.5+0.1*(v_k%4)+floor((v_k-1)/6)*1.1) $(0.8+0.3*(v_k%3)) units box
next k
jump SELF row
pair_style gran/hooke/history 20000 NULL 300 NULL 0.5 0
pair_coeff * *
timestep 0.0001
fix integ all nve/sphere
fix grav all gravity 1.0 spherical 0.0 -180.0
fix floor all wall/gran hooke/history 20000 NULL 300 NULL 0.5 0 zplane 0 NULL
fix sides all wall/gran hooke/history 20000 NULL 300 NULL 0.5 0 xplane 0 6
fix faces all wall/gran hooke/history 20000 NULL 300 NULL 0.5 0 yplane 0 6
dump d all custom 2000 run.dump id type x y z vx vy vz omegax omegay omegaz
dump_modify d sort id format float %.17g
run 10000
fix grav all gravity 1.0 chute 26.0
run 10000
)LMP";
  write_text(dir / "in.chute", script);
  std::vector<kdem_test::Frame> frames_l;
  ASSERT_NO_FATAL_FAILURE(expect_dumps_agree(dir, "in.chute", "run.dump", 11, frames_l));
  // The chute's x component moved the atoms along +x (sin 154 degrees = 0.44).
  double vx = 0.0;
  for (const auto& [id, v] : frames_l.back().atoms) vx += v[3];
  EXPECT_GT(vx / frames_l.back().atoms.size(), 0.05) << "the chute did not tilt gravity";
}

// units si (its defaults: thermo norm no, and the timestep and skin when the
// script gives none), thermo vol and cpu, and the commands that change where
// LAMMPS computes on several processes, not what (comm_style, comm_modify mode
// multi, neighbor multi, balance, fix balance), each with a notice: lmp's table
// to the digit but for cpu, which is each code's own run time.
TEST(LammpsRuns, UnitsSiAndTheCommandsOfSeveralProcessesAreLammps) {
  ASSERT_TRUE(have_lammps()) << "lmp (Debian lammps) is needed";
  const fs::path dir = scratch_dir();
  const std::string head = R"LMP(units si
atom_style sphere
boundary f f f
newton off
comm_style brick
region box block 0 10.05 -5 20 0 1.2 units box
create_box 2 box
create_atoms 1 single 1 1 0.6 units box
create_atoms 1 single 3 1 0.6 units box
create_atoms 2 single 5 1 0.6 units box
pair_style gran/hertz/history 200000 NULL 2000 NULL 0.5 0
pair_coeff * *
)LMP";
  write_text(dir / "in.si", head + R"LMP(neighbor 0.3 multi
comm_modify mode multi group all vel yes
timestep 0.0001
fix integ all nve/sphere
balance 1.1 shift xyz 20 1.1
fix bal all balance 1000 1.1 shift xyz 20 1.01
fix grav all gravity 1 vector 0.3 -1 0
fix floor all wall/gran hertz/history 200000 NULL 2000 NULL 0.5 0 yplane 0 NULL
thermo_style custom step atoms ke vol cpu
thermo 2000
run 6000
)LMP");
  ASSERT_EQ(run_both(dir, "in.si"), "");
  // The table without its last column (cpu): heads and rows.
  const auto without_cpu = [](const std::vector<std::string>& lines) {
    std::vector<std::string> out;
    const auto trim = [](std::string t) {
      while (!t.empty() && t.back() == ' ') t.pop_back();
      return t;
    };
    for (const std::string& line : lines) {
      const std::string t = trim(line);
      out.push_back(trim(t.substr(0, t.find_last_of(' '))));
    }
    return out;
  };
  const auto lines_l = table_and_prints(read_text(dir / "lmp.txt"));
  const std::string kdem_out = read_text(dir / "kdem.txt");
  ASSERT_EQ(lines_l.size(), 5u) << read_text(dir / "lmp.txt");
  EXPECT_EQ(lines_l[0], "Step Atoms KinEng Volume CPU ");
  EXPECT_EQ(without_cpu(table_and_prints(kdem_out)), without_cpu(lines_l));
  // si's thermo is summed (norm no): 3 atoms of 0.524 at 0.18 units/s after 2000 steps.
  EXPECT_NE(lines_l[2].find("  0.031415927        301.5"), std::string::npos) << lines_l[2];
  for (const char* note :
       {"in.si:5: comm_style: kdem runs on one process", "in.si:13: neighbor multi: kdem bins",
        "in.si:14: comm_modify: kdem runs on one process", "in.si:17: balance: kdem runs on one",
        "in.si:18: fix balance: kdem runs on one process"})
    EXPECT_NE(kdem_out.find(note), std::string::npos) << note << "\n" << kdem_out;
  // Without a timestep, si's default is LAMMPS' 1e-8 (kdem's scene says so).
  write_text(dir / "in.scene", head + "fix integ all nve/sphere\nrun 10\n");
  ASSERT_EQ(run_kdem(dir, "lammps in.scene --to-scene > scene.toml", 1).exit_code, 0);
  EXPECT_NE(read_text(dir / "scene.toml").find("dt = 1e-08\n"), std::string::npos)
      << read_text(dir / "scene.toml");
  EXPECT_NE(read_text(dir / "scene.toml").find("skin = 0.001\n"), std::string::npos);
  // As in LAMMPS: comm mode multi needs neighbor multi first; units after the box.
  std::string out = refusal(dir, head + "comm_modify mode multi vel yes\n");
  EXPECT_NE(out.find("in.bad:13: comm_modify mode multi vel yes: comm mode multi needs neighbor SKIN multi"),
            std::string::npos)
      << out;
  out = refusal(dir, head + "units lj\n");
  EXPECT_NE(out.find("in.bad:13: units lj: units after the box is defined"), std::string::npos) << out;
  // neigh_modify's keywords in any order; a schedule kdem does not keep is refused.
  out = refusal(dir, head + "neigh_modify check yes every 2\n");
  EXPECT_NE(out.find("in.bad:13: neigh_modify check yes every 2: kdem takes neigh_modify [delay D] [every 1] "
                     "[check yes] [exclude group FROZEN FROZEN] (not every 2)"),
            std::string::npos)
      << out;
  // Without neigh_modify LAMMPS waits 10 steps between builds: noted, as kdem checks every step.
  EXPECT_NE(kdem_out.find("in.si:23: run: LAMMPS waits 10 steps after a neighbour-list build"),
            std::string::npos)
      << kdem_out;
}

// What the checks find stops the script before its first step; what only the
// real pass reaches is refused at its line.
TEST(LammpsRuns, BadCommandsAfterTheFirstRunAreRefused) {
  const fs::path dir = scratch_dir();
  write_text(dir / "pile.data", pile_data());
  const std::string head = std::string(kScript).substr(0, std::string(kScript).find("variable ke"));
  const auto error_of = [&](const std::string& tail) { return refusal(dir, head + tail); };
  // Found by the dry pass: no step has run, nothing is written.
  std::string out = error_of("run 100\ntimestep 0.0002\nrun 100\n");
  EXPECT_NE(out.find("in.bad:21: timestep 0.0002: after the first run kdem lammps changes walls"),
            std::string::npos)
      << out;
  EXPECT_FALSE(fs::exists(dir / "bad-out")) << "the refused script ran";
  out = error_of("run 100\nunfix integ\nrun 100\n");
  EXPECT_NE(
      out.find("in.bad:21: unfix integ: after the first run kdem lammps can unfix walls, gravity and the "
               "outlet only (so far), not nve/sphere"),
      std::string::npos)
      << out;
  out = error_of("fix g2 all gravity 1 chute 20\nrun 10\n");
  EXPECT_NE(out.find("in.bad:20: fix g2 all gravity 1 chute 20: fix grav is a gravity fix already"),
            std::string::npos)
      << out;
  out = error_of("fix grav all nve/sphere\nrun 10\n");
  EXPECT_NE(out.find("in.bad:20: fix grav all nve/sphere: fix grav exists: kdem replaces a gravity fix by a "
                     "gravity fix only"),
            std::string::npos)
      << out;
  out = error_of("group huge type 3e107\nrun 10\n");  // once undefined behaviour (fuzz_lammps)
  EXPECT_NE(out.find("in.bad:20: group huge type 3e107: '3e107' is not a whole number from 1 to 1000000"),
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
