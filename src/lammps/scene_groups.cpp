// Groups (group NAME type T ... | region R) on kdem's types. A LAMMPS group is a
// set of atoms, fixed when it is made; kdem's fixes, computes and velocity act
// on atom types. So kdem gives an atom a type of its own (a kdem type) for its
// LAMMPS type and the groups it joined: a group of a region splits each kdem
// type that lies partly inside it, and atoms made after a group that names
// their type get a new kdem type that the group leaves out. Each kdem type
// keeps its LAMMPS type, which the dump and write_data print.
#include <algorithm>

#include "kdem/lammps_scene.hpp"
#include "lammps/scene_words.hpp"

namespace kdem::lammps {

using detail::refuse;
using detail::whole;

int SceneBuilder::lammps_type(int kdem_type) const {
  return kdem_type >= 1 && kdem_type < static_cast<int>(lammps_types_.size()) ? lammps_types_[kdem_type]
                                                                              : kdem_type;
}

std::set<int> SceneBuilder::kdem_types(int type) const {
  if (lammps_types_.empty()) return {type};  // read_data: the file's types, one each
  std::set<int> types;
  for (std::size_t t = 1; t < lammps_types_.size(); ++t)
    if (lammps_types_[t] == type) types.insert(static_cast<int>(t));
  return types;
}

std::string SceneBuilder::type_name(int kdem_type) const {
  const int type = lammps_type(kdem_type);
  const std::string name = "atom type " + std::to_string(type);
  if (kdem_types(type).size() < 2) return name;
  return name + " (some of its atoms: kdem type " + std::to_string(kdem_type) +
         ", one of those its groups split it into)";
}

// Every set of kdem types the commands so far hold: a new kdem type split from
// `from` joins each that holds `from` (its atoms were in them).
std::vector<std::set<int>*> SceneBuilder::type_sets() {
  std::vector<std::set<int>*> sets = {&frozen_types_};
  for (auto& [name, types] : groups_) sets.push_back(&types);
  if (integrated_types_) sets.push_back(&*integrated_types_);
  for (auto& v : velocities_) sets.push_back(&v.types);
  for (auto& [id, compute] : computes_) sets.push_back(&compute.types);
  for (auto& f : force_fixes_) sets.push_back(&f.types);
  for (auto& d : dumps_) sets.push_back(&d.types);
  if (outlet_) sets.push_back(&outlet_->types);
  if (excluded_) sets.push_back(&excluded_->types);
  return sets;
}

int SceneBuilder::new_kdem_type(int from, bool joins) {
  lammps_types_.push_back(lammps_type(from));
  const int type = static_cast<int>(lammps_types_.size()) - 1;
  if (joins)
    for (std::set<int>* set : type_sets())
      if (set->count(from)) set->insert(type);
  return type;
}

// The kdem type of atoms create_atoms makes of LAMMPS type T: the newest of T's
// if no group, fix, compute or velocity names it yet, else a new one.
int SceneBuilder::type_for_new_atoms(int type) {
  const std::set<int> types = kdem_types(type);
  const int newest = *types.rbegin();
  for (std::set<int>* set : type_sets())
    if (set->count(newest)) return new_kdem_type(newest, false);
  return newest;
}

void SceneBuilder::group(const Command& c) {
  const auto& w = c.words;
  if (w.size() < 4 || (w[2] != "type" && w[2] != "region"))
    refuse(c, "kdem takes group NAME type T ... and group NAME region R");
  if (w[1] == "all") refuse(c, "the group all holds every atom already");
  if (w[2] == "type") {
    for (std::size_t k = 3; k < w.size(); ++k) {
      const auto type = static_cast<int>(whole(c, w[k], 1, 1000000));
      if (box_ && type > atom_types_)
        refuse(c, "type " + w[k] + " is not one of the box's (create_box made types 1 to " +
                      std::to_string(atom_types_) + ")");
      for (int t : kdem_types(type)) groups_[w[1]].insert(t);
    }
    return;
  }
  if (w.size() != 4) refuse(c, "kdem takes group NAME region R");
  if (!box_)
    refuse(c,
           "kdem groups by region the atoms the script makes (create_atoms); the atoms of a read_data file "
           "are grouped by type: give them types of their own (group NAME type T)");
  group_region(c, w[1], region_block(c, w[3]));
}

// The atoms inside `region` now join the group: a kdem type wholly inside joins
// it, one partly inside is split, its atoms inside given a new kdem type.
void SceneBuilder::group_region(const Command& c, const std::string& name, const Block& region) {
  std::map<int, int> inside, outside;  // atoms of each kdem type
  for (const Atom& a : atoms_) ++(block_match(region, a.x) ? inside : outside)[a.type];
  if (inside.empty())
    refuse(c, "group " + name + ": no atom is inside region " + c.words[3] +
                  " (kdem keeps no empty group: its fixes and computes would take it for every atom)");
  std::set<int>& group = groups_[name];
  for (const auto& [type, count] : inside) {
    if (!outside.count(type)) {
      group.insert(type);
      continue;
    }
    const int split = new_kdem_type(type, true);
    for (Atom& a : atoms_)
      if (a.type == type && block_match(region, a.x)) a.type = split;
    group.insert(split);
  }
}

}  // namespace kdem::lammps
