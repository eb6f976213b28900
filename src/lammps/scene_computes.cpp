// compute and uncompute, and the engine values a formula or a thermo column
// names (SceneBuilder::engine_value): thermo keywords, c_ID, group functions.
#include <cctype>

#include "kdem/errors.hpp"
#include "kdem/lammps_scene.hpp"
#include "lammps/scene_words.hpp"

namespace kdem::lammps {

using detail::expect_words;
using detail::refuse;

// compute ID GROUP ke | erotate/sphere: sums a running engine can give at any
// step (a compute changes no physics, so it may come between runs too).
void SceneBuilder::compute(const Command& c) {
  const auto& w = c.words;
  if (w[0] == "uncompute") {
    expect_words(c, 2, "uncompute ID");
    if (!computes_.erase(w[1])) refuse(c, "no compute " + w[1]);
    return;
  }
  expect_words(c, 4, "compute ID GROUP ke|erotate/sphere");
  if (w[3] != "ke" && w[3] != "erotate/sphere")
    refuse(c, "compute style " + w[3] + " is not one kdem computes (ke, erotate/sphere)");
  if (computes_.count(w[1])) refuse(c, "compute " + w[1] + " is defined already (uncompute it first)");
  for (char ch : w[1])
    if (!std::isalnum(static_cast<unsigned char>(ch)) && ch != '_')
      refuse(c, "a compute ID has letters, digits and underscores only");
  computes_[w[1]] = Compute{w[3], group_types(c, w[2])};
}

// count(G), count(G,R), mass(G), mass(G,R): the group (and region) inside.
static bool split_group_function(const std::string& text, std::string& name, std::string& group,
                                 std::string& region) {
  const std::size_t open = text.find('(');
  if (open == std::string::npos || text.back() != ')') return false;
  name = text.substr(0, open);
  const std::string inside = text.substr(open + 1, text.size() - open - 2);
  const std::size_t comma = inside.find(',');
  group = inside.substr(0, comma);
  region = comma == std::string::npos ? "" : inside.substr(comma + 1);
  return true;
}

SceneBuilder::EngineValue SceneBuilder::engine_value(const std::string& text) const {
  const auto fail = [&](const std::string& why) { throw InputError(text + ": " + why); };
  EngineValue value;
  value.text = text;
  if (thermo_keywords().count(text)) return value;
  if (text.rfind("c_", 0) == 0) {
    const auto it = computes_.find(text.substr(2));
    if (it == computes_.end()) fail("no compute " + text.substr(2));
    value.kind = it->second.style == "ke" ? EngineValue::Kind::Translational : EngineValue::Kind::Rotational;
    value.types = it->second.types;
    return value;
  }
  std::string name, group, region;
  if (!split_group_function(text, name, group, region) || (name != "count" && name != "mass"))
    fail(
        "not a value kdem evaluates (thermo keywords step, elapsed, elaplong, dt, time, atoms, ke, pe, "
        "etotal; c_ID of a compute; count(GROUP[,REGION]), mass(GROUP[,REGION]))");
  value.kind = name == "count" ? EngineValue::Kind::Count : EngineValue::Kind::Mass;
  if (group != "all" && !groups_.count(group)) fail("no group " + group);
  if (group != "all") value.types = groups_.at(group);
  if (!region.empty()) {
    if (!regions_.count(region)) fail("no region " + region);
    value.region = region_block(Command{}, region);  // checked when the region was made
  }
  return value;
}

double SceneBuilder::atoms_sum(const EngineValue& value) const {
  const bool count = value.kind == EngineValue::Kind::Count;
  double sum = 0.0;
  const auto add = [&](int type, const Point& x, double mass) {
    if ((value.types.empty() || value.types.count(type)) && (!value.region || block_match(*value.region, x)))
      sum += count ? 1.0 : mass;
  };
  if (box_) {
    for (const Atom& a : atoms_) add(a.type, a.x, sphere_mass(a.diameter, a.density));
  } else if (!data_file_.empty()) {
    const HostParticles p = read_lammps_data(data_file_);
    for (std::size_t i = 0; i < p.size(); ++i) add(p.type[i], p.x[i], p.mass[i]);
  } else {
    throw InputError(value.text + ": no atoms yet (no read_data or create_box before it)");
  }
  return sum;
}

// The columns of thermo_style custom at a run: keywords, computes that exist,
// equal-style variables that exist (`variables`).
void SceneBuilder::check_thermo_columns(const Command& run,
                                        const std::map<std::string, Variable>& variables) const {
  if (!thermo_.custom) return;
  for (const std::string& column : thermo_.columns) {
    if (column.rfind("v_", 0) != 0) {
      try {
        engine_value(column);
      } catch (const InputError& e) {
        refuse(run, std::string("thermo_style column ") + e.what());
      }
      continue;
    }
    const auto it = variables.find(column.substr(2));
    if (it == variables.end() || it->second.style != Variable::Style::Equal)
      refuse(run, "thermo_style column " + column + ": no equal-style variable " + column.substr(2));
  }
}

}  // namespace kdem::lammps
