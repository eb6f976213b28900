// LAMMPS' atom placement and deletion (include/kdem/lammps_atoms.hpp) against
// Debian's lmp on the identical script: the same atoms, the same IDs and the
// same positions to the last bit (write_data prints round-trip decimals).
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "kdem/errors.hpp"
#include "kdem/lammps_atoms.hpp"
#include "test_util.hpp"

namespace {

namespace fs = std::filesystem;
using kdem::lammps::Block;
using kdem::lammps::Point;
using kdem_test::CommandResult;
using kdem_test::have_lammps;
using kdem_test::run_lammps;
using kdem_test::scratch_dir;
using kdem_test::write_text;

// write_data's Atoms section of atom_style sphere: id type diameter density x y z ...
std::vector<Point> read_data_atoms(const fs::path& file) {
  std::ifstream in(file);
  std::string line;
  while (std::getline(in, line) && line.rfind("Atoms", 0) != 0) {
  }
  std::getline(in, line);  // the blank line after the header
  std::vector<Point> atoms;
  while (std::getline(in, line) && !line.empty()) {
    std::istringstream row(line);
    long id = 0;
    int type = 0;
    double diameter = 0, density = 0;
    Point x{};
    row >> id >> type >> diameter >> density >> x[0] >> x[1] >> x[2];
    EXPECT_EQ(id, static_cast<long>(atoms.size()) + 1) << file << ": IDs are not 1, 2, ... in order";
    atoms.push_back(x);
  }
  return atoms;
}

std::string box_script(const std::string& region, const std::string& create, const std::string& after) {
  return "units lj\natom_style sphere\ndimension 3\nboundary f f f\ncomm_modify vel yes\n"
         "region box block 0 48 0 60 0 1.2 units box\ncreate_box 1 box\n" +
         region + create + "pair_style gran/hertz/history 200000 NULL 50 NULL 0.5 0\npair_coeff * *\n" +
         "neighbor 0.2 bin\n" + after + "write_data out.data\n";
}

std::vector<Point> lammps_atoms(const std::string& name, const std::string& script) {
  const fs::path dir = scratch_dir() / name;
  fs::create_directories(dir);
  write_text(dir / "in.atoms", script);
  const CommandResult r = run_lammps(dir, "in.atoms");
  EXPECT_EQ(r.exit_code, 0) << r.output;
  return read_data_atoms(dir / "out.data");
}

void expect_same_atoms(const std::vector<Point>& kdem, const std::vector<Point>& lmp) {
  ASSERT_EQ(kdem.size(), lmp.size());
  for (std::size_t i = 0; i < kdem.size(); ++i)
    for (int d = 0; d < 3; ++d)
      ASSERT_EQ(kdem[i][d], lmp[i][d]) << "atom ID " << i + 1 << ", coordinate " << d;
}

// `create_atoms 1 random COUNT SEED REGION` in the scripts' box (48 x 60 x 1.2).
kdem::lammps::RandomAtoms random_spec(std::int64_t count, std::int64_t seed, const Block* region) {
  kdem::lammps::RandomAtoms spec;
  spec.count = count;
  spec.seed = seed;
  spec.box.lo = {0, 0, 0};
  spec.box.hi = {48, 60, 1.2};
  spec.region = region;
  return spec;
}

std::vector<Point> kept_atoms(const std::vector<Point>& created, const std::vector<std::size_t>& kept) {
  std::vector<Point> atoms;
  for (const std::size_t i : kept) atoms.push_back(created[i]);
  return atoms;
}

TEST(LammpsAtoms, CreateAtomsRandomInTheWholeBoxPlacesLammpsAtoms) {
  ASSERT_TRUE(have_lammps()) << "lmp (Debian lammps) is needed";
  const auto kdem_atoms = kdem::lammps::create_atoms_random(random_spec(2000, 98765, nullptr));
  expect_same_atoms(kdem_atoms,
                    lammps_atoms("whole-box", box_script("", "create_atoms 1 random 2000 98765 NULL\n", "")));
}

TEST(LammpsAtoms, RegionsInsideAndOutsideDrawTheSameTrialsAsLammps) {
  ASSERT_TRUE(have_lammps()) << "lmp (Debian lammps) is needed";
  Block fill;
  fill.lo = {2, 5, 0};
  fill.hi = {40, 50, 1.2};
  Block hole = fill;
  hole.side_in = false;  // the trials inside the block are drawn again
  for (const Block* region : {&fill, &hole}) {
    const std::string side = region->side_in ? "in" : "out";
    expect_same_atoms(
        kdem::lammps::create_atoms_random(random_spec(1500, 4567, region)),
        lammps_atoms("region-" + side,
                     box_script("region fill block 2 40 5 50 0 1.2 side " + side + " units box\n",
                                "create_atoms 1 random 1500 4567 fill\n", "")));
  }
}

TEST(LammpsAtoms, DeleteAtomsOverlapKeepsLammpsAtomsInLammpsOrder) {
  ASSERT_TRUE(have_lammps()) << "lmp (Debian lammps) is needed";
  Block fill;
  fill.lo = {2, 5, 0};
  fill.hi = {40, 50, 1.2};
  const auto created = kdem::lammps::create_atoms_random(random_spec(3000, 4567, &fill));
  const auto kept = kdem::lammps::kept_in_lammps_order(kdem::lammps::overlap_deletions(created, 1.0));
  const std::vector<Point> kdem_atoms = kept_atoms(created, kept);
  // A dense fill: most trials overlap, and the kept atoms are not in creation
  // order, so both rules are exercised.
  EXPECT_LT(kept.size(), created.size() / 2);
  EXPECT_FALSE(std::is_sorted(kept.begin(), kept.end()));
  expect_same_atoms(kdem_atoms,
                    lammps_atoms("overlap", box_script("region fill block 2 40 5 50 0 1.2 units box\n",
                                                       "create_atoms 1 random 3000 4567 fill\n",
                                                       "delete_atoms overlap 1.0 all all\n")));
}

TEST(LammpsAtoms, DeleteAtomsRegionKeepsLammpsAtomsInLammpsOrder) {
  ASSERT_TRUE(have_lammps()) << "lmp (Debian lammps) is needed";
  const auto created = kdem::lammps::create_atoms_random(random_spec(1200, 31337, nullptr));
  Block outlet;  // the drain's removal below an opening
  outlet.lo = {20, 0, 0};
  outlet.hi = {28, 30, 1.2};
  const auto kept = kdem::lammps::kept_in_lammps_order(kdem::lammps::region_deletions(created, outlet));
  const std::vector<Point> kdem_atoms = kept_atoms(created, kept);
  EXPECT_LT(kept.size(), created.size());
  expect_same_atoms(
      kdem_atoms, lammps_atoms("region-delete", box_script("region outlet block 20 28 0 30 0 1.2 units box\n",
                                                           "create_atoms 1 random 1200 31337 NULL\n",
                                                           "delete_atoms region outlet\n")));
}

TEST(LammpsAtoms, ParkMillerRefusesSeedsLammpsRefuses) {
  EXPECT_THROW(kdem::lammps::ParkMiller(0), kdem::InputError);
  EXPECT_THROW(kdem::lammps::ParkMiller(-5), kdem::InputError);
  EXPECT_THROW(kdem::lammps::ParkMiller(2147483647), kdem::InputError);
  kdem::lammps::ParkMiller one(1);
  // Park and Miller's own check value: 10000 draws from seed 1 end at 1043618065.
  double last = 0;
  for (int i = 0; i < 10000; ++i) last = one.uniform();
  EXPECT_EQ(last, 1043618065 * (1.0 / 2147483647));
}

}  // namespace
