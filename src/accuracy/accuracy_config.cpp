// `kdem accuracy` files: the [accuracy] section layered over the default file,
// checked key by key, and the scene it runs. Host code: toml++, no Kokkos.
#include <toml++/toml.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>

#include "kdem/accuracy.hpp"
#include "scene/scene_toml.hpp"

namespace fs = std::filesystem;

namespace kdem {

// ---------------------------------------------------------------------------
// Configuration
// ---------------------------------------------------------------------------
namespace {

const std::set<std::string> kCases = {"collision", "wall_impact", "energy", "hopper"};

// Layers `over` onto `base` section by section (a key of `over` replaces the same
// key of `base`), so an accuracy file need only name what it changes.
void merge_tables(toml::table& base, const toml::table& over) {
  for (const auto& [k, v] : over) {
    toml::node* mine = base.get(k.str());
    if (mine && mine->is_table() && v.is_table()) {
      for (const auto& [kk, vv] : *v.as_table()) mine->as_table()->insert_or_assign(kk.str(), vv);
    } else {
      base.insert_or_assign(k.str(), v);
    }
  }
}

}  // namespace

AccuracyConfig load_accuracy(const std::string& path, const std::vector<std::string>& overrides) {
  toml::table root = detail::parse_scene_table(kDefaultAccuracyToml, "<default accuracy file>", {});
  std::string source = "<default accuracy file>", text = kDefaultAccuracyToml;
  if (!path.empty()) {
    if (!fs::exists(path)) throw InputError("accuracy file '" + path + "' does not exist");
    std::ifstream in(path, std::ios::binary);
    std::stringstream ss;
    ss << in.rdbuf();
    text = ss.str();
    source = path;
    merge_tables(root, detail::parse_scene_table(text, path, {}));
  }
  detail::apply_overrides(root, overrides, source);

  AccuracyConfig c;
  const toml::node* an = root.get("accuracy");
  if (an && !an->is_table()) throw InputError(source + ": 'accuracy' must be a table [accuracy]");
  {
    detail::TableReader r(an ? an->as_table() : nullptr, "accuracy", source);
    if (r.has("cases")) c.cases = r.strings("cases");
    if (r.has("precisions")) {
      // Double first whatever the order given: the hopper's reference is its finest
      // double run, and the first precision lists the contact times.
      const std::vector<std::string> names = r.strings("precisions");
      if (names.empty()) r.fail("precisions", "must name at least one of \"double\", \"mixed\"");
      for (const auto& name : names)
        if (name != "double" && name != "mixed")
          r.fail("precisions", "has unknown precision \"" + name + "\" (known: double, mixed)");
      c.precisions.clear();
      for (const char* name : {"double", "mixed"})
        if (std::count(names.begin(), names.end(), name))
          c.precisions.push_back(std::string(name) == "mixed" ? Precision::Mixed : Precision::Double);
    }
    if (r.has("dt_fractions")) c.dt_fractions = r.numbers("dt_fractions");
    if (r.has("dts")) c.dts = r.numbers("dts");
    if (r.has("speeds")) c.speeds = r.numbers("speeds");
    c.wall_mu = r.number("wall_mu", c.wall_mu);
    c.wall_tangential_ratio = r.number("wall_tangential_ratio", c.wall_tangential_ratio);
    c.reference_steps = static_cast<int>(r.integer("reference_steps", c.reference_steps));
    c.energy_particles = static_cast<int>(r.integer("energy_particles", c.energy_particles));
    c.energy_spacing = r.number("energy_spacing", c.energy_spacing);
    c.energy_speed = r.number("energy_speed", c.energy_speed);
    c.energy_time = r.number("energy_time", c.energy_time);
    c.energy_samples = static_cast<int>(r.integer("energy_samples", c.energy_samples));
    if (r.has("hopper_dts")) c.hopper_dts = r.numbers("hopper_dts");
    c.target_error = r.number("target_error", c.target_error);
    c.fit_floor = r.number("fit_floor", c.fit_floor);
    r.finish();
    if (c.cases.empty()) r.fail("cases", "must name at least one case");
    for (const auto& name : c.cases)
      if (!kCases.count(name))
        r.fail("cases", "has unknown case \"" + name + "\" (known: collision, wall_impact, energy, hopper)");
    auto positive_list = [&](const char* key, const std::vector<double>& v, bool allow_empty) {
      if (v.empty() && !allow_empty) r.fail(key, "must hold at least one value");
      for (double x : v)
        if (!(x > 0) || !std::isfinite(x)) r.fail(key, "must hold positive numbers");
    };
    positive_list("dt_fractions", c.dt_fractions, !c.dts.empty());
    for (double f : c.dt_fractions)
      if (f > 0.5) r.fail("dt_fractions", "must be <= 0.5 (fractions of the Hertz contact time)");
    positive_list("dts", c.dts, true);
    positive_list("speeds", c.speeds, false);
    positive_list("hopper_dts", c.hopper_dts, false);
    if (!(c.wall_mu >= 0) || !std::isfinite(c.wall_mu)) r.fail("wall_mu", "must be >= 0");
    if (!(c.wall_tangential_ratio >= 0) || !std::isfinite(c.wall_tangential_ratio))
      r.fail("wall_tangential_ratio", "must be >= 0");
    if (c.reference_steps < 1000) r.fail("reference_steps", "must be >= 1000");
    if (c.energy_particles < 2) r.fail("energy_particles", "must be >= 2");
    if (!(c.energy_spacing >= 1.0) || !std::isfinite(c.energy_spacing))
      r.fail("energy_spacing", "must be >= 1 (lattice spacing in diameters; spheres start apart)");
    if (!(c.energy_speed > 0) || !std::isfinite(c.energy_speed)) r.fail("energy_speed", "must be > 0");
    if (!(c.energy_time > 0) || !std::isfinite(c.energy_time)) r.fail("energy_time", "must be > 0");
    if (c.energy_samples < 1) r.fail("energy_samples", "must be >= 1");
    if (!(c.target_error > 0)) r.fail("target_error", "must be > 0");
    if (!(c.fit_floor >= 0)) r.fail("fit_floor", "must be >= 0");
  }
  root.erase("accuracy");
  c.scene = detail::scene_from_table(root, source, text, overrides);
  if (!c.scene.hopper && std::count(c.cases.begin(), c.cases.end(), "hopper"))
    throw InputError(source + ": the hopper case needs a [hopper] section (or drop it from accuracy.cases)");
  return c;
}

}  // namespace kdem
