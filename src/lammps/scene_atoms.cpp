// SceneBuilder's atoms: region, create_box, create_atoms (single, random),
// delete_atoms (overlap, region) and set, with LAMMPS' placement, order and IDs
// (include/kdem/lammps_atoms.hpp), written as the data file the scene reads.
#include <algorithm>
#include <array>
#include <cstdio>
#include <functional>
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

// create_atoms' keywords that kdem reads: units box|lattice (one here: LAMMPS'
// default lattice is none 1.0, and kdem reads no lattice command), var NAME and
// set x|y|z NAME (an equal-style test of internal-style coordinates).
struct CreateKeywords {
  std::string var;
  std::array<std::string, 3> set;  // x, y, z: the internal variable each sets ("" none)
};

CreateKeywords create_keywords(const Command& c, std::size_t from, const Interpreter& interpreter) {
  const auto& w = c.words;
  const std::string known = "units box|lattice, var NAME, set x|y|z NAME";
  CreateKeywords k;
  for (std::size_t i = from; i < w.size(); i += 2) {
    if (i + 1 >= w.size())
      refuse(c, "create_atoms keyword " + w[i] + " needs a value (kdem reads " + known + ")");
    if (w[i] == "units" && (w[i + 1] == "box" || w[i + 1] == "lattice")) continue;
    if (w[i] == "var") {
      k.var = w[i + 1];
    } else if (w[i] == "set" && i + 2 < w.size() && (w[i + 1] == "x" || w[i + 1] == "y" || w[i + 1] == "z")) {
      k.set[static_cast<std::size_t>(w[i + 1][0] - 'x')] = w[i + 2];
      ++i;
    } else {
      refuse(c, "create_atoms keyword '" + w[i] + " " + w[i + 1] + "' is not one kdem reads (" + known +
                    "; Debian's LAMMPS, 29 Sep 2021, has no overlap or maxtry)");
    }
  }
  const bool any_set = !k.set[0].empty() || !k.set[1].empty() || !k.set[2].empty();
  if (k.var.empty() != !any_set)
    refuse(c, "create_atoms: var and set come together (LAMMPS: \"Incomplete use of variables\")");
  const auto& vars = interpreter.variables();
  const auto style_of = [&](const std::string& name, Variable::Style style, const char* what) {
    const auto it = vars.find(name);
    if (it == vars.end() || it->second.style != style)
      refuse(c, "create_atoms: " + name + " is not an " + what + "-style variable (LAMMPS: \"Variable for " +
                    "create_atoms is invalid style\")");
  };
  if (!k.var.empty()) style_of(k.var, Variable::Style::Equal, "equal");
  for (const std::string& name : k.set)
    if (!name.empty()) style_of(name, Variable::Style::Internal, "internal");
  return k;
}

// The var test of a random trial, as LAMMPS' vartest: the internal variables
// set to its coordinates (they keep the last trial's), the formula non-zero.
std::function<bool(const Point&)> create_test(const Command& c, const CreateKeywords& k,
                                              Interpreter& interpreter) {
  if (k.var.empty()) return {};
  return [&c, k, &interpreter](const Point& x) {
    for (std::size_t d = 0; d < 3; ++d)
      if (!k.set[d].empty()) interpreter.set_internal(k.set[d], x[d], c.where());
    const auto no_thermo = [&c](const std::string& keyword) -> double {
      refuse(c, "create_atoms var: the formula reads " + keyword + ", which kdem gives it only during a run");
      return 0.0;
    };
    return evaluate_formula("v_" + k.var, interpreter.variables(), no_thermo) != 0.0;
  };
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

// create_atoms T single X Y Z [keywords] | create_atoms T random N SEED REGION|NULL
// [keywords] (create_keywords). LAMMPS tests var on random trials only.
void SceneBuilder::create_atoms(const Command& c, Interpreter& interpreter) {
  const auto& w = c.words;
  if (!box_) refuse(c, "create_atoms needs create_box first");
  refuse_after_velocity(c, !velocities_.empty());
  if (w.size() < 3) refuse(c, "kdem takes create_atoms T single X Y Z, or T random N SEED REGION");
  const int lammps_type = static_cast<int>(whole(c, w[1], 1, atom_types_));
  std::int64_t next = 1;
  for (const Atom& a : atoms_) next = std::max(next, a.id + 1);
  std::vector<Point> made;
  if (w[2] == "single") {
    if (w.size() < 6) refuse(c, "kdem takes create_atoms T single X Y Z [units box|lattice]");
    create_keywords(c, 6, interpreter);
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
    if (w.size() < 6) refuse(c, "kdem takes create_atoms T random N SEED REGION|NULL [keywords]");
    const CreateKeywords keywords = create_keywords(c, 6, interpreter);
    RandomAtoms spec;
    spec.count = whole(c, w[3], 0, 100000000);
    spec.seed = whole(c, w[4], 1, 2147483646);
    spec.box = *box_;
    spec.accept = create_test(c, keywords, interpreter);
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
