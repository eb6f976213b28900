#include "kdem/scene.hpp"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <limits>
#include <sstream>

#include "kdem/errors.hpp"
#include "kdem/lammps_scene.hpp"
#include "lammps/scene_words.hpp"

namespace kdem::lammps {

namespace {

using detail::expect_value;
using detail::expect_words;
using detail::number;
using detail::refuse;
using detail::whole;

// One printf conversion of a double (%[flags][width][.precision] e, f or g),
// checked: it is handed to snprintf.
std::string float_format(const Command& c, const std::string& format) {
  std::size_t k = 1;
  const auto digits = [&] {
    const std::size_t from = k;
    while (k < format.size() && k - from < 2 && std::isdigit(static_cast<unsigned char>(format[k]))) ++k;
  };
  if (format.empty() || format[0] != '%') refuse(c, "format float takes one %...e, %...f or %...g");
  while (k < format.size() && std::string("-+ 0#").find(format[k]) != std::string::npos && k < 6) ++k;
  digits();
  if (k < format.size() && format[k] == '.') {
    ++k;
    digits();
  }
  if (k + 1 != format.size() || std::string("eEfgG").find(format[k]) == std::string::npos)
    refuse(c,
           "format float takes one %...e, %...f or %...g (flags, width and precision of 2 digits at most)");
  return format;
}

}  // namespace

const std::set<std::string>& SceneBuilder::commands() {
  static const std::set<std::string> names = {
      "units",       "atom_style",   "dimension",     "boundary",     "newton",        "comm_modify",
      "read_data",   "group",        "neighbor",      "neigh_modify", "pair_style",    "pair_coeff",
      "timestep",    "fix",          "region",        "thermo",       "thermo_modify", "dump",
      "dump_modify", "thermo_style", "unfix",         "create_box",   "create_atoms",  "delete_atoms",
      "set",         "compute",      "uncompute",     "velocity",     "undump",        "comm_style",
      "processors",  "balance",      "compute_modify"};
  return names;
}

const std::set<std::string>& SceneBuilder::thermo_keywords() {
  static const std::set<std::string> names = {"step", "elapsed", "elaplong", "dt",  "time", "atoms",
                                              "ke",   "pe",      "etotal",   "cpu", "vol"};
  return names;
}

void SceneBuilder::begin_runs(const Command& run) {
  running_ = true;
  if (neighbor_delay_ > 0)
    notices_.push_back(run.where() + ": run: LAMMPS waits " + std::to_string(neighbor_delay_) +
                       " steps after a neighbour-list build before it checks the next (neigh_modify delay, "
                       "10 unless given); kdem checks every step (delay 0): the same forces unless LAMMPS "
                       "misses a contact, but a lost atom may go at another step");
  for (const Dump& d : dumps_) check_loads(run, d);
  if (!thermo_.custom)
    notices_.push_back(run.where() +
                       ": run: no thermo output (kdem writes thermo_style custom only: LAMMPS' default style "
                       "needs the virial for press)");
}

bool SceneBuilder::moves(int type) const {
  return !frozen_types_.count(type) && (!integrated_types_ || integrated_types_->count(type));
}

std::vector<std::string> SceneBuilder::wall_ids() const {
  std::vector<std::string> ids;
  for (const Wall& w : walls_) ids.push_back(w.id);
  return ids;
}

// Between runs a running engine can lose a wall and gain or lose its outlet; the
// rest of the set-up is fixed at the first run.
void SceneBuilder::check_while_running(const Command& c) const {
  const auto& w = c.words;
  const std::string& name = w[0];
  if (name == "thermo" || name == "thermo_style" || name == "thermo_modify" || name == "region" ||
      name == "compute" || name == "uncompute" || name == "compute_modify" || name == "dump" ||
      name == "dump_modify" || name == "undump")
    return;
  if (name == "fix" && w.size() > 3 && (w[3] == "evaporate" || w[3] == "gravity" || w[3] == "balance"))
    return;
  if (name == "balance") return;
  if (name == "unfix" && w.size() == 2) {
    const auto it = fixes_.find(w[1]);
    if (it == fixes_.end() || it->second == "wall/gran" || it->second == "evaporate" ||
        it->second == "gravity" || it->second == "balance")
      return;
    refuse(c, "after the first run kdem lammps can unfix walls, gravity and the outlet only (so far), not " +
                  it->second);
  }
  refuse(c,
         "after the first run kdem lammps changes walls (unfix), gravity (fix gravity, unfix), the outlet "
         "(fix evaporate, unfix), dumps and thermo output only (so far)");
}

std::set<int> SceneBuilder::group_types(const Command& c, const std::string& group) const {
  if (group == "all") return {};
  const auto it = groups_.find(group);
  if (it == groups_.end())
    refuse(c, "no group " + group + " (make it first: group NAME type T ..., or group NAME region R)");
  return it->second;
}

void SceneBuilder::command(const Command& c, Interpreter& interpreter) {
  const auto& w = c.words;
  const std::string& name = w[0];
  if (running_) check_while_running(c);
  if (name == "units") return units(c);
  if (name == "comm_style" || name == "processors" || name == "balance")
    return notices_.push_back(c.where() + ": " + name +
                              ": kdem runs on one process: this changes where LAMMPS computes, not what"),
           void();
  if (name == "atom_style")
    return expect_words(c, 2, "atom_style sphere"), expect_value(c, 1, "sphere", "kdem's atoms are spheres");
  if (name == "dimension") return expect_words(c, 2, "dimension 3"), expect_value(c, 1, "3", "kdem is 3-d");
  if (name == "boundary") {
    expect_words(c, 4, "boundary f f f");
    for (int d = 1; d <= 3; ++d) expect_value(c, d, "f", "kdem's boxes are fixed (f) in every direction");
    return;
  }
  if (name == "newton") return;  // where a pair's force is summed: the same forces either way
  if (name == "comm_modify") return comm_modify(c);
  if (name == "read_data") {
    expect_words(c, 2, "read_data FILE");
    if (box_ || !data_file_.empty())
      refuse(c, "kdem lammps takes the atoms of one read_data, or of create_box and create_atoms (not both)");
    data_file_ = (dir_ / w[1]).lexically_normal().string();
    return;
  }
  if (name == "group") return group(c);
  if (name == "neighbor") {
    expect_words(c, 3, "neighbor SKIN bin|multi");
    if (w[2] != "bin" && w[2] != "multi") refuse(c, "kdem takes neighbor SKIN bin|multi");
    number(c, w[1]);
    skin_ = w[1];
    neighbor_multi_ = w[2] == "multi";
    if (w[2] == "multi")
      notices_.push_back(
          c.where() +
          ": neighbor multi: kdem bins by the largest sphere, as it always does (its lists hold "
          "the pairs LAMMPS' multi lists hold)");
    return;
  }
  if (name == "neigh_modify") return neigh_modify(c);
  if (name == "pair_style") return pair_style(c);
  if (name == "pair_coeff") {
    expect_words(c, 3, "pair_coeff * *");
    if (w[1] != "*" || w[2] != "*")
      refuse(c, "gran/" + (pair_law_.empty() ? std::string("hertz/history") : pair_law_) +
                    " has one set of coefficients: pair_coeff * *");
    pair_coeff_ = true;
    return;
  }
  if (name == "timestep") return expect_words(c, 2, "timestep DT"), number(c, w[1]), void(dt_ = w[1]);
  if (name == "fix") return fix(c);
  if (name == "region") return region(c);
  if (name == "create_box") return create_box(c);
  if (name == "create_atoms") return create_atoms(c, interpreter);
  if (name == "delete_atoms") return delete_atoms(c);
  if (name == "set") return set_atoms(c);
  if (name == "thermo" || name == "thermo_style" || name == "thermo_modify") return thermo_command(c);
  if (name == "unfix") return unfix(c);
  if (name == "compute" || name == "uncompute") return compute(c);
  if (name == "compute_modify") return compute_modify(c);
  if (name == "velocity") return velocity(c);
  if (name == "dump" || name == "dump_modify" || name == "undump") return dump(c);
  refuse(c, "not a command kdem runs (docs/lammps.md lists them)");
}

void SceneBuilder::thermo_command(const Command& c) {
  const auto& w = c.words;
  if (w[0] == "thermo") {
    expect_words(c, 2, "thermo N");
    const double every = number(c, w[1]);
    if (every < 0 || every != std::floor(every) || every > 1e12) refuse(c, "thermo N takes a whole N >= 0");
    thermo_.every = static_cast<long>(every);
    return;
  }
  if (w[0] == "thermo_style") {
    if (w.size() < 3 || w[1] != "custom")
      refuse(c,
             "kdem writes thermo_style custom only (the default style's press needs the virial, which "
             "kdem does not compute)");
    for (std::size_t k = 2; k < w.size(); ++k)
      if (!thermo_keywords().count(w[k]) && w[k].rfind("c_", 0) != 0 && w[k].rfind("v_", 0) != 0)
        refuse(c, "thermo keyword " + w[k] +
                      " is not one kdem writes (step, elapsed, elaplong, dt, time, atoms, ke, pe, etotal, "
                      "cpu, vol, c_ID, v_NAME)");
    // As LAMMPS: a new thermo style has thermo_modify's defaults again.
    const long every = thermo_.every;
    thermo_ = Thermo{};
    thermo_.every = every;
    thermo_.custom = true;
    thermo_.columns.assign(w.begin() + 2, w.end());
    return;
  }
  // thermo_modify: lost (ignore and warn: atoms leaving the box are deleted at the
  // next list build, as LAMMPS' exchange deletes them; error: kdem stops there),
  // norm, flush, format float.
  for (std::size_t k = 1; k < w.size(); k += 2) {
    const std::string value = k + 1 < w.size() ? w[k + 1] : "";
    if (w[k] == "format" && value == "float" && k + 2 < w.size()) {
      thermo_.float_format = float_format(c, w[k + 2]);
      ++k;
      continue;
    }
    if (w[k] == "lost" && (value == "ignore" || value == "warn" || value == "error")) {
      thermo_.lost = value;
      continue;
    }
    if (w[k] == "flush" && (value == "yes" || value == "no")) {
      thermo_.flush = value == "yes";
      continue;
    }
    if (w[k] == "norm" && (value == "yes" || value == "no")) {
      thermo_.norm = value == "yes";
      continue;
    }
    refuse(
        c,
        "kdem takes thermo_modify lost ignore|warn|error, norm yes|no, flush yes|no and format float FORMAT");
  }
}

// unfix ID: the fix's effect goes; walls and the outlet also between runs
// (check_while_running), as a running engine can drop them.
void SceneBuilder::unfix(const Command& c) {
  expect_words(c, 2, "unfix ID");
  const auto it = fixes_.find(c.words[1]);
  if (it == fixes_.end()) refuse(c, "no fix " + c.words[1]);
  const std::string style = it->second;
  fixes_.erase(it);
  force_fixes_.erase(std::remove_if(force_fixes_.begin(), force_fixes_.end(),
                                    [&](const ForceFix& f) { return f.id == c.words[1]; }),
                     force_fixes_.end());
  if (style == "wall/gran") {
    for (auto w = walls_.begin(); w != walls_.end(); ++w)
      if (w->id == c.words[1]) {
        walls_.erase(w);
        break;
      }
  } else if (style == "evaporate") {
    outlet_.reset();
  } else if (style == "gravity") {
    gravity_ = {0, 0, 0};
  } else if (style == "nve/sphere") {
    integrated_ = false;
    integrated_types_ = std::set<int>{};
  } else if (style != "balance") {
    refuse(c, "kdem cannot unfix " + style + " (its types stay frozen)");
  }
}

namespace {
// A granular style of LAMMPS' classic family: "hertz/history", "hooke/history" or
// "hooke" (the pair style without its "gran/"), else "".
std::string granular_law(const std::string& style) {
  for (const char* law : {"hertz/history", "hooke/history", "hooke"})
    if (style == law) return law;
  return "";
}

// gamma_t as the law takes it: 0 for dampflag 0 (LAMMPS zeroes it, whatever it
// says), half of gamma_n for NULL, else the number given.
std::string tangential_damping(const std::string& gamma_n, const std::string& gamma_t,
                               const std::string& flag) {
  if (flag == "0") return "0";
  if (gamma_t != "NULL") return gamma_t;
  char half[40];
  std::snprintf(half, sizeof half, "%.17g", 0.5 * std::stod(gamma_n));
  return half;
}
}  // namespace

// units lj or si: the granular styles take their coefficients as given in
// either, and si changes LAMMPS' defaults (timestep 1e-8, skin 0.001, thermo norm
// no), which kdem then takes too. Before the box, as LAMMPS asks.
void SceneBuilder::units(const Command& c) {
  expect_words(c, 2, "units lj|si");
  if (c.words[1] != "lj" && c.words[1] != "si") refuse(c, "kdem runs in lj or si units");
  if (box_ || !data_file_.empty()) refuse(c, "units after the box is defined (LAMMPS refuses it too)");
  units_ = c.words[1];
  dt_ = units_ == "lj" ? "0.005" : "1e-08";
  skin_ = units_ == "lj" ? "0.3" : "0.001";
}

// comm_modify: vel yes (granular pairs need the ghosts' velocities: LAMMPS
// refuses a run without it), and mode, group all and cutoff, which change what
// LAMMPS communicates between processes, not what it computes.
void SceneBuilder::comm_modify(const Command& c) {
  const auto& w = c.words;
  const std::string form = "comm_modify [mode single|multi] [group all] [cutoff X] vel yes";
  if (w.size() < 3 || w.size() % 2 == 0) refuse(c, "kdem takes " + form);
  for (std::size_t k = 1; k < w.size(); k += 2) {
    const std::string &key = w[k], &value = w[k + 1];
    if (key == "vel") {
      if (value != "yes") refuse(c, "granular pairs need vel yes");
    } else if (key == "mode" && (value == "single" || value == "multi")) {
      if (value == "multi" && !neighbor_multi_)
        refuse(c, "comm mode multi needs neighbor SKIN multi before it (LAMMPS refuses it too)");
    } else if (key == "group" && value == "all") {
    } else if (key == "cutoff") {
      number(c, value);
    } else {
      refuse(c, "kdem takes " + form + " (not " + key + " " + value + ")");
    }
  }
  if (w.size() > 3)
    notices_.push_back(c.where() +
                       ": comm_modify: kdem runs on one process: mode, group and cutoff change "
                       "where LAMMPS computes, not what");
}

// neigh_modify delay D, every N, check yes|no, exclude group G G, in any order,
// each keeping the others' values (LAMMPS' defaults: delay 10, every 1, check
// yes). kdem rebuilds when a sphere has moved half the skin, checked every step:
// every 1 and check yes are what it does, and a delay is noted at the first run
// (begin_runs). exclude of the frozen group with itself is what kdem does anyway
// (frozen pairs exert nothing).
void SceneBuilder::neigh_modify(const Command& c) {
  const auto& w = c.words;
  const std::string form = "neigh_modify [delay D] [every 1] [check yes] [exclude group FROZEN FROZEN]";
  if (w.size() < 3) refuse(c, "kdem takes " + form);
  for (std::size_t k = 1; k < w.size(); k += 2) {
    if (k + 1 >= w.size()) refuse(c, "kdem takes " + form + " (" + w[k] + " without its value)");
    const std::string &key = w[k], &value = w[k + 1];
    if (key == "delay") {
      neighbor_delay_ = static_cast<long>(whole(c, value, 0, 1000000000));
    } else if (key == "every" && value == "1") {
    } else if (key == "check" && value == "yes") {
    } else if (key == "exclude" && value == "group" && k + 3 < w.size() && w[k + 2] == w[k + 3]) {
      excluded_ = Excluded{w[k + 2], group_types(c, w[k + 2])};
      k += 2;
    } else {
      refuse(c, "kdem takes " + form + " (not " + key + " " + value +
                    "): it rebuilds when a sphere moved half the skin, checked every step");
    }
  }
}

// compute_modify thermo_temp dynamic/dof yes|no: whether thermo's temperature
// (so ke, its temperature times dof / 2) counts the atoms at each line or, LAMMPS'
// default, those at the run's start: with none there ke stays 0 (a pour).
void SceneBuilder::compute_modify(const Command& c) {
  const auto& w = c.words;
  if (w.size() != 4 || w[1] != "thermo_temp" || (w[2] != "dynamic/dof" && w[2] != "dynamic") ||
      (w[3] != "yes" && w[3] != "no"))
    refuse(c, "kdem takes compute_modify thermo_temp dynamic/dof yes|no (thermo's own temperature)");
  thermo_temp_dynamic_ = w[3] == "yes";
}

void SceneBuilder::pair_style(const Command& c) {
  const auto& w = c.words;
  const std::string form =
      "gran/hertz/history|gran/hooke/history|gran/hooke kn kt|NULL gamma_n gamma_t|NULL mu dampflag";
  if (w.size() < 2 || w[1].rfind("gran/", 0) != 0 || granular_law(w[1].substr(5)).empty())
    refuse(c, "kdem's pair styles are " + form);
  if (w.size() != 8) refuse(c, "kdem takes pair_style " + form + " (no limit_damping)");
  for (int k : {2, 4, 6}) number(c, w[k]);
  for (int k : {3, 5})
    if (w[k] != "NULL") number(c, w[k]);
  if (w[7] != "0" && w[7] != "1") refuse(c, "dampflag is 0 or 1");
  const std::string gamma_t = tangential_damping(w[4], w[5], w[7]);
  pair_law_ = granular_law(w[1].substr(5));
  pair_ = std::array<std::string, 5>{w[2], w[3], w[4], gamma_t, w[6]};
}

// fix gravity's three styles, with LAMMPS' arithmetic (fix_gravity.cpp
// set_acceleration, 3D): the unit vector of the direction times the magnitude.
void SceneBuilder::gravity_fix(const Command& c) {
  const auto& w = c.words;
  const std::string form = "fix ID GROUP gravity MAGNITUDE vector X Y Z|chute ANGLE|spherical PHI THETA";
  if (w.size() < 6) refuse(c, "kdem takes " + form);
  const double mag = number(c, w[4]);
  std::array<double, 3> unit{};
  if (w[5] == "vector") {
    if (w.size() != 9) refuse(c, "kdem takes " + form);
    const double x = number(c, w[6]), y = number(c, w[7]), z = number(c, w[8]);
    const double length = std::sqrt(x * x + y * y + z * z);
    if (!(length > 0)) refuse(c, "the gravity vector is zero");
    unit = {x / length, y / length, z / length};
  } else if (w[5] == "chute" || w[5] == "spherical") {
    if (w.size() != (w[5] == "chute" ? 7u : 8u)) refuse(c, "kdem takes " + form);
    // chute ANGLE: phi 0, theta 180 - ANGLE (LAMMPS: the angle from vertical, in x-z).
    const double phi = w[5] == "chute" ? 0.0 : number(c, w[6]);
    const double theta = w[5] == "chute" ? 180.0 - number(c, w[6]) : number(c, w[7]);
    const double degree2rad = 3.14159265358979323846 / 180.0;
    unit = {std::sin(degree2rad * theta) * std::cos(degree2rad * phi),
            std::sin(degree2rad * theta) * std::sin(degree2rad * phi), std::cos(degree2rad * theta)};
  } else {
    refuse(c, "kdem takes " + form + " (not " + w[5] + ")");
  }
  gravity_ = {mag * unit[0], mag * unit[1], mag * unit[2]};
}

void SceneBuilder::fix(const Command& c) {
  const auto& w = c.words;
  if (w.size() < 4) refuse(c, "fix ID GROUP STYLE ...");
  const std::string& style = w[3];
  const std::set<int> types = group_types(c, w[2]);
  const auto existing = fixes_.find(w[1]);
  // LAMMPS replaces a fix that is defined again with its own style, in its place.
  if (existing != fixes_.end() && (existing->second != "gravity" || style != "gravity"))
    refuse(c, "fix " + w[1] + " exists: kdem replaces a gravity fix by a gravity fix only (unfix it first)");
  if (style == "gravity")
    for (const auto& [id, s] : fixes_)
      if (s == "gravity" && id != w[1])
        refuse(c, "fix " + id + " is a gravity fix already: kdem has one (unfix it, or define " + id +
                      " again)");
  fix_style(c);
  fixes_[w[1]] = style;
  if (existing != fixes_.end()) {
    for (ForceFix& f : force_fixes_)
      if (f.id == w[1]) f.types = types;
    return;
  }
  if (style == "gravity" || style == "wall/gran") {
    bool after_freeze = false;
    for (const auto& [id, s] : fixes_) after_freeze = after_freeze || s == "freeze";
    force_fixes_.push_back({w[1], types, after_freeze});
  }
}

std::string SceneBuilder::force_gap(int type) const {
  const bool integrated = integrated_ && (!integrated_types_ || integrated_types_->count(type));
  const std::string t = type_name(type);
  if (excluded_ && moves(type) && (excluded_->types.empty() || excluded_->types.count(type)))
    return "neigh_modify exclude group " + excluded_->group + " " + excluded_->group + " holds " + t +
           ", which moves: LAMMPS leaves out the contacts between the group's atoms, kdem computes every "
           "contact of a moving atom (exclude a frozen group only)";
  for (const ForceFix& f : force_fixes_) {
    const bool reaches = f.types.empty() || f.types.count(type);
    if (moves(type) && !reaches)
      return "fix " + f.id + " leaves out " + t +
             ", which moves: kdem applies gravity and walls to every moving atom (give the fix a group that "
             "holds every moving atom, or all)";
    if (frozen(type) && integrated && reaches && f.after_freeze)
      return "fix " + f.id + " comes after the freeze of " + t +
             ", which fix nve/sphere integrates: LAMMPS adds its force after freeze has zeroed theirs, so "
             "they "
             "move, and kdem's frozen atoms never do (define it before the freeze, or integrate only the "
             "moving "
             "atoms)";
  }
  return "";
}

std::string SceneBuilder::outlet_gap(const HostParticles& atoms) const {
  if (!outlet_) return "";
  const Outlet& o = *outlet_;
  const double below_y = std::stod(o.below_y);
  for (std::size_t i = 0; i < atoms.size(); ++i) {
    const int type = atoms.type[i];
    const bool held = o.types.empty() || o.types.count(type);
    if (moves(type) && !held)
      return "fix " + o.id + " (" + o.where + ") leaves out " + type_name(type) +
             ", which moves: kdem's outlet removes every moving atom below y = " + o.below_y +
             " (give the fix a group that holds every moving atom, or all)";
    if (frozen(type) && held && atoms.x[i][1] < below_y)
      return "fix " + o.id + " (" + o.where + ") holds frozen atoms of " + type_name(type) +
             " below y = " + o.below_y +
             ": LAMMPS deletes them, kdem's outlet keeps frozen atoms (leave the frozen atoms out of its "
             "group, or lower the region)";
  }
  return "";
}

void SceneBuilder::fix_style(const Command& c) {
  const auto& w = c.words;
  const std::string& style = w[3];
  const std::set<int> types = group_types(c, w[2]);
  if (style == "balance") {
    notices_.push_back(c.where() +
                       ": fix balance: kdem runs on one process: it changes where LAMMPS computes, "
                       "not what");
    return;
  }
  if (style == "freeze") {
    expect_words(c, 4, "fix ID GROUP freeze");
    if (types.empty()) refuse(c, "freezing every atom leaves nothing to run");
    frozen_types_.insert(types.begin(), types.end());
    return;
  }
  if (style == "nve/sphere") {
    expect_words(c, 4, "fix ID GROUP nve/sphere");
    for (int t : types)
      if (frozen_types_.count(t)) refuse(c, "the integrated group holds frozen type " + std::to_string(t));
    integrated_ = true;
    if (types.empty())
      integrated_types_.reset();  // the group all
    else if (integrated_types_)
      integrated_types_->insert(types.begin(), types.end());
    return;
  }
  if (style == "gravity") return gravity_fix(c);
  if (style == "wall/gran") {
    if (w.size() != 14 || granular_law(w[4]).empty())
      refuse(c,
             "kdem takes fix ID GROUP wall/gran hertz/history|hooke/history|hooke kn kt|NULL gamma_n "
             "gamma_t|NULL mu dampflag xplane|yplane|zplane LO|NULL HI|NULL");
    const std::string& plane = w[11];
    if (plane != "xplane" && plane != "yplane" && plane != "zplane") refuse(c, "kdem's walls are planes");
    Wall wall;
    wall.id = w[1];
    wall.plane = plane[0];
    wall.lo = w[12] == "NULL" ? "" : w[12];
    wall.hi = w[13] == "NULL" ? "" : w[13];
    wall.kn = w[5];
    wall.kt = w[6] == "NULL" ? "" : w[6];
    wall.gamma_n = w[7];
    wall.law = granular_law(w[4]);
    number(c, w[7]);
    if (w[8] != "NULL") number(c, w[8]);
    if (w[10] != "0" && w[10] != "1") refuse(c, "dampflag is 0 or 1");
    wall.gamma_t = tangential_damping(w[7], w[8], w[10]);
    wall.mu = w[9];
    for (const std::string* v : {&wall.lo, &wall.hi, &wall.kt})
      if (!v->empty()) number(c, *v);
    for (const std::string* v : {&wall.kn, &wall.gamma_n, &wall.gamma_t, &wall.mu}) number(c, *v);
    walls_.push_back(wall);
    return;
  }
  if (style == "evaporate") {
    // Every step, up to N atoms in the region: with N above the atoms that can be
    // there in a step, every one, which is kdem's outlet.
    if (w.size() != 8 || w[4] != "1") refuse(c, "kdem takes fix ID GROUP evaporate 1 N REGION SEED");
    const auto region = regions_.find(w[6]);
    if (region == regions_.end()) refuse(c, "no region " + w[6]);
    const auto& b = region->second;
    if (b[0] != "INF" || b[1] != "INF" || b[2] != "INF" || b[4] != "INF" || b[5] != "INF")
      refuse(c,
             "kdem's outlet is everything below a height: region ID block INF INF INF Y INF INF units box");
    number(c, b[3]);
    const long most = static_cast<long>(whole(c, w[5], 1, std::numeric_limits<int>::max()));
    outlet_ = Outlet{w[1], c.where(), b[3], types, most};
    return;
  }
  refuse(c, "fix style " + style +
                " is not one kdem has (freeze, nve/sphere, gravity, wall/gran, evaporate, balance)");
}

const std::vector<std::string>& SceneBuilder::dump_columns() {
  static const std::vector<std::string> columns = {
      "id",     "type",   "x",        "y",    "z",  "vx", "vy", "vz",  "omegax", "omegay",
      "omegaz", "radius", "diameter", "mass", "fx", "fy", "fz", "tqx", "tqy",    "tqz"};
  return columns;
}

bool SceneBuilder::Dump::loads() const {
  static const std::set<std::string> loads = {"fx", "fy", "fz", "tqx", "tqy", "tqz"};
  return std::any_of(columns.begin(), columns.end(), [](const std::string& c) { return loads.count(c) > 0; });
}

// LAMMPS' freeze zeroes its atoms' force and torque in post_force, in fix
// order: a gravity or wall fix after it adds its force to the frozen atoms' f,
// while kdem's frozen atoms carry none. A dump of their forces would differ.
void SceneBuilder::check_loads(const Command& c, const Dump& d) const {
  if (!d.loads()) return;
  for (int t : frozen_types_) {
    if (!d.types.empty() && !d.types.count(t)) continue;
    for (const ForceFix& f : force_fixes_)
      if (f.after_freeze && (f.types.empty() || f.types.count(t)))
        refuse(c,
               "dump " + d.id + " (" + d.where + ") writes forces, and fix " + f.id +
                   " comes after the freeze of " + type_name(t) +
                   ": LAMMPS adds its force to the frozen atoms' f after freeze zeroed it, kdem's frozen "
                   "atoms carry none (define the fix before the freeze, give it the moving atoms' group, or "
                   "leave the frozen atoms out of the dump)");
  }
}

SceneBuilder::Dump* SceneBuilder::find_dump(const Command& c, const std::string& id) {
  for (Dump& d : dumps_)
    if (d.id == id) return &d;
  refuse(c, "no dump " + id);
}

// dump ID GROUP custom N FILE COLUMNS... | undump ID | dump_modify ID ...
void SceneBuilder::dump(const Command& c) {
  const auto& w = c.words;
  if (w[0] == "undump") {
    expect_words(c, 2, "undump ID");
    const Dump* d = find_dump(c, w[1]);
    dumps_.erase(dumps_.begin() + (d - dumps_.data()));
    return;
  }
  if (w[0] == "dump_modify") return dump_modify(c);
  const std::string form =
      "dump ID GROUP custom N FILE COLUMNS (of id type x y z vx vy vz omegax omegay "
      "omegaz radius diameter mass fx fy fz tqx tqy tqz)";
  if (w.size() < 7 || w[3] != "custom") refuse(c, "kdem takes " + form);
  for (const Dump& d : dumps_)
    if (d.id == w[1]) refuse(c, "dump " + w[1] + " exists (LAMMPS' dump IDs are unique: undump it first)");
  Dump d;
  d.id = w[1];
  d.types = group_types(c, w[2]);
  d.every = static_cast<long>(whole(c, w[4], 1, 1000000000000));
  d.file = w[5];
  for (const Dump& other : dumps_)
    if (other.file == d.file) refuse(c, "dump " + other.id + " writes " + d.file + " already");
  for (std::size_t k = 6; k < w.size(); ++k) {
    const auto& known = dump_columns();
    if (std::find(known.begin(), known.end(), w[k]) == known.end())
      refuse(c, "dump column '" + w[k] + "' is not one kdem writes (" + form + ")");
    d.columns.push_back(w[k]);
  }
  d.where = c.where();
  if (running_) check_loads(c, d);
  dumps_.push_back(d);
}

void SceneBuilder::note_unsorted_dumps() {
  for (Dump& d : dumps_)
    if (!d.sorted && !d.noted) {
      d.noted = true;
      notices_.push_back(
          d.where + ": dump " + d.id +
          ": kdem writes its rows sorted by id (LAMMPS' own order, without dump_modify sort id, "
          "is its atoms' order in memory, which no other code repeats)");
    }
}

// dump_modify ID sort id|off, format float FMT (float_format's).
void SceneBuilder::dump_modify(const Command& c) {
  const auto& w = c.words;
  if (w.size() < 4) refuse(c, "kdem takes dump_modify ID sort id|off, format float FMT");
  Dump& d = *find_dump(c, w[1]);
  for (std::size_t k = 2; k < w.size();) {
    if (w[k] == "sort" && k + 1 < w.size() && (w[k + 1] == "id" || w[k + 1] == "off")) {
      d.sorted = w[k + 1] == "id";
      k += 2;
    } else if (w[k] == "format" && k + 2 < w.size() && w[k + 1] == "float") {
      d.float_format = float_format(c, w[k + 2]);
      k += 3;
    } else {
      refuse(c, "kdem takes dump_modify ID sort id|off, format float FMT (not " + w[k] + ")");
    }
  }
}

std::string SceneBuilder::scene_toml(long steps, const std::string& out_dir) const {
  if (data_file_.empty() && !box_)
    throw InputError(
        "the script's run has no atoms: kdem lammps needs a read_data, or create_box and "
        "create_atoms, first");
  if (box_ && atoms_.empty()) throw InputError("the script's run has no atoms: its create_atoms made none");
  if (!pair_ || !pair_coeff_)
    throw InputError(
        "the script's run has no pair_style gran/... (hertz/history, hooke/history, hooke) and pair_coeff");
  if (!integrated_) throw InputError("the script's run integrates nothing: give fix ID GROUP nve/sphere");
  std::ostringstream os;
  os << "[run]\ndt = " << dt_ << "\nsteps = " << steps << "\nseed = 1\n\n";
  const std::string data =
      box_ ? (std::filesystem::path(out_dir) / atoms_file_).lexically_normal().string() : data_file_;
  os << "[particles]\ndata = " << toml_string(data) << "\n";
  if (!frozen_types_.empty()) {
    os << "frozen_types = [";
    for (auto it = frozen_types_.begin(); it != frozen_types_.end(); ++it)
      os << (it == frozen_types_.begin() ? "" : ", ") << *it;
    os << "]\n";
  }
  const auto& p = *pair_;
  os << "\n[contact]\nlaw = \"" << pair_law_ << "\"\nkn = " << p[0] << "\n"
     << (p[1] == "NULL" ? "" : "kt = " + p[1] + "\n");
  os << "gamma_n = " << p[2] << "\ngamma_t = " << p[3] << "\nmu = " << p[4] << "\n\n";
  char g[160];
  std::snprintf(g, sizeof g, "[gravity]\ng = [%.17g, %.17g, %.17g]\n\n", gravity_[0], gravity_[1],
                gravity_[2]);
  os << g;
  for (const Wall& w : walls_) {
    os << "[[walls]]\nplane = \"" << w.plane << "\"\nlaw = \"" << w.law << "\"\n";
    if (!w.lo.empty()) os << "lo = " << w.lo << "\n";
    if (!w.hi.empty()) os << "hi = " << w.hi << "\n";
    os << "mu = " << w.mu << "\nkn = " << w.kn << "\n";
    if (!w.kt.empty()) {
      os << "kt = " << w.kt << "\n";
    } else if (p[1] != "NULL") {  // NULL is 2/7 of the wall's own kn, not the pair's kt
      char kt[40];
      std::snprintf(kt, sizeof kt, "%.17g",
                    2.0 / 7.0 * std::stod(w.kn));  // kdem's default, as [contact] gives
      os << "kt = " << kt << "\n";
    }
    os << "gamma_n = " << w.gamma_n << "\ngamma_t = " << w.gamma_t << "\n\n";
  }
  const bool lost = thermo_.lost != "error";  // ignore, warn: LAMMPS deletes the lost atoms
  if (outlet_ || lost) {
    os << "[outlet]\n";
    if (outlet_) os << "below_y = " << outlet_->below_y << "\n";
    if (lost) os << "lost = true\n";
    os << "\n";
  }
  os << "[neighbor]\nskin = " << skin_ << "\nrebuild_every = 0\n\n";
  os << "[output]\ndir = " << toml_string(out_dir) << "\n";
  if (!dumps_.empty())  // kdem run writes its own columns (id type x y z vx vy vz omega)
    os << "dump = " << toml_string(dumps_.front().file) << "\ndump_every = " << dumps_.front().every << "\n";
  return os.str();
}

}  // namespace kdem::lammps
