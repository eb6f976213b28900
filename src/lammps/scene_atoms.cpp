// SceneBuilder's atoms: region, create_box, create_atoms (single, random),
// delete_atoms (overlap, region) and set, with LAMMPS' placement, order and IDs
// (include/kdem/lammps_atoms.hpp), written as the data file the scene reads.
#include <algorithm>
#include <cstdio>
#include <limits>
#include <sstream>

#include "kdem/errors.hpp"
#include "kdem/lammps_scene.hpp"
#include "lammps/scene_words.hpp"

namespace kdem::lammps {

using detail::expect_value;
using detail::expect_words;
using detail::number;
using detail::refuse;
using detail::whole;

namespace {

// LAMMPS' INF block face: -BIG or +BIG (region.h, BIG = 1e20).
constexpr double kBig = 1.0e20;

double face(const Command& c, const std::string& word, bool lo) {
  if (word == "INF" || word == "EDGE") {
    if (word == "EDGE") refuse(c, "kdem reads INF and numbers as block faces, not EDGE");
    return lo ? -kBig : kBig;
  }
  return number(c, word);
}

}  // namespace

// region ID block xlo xhi ylo yhi zlo zhi [side in|out] units box
void SceneBuilder::region(const Command& c) {
  const auto& w = c.words;
  const std::string form = "region ID block xlo xhi ylo yhi zlo zhi [side in|out] units box";
  const bool sided = w.size() == 13;
  if ((w.size() != 11 && !sided) || w[2] != "block" || w[w.size() - 2] != "units" || w.back() != "box")
    refuse(c, "kdem takes block regions in box units: " + form);
  if (sided && (w[9] != "side" || (w[10] != "in" && w[10] != "out")))
    refuse(c, "kdem takes it as `" + form + "`");
  regions_[w[1]] = {w[3], w[4], w[5], w[6], w[7], w[8]};
  region_side_in_[w[1]] = !sided || w[10] == "in";
  (void)region_block(c, w[1]);  // its faces are numbers or INF
}

Block SceneBuilder::region_block(const Command& c, const std::string& id) const {
  const auto it = regions_.find(id);
  if (it == regions_.end()) refuse(c, "no region " + id);
  Block b;
  for (int d = 0; d < 3; ++d) {
    b.lo[d] = face(c, it->second[2 * d], true);
    b.hi[d] = face(c, it->second[2 * d + 1], false);
    if (b.lo[d] > b.hi[d]) refuse(c, "region " + id + " has a face above its opposite face");
  }
  b.side_in = region_side_in_.at(id);
  return b;
}

// velocity commands act when the first run starts (apply_velocities), on the
// atoms and masses then; LAMMPS' act at once. So atoms may not change after one.
static void refuse_after_velocity(const Command& c, bool velocities) {
  if (velocities)
    refuse(c,
           "it comes after a velocity command, which LAMMPS applies at once to the atoms there then "
           "(their masses and IDs) and kdem when the first run starts: make, delete and set the atoms "
           "before the velocity commands");
}

// create_box N REGION: the box is the block's (its faces numbers, side in).
void SceneBuilder::create_box(const Command& c) {
  expect_words(c, 3, "create_box N REGION");
  if (box_ || !data_file_.empty()) refuse(c, "the script has its box already");
  const Block b = region_block(c, c.words[2]);
  for (int d = 0; d < 3; ++d)
    if (b.lo[d] <= -kBig || b.hi[d] >= kBig || !(b.lo[d] < b.hi[d]))
      refuse(c, "the box needs finite faces, each below its opposite");
  if (!b.side_in) refuse(c, "a box region is side in");
  atom_types_ = static_cast<int>(whole(c, c.words[1], 1, 1000));
  lammps_types_.assign(1, 0);  // kdem type t is LAMMPS type t until a group splits it
  for (int t = 1; t <= atom_types_; ++t) lammps_types_.push_back(t);
  box_ = b;
}

// create_atoms T single X Y Z units box | create_atoms T random N SEED REGION|NULL
void SceneBuilder::create_atoms(const Command& c) {
  const auto& w = c.words;
  if (!box_) refuse(c, "create_atoms needs create_box first");
  refuse_after_velocity(c, !velocities_.empty());
  if (w.size() < 3) refuse(c, "kdem takes create_atoms T single X Y Z units box, or T random N SEED REGION");
  const int lammps_type = static_cast<int>(whole(c, w[1], 1, atom_types_));
  std::int64_t next = 1;
  for (const Atom& a : atoms_) next = std::max(next, a.id + 1);
  std::vector<Point> made;
  if (w[2] == "single") {
    if (w.size() != 8 || w[6] != "units" || w[7] != "box")
      refuse(c, "kdem takes create_atoms T single X Y Z units box (box units; lj has no lattice by default)");
    const Point x{number(c, w[3]), number(c, w[4]), number(c, w[5])};
    // LAMMPS makes the atom only inside [lo, hi) of the box (one rank's
    // sub-domain), silently otherwise ("Created 0 atoms"): an atom on an upper
    // face is not made.
    bool inside = true;
    for (int d = 0; d < 3; ++d) inside = inside && box_->lo[d] <= x[d] && x[d] < box_->hi[d];
    if (inside)
      made.push_back(x);
    else
      notices_.push_back(c.where() +
                         ": create_atoms: the point is not inside the box [lo, hi) (an upper face " +
                         "is outside): no atom made, as LAMMPS makes none");
  } else if (w[2] == "random") {
    if (w.size() != 6)
      refuse(
          c,
          "kdem takes create_atoms T random N SEED REGION|NULL, no keywords (Debian's LAMMPS, 29 Sep 2021, "
          "has no overlap or maxtry either; var, set and units lattice kdem does not read)");
    RandomAtoms spec;
    spec.count = whole(c, w[3], 0, 100000000);
    spec.seed = whole(c, w[4], 1, 2147483646);
    spec.box = *box_;
    Block region;
    if (w[5] != "NULL") {
      region = region_block(c, w[5]);
      spec.region = &region;
    }
    try {
      made = create_atoms_random(spec);
    } catch (const InputError& e) {
      refuse(c, e.what());
    }
  } else {
    refuse(c, "kdem takes create_atoms single and random");
  }
  // A LAMMPS group holds the atoms there when it is made: these join none made before.
  const int type = made.empty() ? 0 : type_for_new_atoms(lammps_type);
  for (const Point& x : made) {
    Atom a;
    a.id = next++;
    a.type = type;
    a.x = x;
    atoms_.push_back(a);
  }
}

// delete_atoms overlap CUTOFF all all | delete_atoms region ID, then [compress yes|no]
void SceneBuilder::delete_atoms(const Command& c) {
  const auto& w = c.words;
  if (!box_) refuse(c, "kdem deletes atoms that create_atoms made");
  refuse_after_velocity(c, !velocities_.empty());
  std::size_t options = 0;
  std::vector<Point> x;
  for (const Atom& a : atoms_) x.push_back(a.x);
  std::vector<char> deleted;
  if (w.size() >= 5 && w[1] == "overlap" && w[3] == "all" && w[4] == "all") {
    const double cutoff = number(c, w[2]);
    if (!(cutoff > 0)) refuse(c, "the overlap cutoff must be above 0");
    deleted = overlap_deletions(x, cutoff);
    options = 5;
  } else if (w.size() >= 3 && w[1] == "region") {
    deleted = region_deletions(x, region_block(c, w[2]));
    options = 3;
  } else {
    refuse(c, "kdem takes delete_atoms overlap CUTOFF all all, or delete_atoms region ID");
  }
  bool compress = true;
  if (w.size() == options + 2 && w[options] == "compress" &&
      (w[options + 1] == "yes" || w[options + 1] == "no"))
    compress = w[options + 1] == "yes";
  else if (w.size() != options)
    refuse(c, "kdem takes one keyword after delete_atoms: compress yes|no");
  keep_atoms(deleted, compress);
}

// LAMMPS' order after a deletion (each hole filled with the last atom), and with
// compress yes the IDs 1, 2, ... in that order.
void SceneBuilder::keep_atoms(const std::vector<char>& deleted, bool compress) {
  std::vector<Atom> kept;
  for (std::size_t i : kept_in_lammps_order(deleted)) kept.push_back(atoms_[i]);
  if (compress)
    for (std::size_t k = 0; k < kept.size(); ++k) kept[k].id = static_cast<std::int64_t>(k) + 1;
  atoms_ = std::move(kept);
}

// set type T|group G keyword value ...: diameter (the radius only, as LAMMPS'
// set: the mass stays) and density (the mass from the current diameter).
void SceneBuilder::set_atoms(const Command& c) {
  const auto& w = c.words;
  if (!box_) refuse(c, "kdem sets what create_atoms made (a read_data file says its own diameters)");
  refuse_after_velocity(c, !velocities_.empty());
  if (w.size() < 5 || (w.size() - 3) % 2 != 0 || (w[1] != "type" && w[1] != "group"))
    refuse(c, "kdem takes set type T|group G diameter D|density RHO ...");
  std::set<int> types;
  if (w[1] == "type")
    types = kdem_types(static_cast<int>(whole(c, w[2], 1, atom_types_)));
  else
    types = group_types(c, w[2]);  // empty: all
  for (std::size_t k = 3; k < w.size(); k += 2) {
    const double value = number(c, w[k + 1]);
    if (w[k] != "diameter" && w[k] != "density") refuse(c, "kdem sets diameter and density");
    if (!(value > 0)) refuse(c, w[k] + " must be above 0");
    for (Atom& a : atoms_) {
      if (!types.empty() && !types.count(a.type)) continue;
      if (w[k] == "diameter") {
        // LAMMPS keeps the mass: the density that gives it at the new diameter.
        const double r_old = 0.5 * a.diameter, r_new = 0.5 * value;
        a.density *= (r_old * r_old * r_old) / (r_new * r_new * r_new);
        a.diameter = value;
      } else {
        a.density = value;
      }
    }
  }
}

std::string SceneBuilder::atoms_data() const {
  std::ostringstream os;
  os << "LAMMPS data file written by kdem lammps (create_box, create_atoms)\n\n"
     << atoms_.size() << " atoms\n"
     << lammps_types_.size() - 1 << " atom types\n\n";  // kdem's types
  char row[256];
  const char* names[3] = {"xlo xhi", "ylo yhi", "zlo zhi"};
  for (int d = 0; d < 3; ++d) {
    std::snprintf(row, sizeof row, "%.17g %.17g %s\n", box_->lo[d], box_->hi[d], names[d]);
    os << row;
  }
  os << "\nAtoms # sphere\n\n";
  for (const Atom& a : atoms_) {
    std::snprintf(row, sizeof row, "%lld %d %.17g %.17g %.17g %.17g %.17g\n", static_cast<long long>(a.id),
                  a.type, a.diameter, a.density, a.x[0], a.x[1], a.x[2]);
    os << row;
  }
  return os.str();
}

}  // namespace kdem::lammps
