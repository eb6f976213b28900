// Scene parsing: TOML (toml++) with `--set section.key=value` overrides and strict
// key checks, so a typo is an error that names the key instead of a silent default.
#include "kdem/scene.hpp"

#include <toml++/toml.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>

#include "scene/scene_toml.hpp"

namespace fs = std::filesystem;

namespace kdem {
using detail::TableReader;
namespace {

// Parses an override value as TOML ("3", "1e-4", "[0, -1, 0]", "\"x\"", "true");
// anything that is not a valid TOML value is taken as a bare string.
toml::table parse_value(const std::string& text) {
  try {
    toml::table t = toml::parse("v = " + text);
    if (t.contains("v")) return t;
  } catch (const toml::parse_error&) {
  }
  toml::table t;
  t.insert("v", text);
  return t;
}

void apply_override(toml::table& root, const std::string& spec, const std::string& file) {
  if (spec.find('\0') != std::string::npos)  // a TOML key or string may hold one; messages would end there
    throw InputError(file + ": --set '" + std::string(spec.c_str()) + "...' contains a NUL character");
  const auto eq = spec.find('=');
  if (eq == std::string::npos || eq == 0)
    throw InputError(file + ": --set '" + spec + "': expected KEY=VALUE with KEY as section.key");
  const std::string key = spec.substr(0, eq);
  const std::string value = spec.substr(eq + 1);
  std::vector<std::string> parts;
  std::stringstream ss(key);
  for (std::string p; std::getline(ss, p, '.');) parts.push_back(p);
  if (parts.size() < 2)
    throw InputError(file + ": --set '" + spec + "': KEY must be section.key (for example run.steps=100)");
  toml::table* table = &root;
  for (std::size_t i = 0; i + 1 < parts.size(); ++i) {
    const std::string& p = parts[i];
    toml::node* next = table->get(p);
    if (!next) {
      table->insert(p, toml::table{});
      next = table->get(p);
    }
    if (auto* arr = next->as_array()) {
      // walls.0.mu: index into an array of tables
      char* end = nullptr;
      const long idx = (i + 1 < parts.size()) ? std::strtol(parts[i + 1].c_str(), &end, 10) : -1;
      if (!end || *end != '\0' || idx < 0 || static_cast<std::size_t>(idx) >= arr->size() ||
          !arr->get(idx)->is_table())
        throw InputError("--set '" + spec + "': '" + p + "' is an array in " + file +
                         "; address an element as " + p + ".INDEX.key");
      table = arr->get(idx)->as_table();
      ++i;
      if (i + 1 >= parts.size())
        throw InputError(file + ": --set '" + spec + "': missing key after " + p + "." + parts[i]);
      continue;
    }
    table = next->as_table();
    if (!table) throw InputError("--set '" + spec + "': '" + p + "' is not a table in " + file);
  }
  toml::table parsed = parse_value(value);
  table->insert_or_assign(parts.back(), std::move(*parsed.get("v")));
}

ContactLaw read_law(TableReader& r, ContactLaw base) {
  const std::string law = r.string("law", contact_law_name(base));
  for (ContactLaw l : {ContactLaw::HertzHistory, ContactLaw::HookeHistory, ContactLaw::Hooke})
    if (law == contact_law_name(l)) return l;
  r.fail("law", "must be \"hertz/history\", \"hooke/history\" or \"hooke\" (LAMMPS' gran/... styles; got \"" +
                    law + "\")");
  return base;
}

ContactParams read_contact(TableReader& r, const ContactParams& base, bool kt_given_base) {
  ContactParams c;
  c.law = read_law(r, base.law);
  c.kn = r.number("kn", base.kn);
  // kt defaults to 2/7 kn (LAMMPS' NULL), following kn unless kt was given.
  const double kt_default = kt_given_base ? base.kt : 2.0 / 7.0 * c.kn;
  c.kt = r.number("kt", kt_default);
  c.gamma_n = r.number("gamma_n", base.gamma_n);
  c.gamma_t = r.number("gamma_t", base.gamma_t);
  c.mu = r.number("mu", base.mu);
  return c;
}

void check_contact(const ContactParams& c, const std::string& where, const std::string& file) {
  auto bad = [&](const std::string& key, const std::string& why) {
    throw InputError(file + ": " + where + "." + key + " " + why);
  };
  if (!(c.kn > 0) || !std::isfinite(c.kn)) bad("kn", "must be a positive finite number");
  if (!(c.kt >= 0) || !std::isfinite(c.kt)) bad("kt", "must be >= 0");
  if (!(c.gamma_n >= 0) || !std::isfinite(c.gamma_n)) bad("gamma_n", "must be >= 0");
  if (!(c.gamma_t >= 0) || !std::isfinite(c.gamma_t)) bad("gamma_t", "must be >= 0");
  if (!(c.mu >= 0) || std::isnan(c.mu)) bad("mu", "must be >= 0");
  if (c.gamma_t > 0 && c.kt == 0) bad("kt", "must be > 0 when gamma_t > 0");
}

}  // namespace

Scene load_scene(const std::string& path, const std::vector<std::string>& overrides) {
  std::error_code ec;
  if (!fs::exists(path, ec)) throw InputError("scene file '" + path + "' does not exist");
  if (!fs::is_regular_file(path, ec))  // a device or a pipe would be read forever
    throw InputError("scene file '" + path +
                     "' is not a regular file (a TOML file, not a folder or a device)");
  std::ifstream in(path, std::ios::binary);
  std::stringstream text;
  text << in.rdbuf();
  if (!in.good() && !in.eof()) throw InputError("scene file '" + path + "' cannot be read");
  return load_scene_text(text.str(), path, overrides);
}

std::string toml_string(const std::string& s) {
  std::string out = "\"";
  for (const char c : s) {
    if (c == '"' || c == '\\') {
      out += '\\';
      out += c;
    } else if (static_cast<unsigned char>(c) < 0x20 || c == 0x7f) {
      char esc[8];
      std::snprintf(esc, sizeof esc, "\\u%04x", static_cast<unsigned>(static_cast<unsigned char>(c)));
      out += esc;
    } else {
      out += c;
    }
  }
  return out + "\"";
}

Scene load_scene_text(const std::string& text, const std::string& path,
                      const std::vector<std::string>& overrides) {
  return detail::scene_from_table(detail::parse_scene_table(text, path, overrides), path, text, overrides);
}

toml::table detail::parse_scene_table(const std::string& text, const std::string& path,
                                      const std::vector<std::string>& overrides) {
  toml::table root;
  try {
    root = toml::parse(text, path);
  } catch (const toml::parse_error& e) {
    std::ostringstream os;
    os << path << ":" << e.source().begin.line << ":" << e.source().begin.column
       << ": TOML syntax error: " << e.description();
    throw InputError(os.str());
  }
  apply_overrides(root, overrides, path);
  return root;
}

void detail::apply_overrides(toml::table& root, const std::vector<std::string>& overrides,
                             const std::string& path) {
  for (const auto& o : overrides) apply_override(root, o, path);
}

namespace {

// Every top-level key names a known section.
void check_sections(const toml::table& root, const std::string& path) {
  const std::set<std::string> sections = {"run",    "particles", "contact", "gravity", "walls",   "outlet",
                                          "output", "neighbor",  "safety",  "hopper",  "physical"};
  for (const auto& [k, v] : root) {
    const std::string key(k.str());
    if (!sections.count(key)) {
      std::string list;
      for (const auto& s : sections) list += (list.empty() ? "" : ", ") + s;
      throw InputError(path + ": unknown section [" + key + "] (known: " + list + ")");
    }
  }
}

// The section's table, or nullptr when absent (every key then takes its default).
const toml::table* section_table(const toml::table& root, const char* name, const std::string& path) {
  const toml::node* n = root.get(name);
  if (!n) return nullptr;
  if (!n->is_table()) throw InputError(path + ": '" + name + "' must be a table [" + name + "]");
  return n->as_table();
}

void read_run(const toml::table* table, const std::string& path, Scene& scene) {
  TableReader r(table, "run", path);
  if (r.has("dt") && table->get("dt")->is_string()) {
    if (r.string("dt", "") != "auto") r.fail("dt", "must be a number or \"auto\"");
    scene.run.dt_auto = true;
  } else {
    scene.run.dt = r.number("dt", scene.run.dt);
  }
  scene.run.dt_fraction = r.number("dt_fraction", scene.run.dt_fraction);
  scene.run.max_speed = r.number("max_speed", 0.0);
  scene.run.force_dt = r.boolean("force_dt", false);
  scene.run.specialize_kernels = r.boolean("specialize_kernels", true);
  const std::string precision = r.string("precision", "double");
  if (precision == "mixed")
    scene.run.precision = Precision::Mixed;
  else if (precision != "double")
    r.fail("precision", "must be \"double\" or \"mixed\" (got \"" + precision + "\")");
  scene.run.time = r.number("time", 0.0);
  if (r.has("time") && r.has("steps")) r.fail("time", "and run.steps are alternatives: give one");
  scene.run.steps = r.integer("steps", 0);
  const std::int64_t seed = r.integer("seed", 1);
  if (seed < 0) r.fail("seed", "must be >= 0");
  scene.run.seed = static_cast<std::uint64_t>(seed);
  scene.run.thermo_every = static_cast<int>(r.integer("thermo_every", 1000));
  r.finish();
  if (!(scene.run.dt > 0) || !std::isfinite(scene.run.dt))
    r.fail("dt", "must be > 0 (got " + std::to_string(scene.run.dt) + ")");
  if (scene.run.steps < 0) r.fail("steps", "must be >= 0");
  if (!(scene.run.dt_fraction > 0 && scene.run.dt_fraction <= 0.2))
    r.fail("dt_fraction", "must be in (0, 0.2]");
  if (!(scene.run.max_speed >= 0) || !std::isfinite(scene.run.max_speed)) r.fail("max_speed", "must be >= 0");
  if (!(scene.run.time >= 0) || !std::isfinite(scene.run.time)) r.fail("time", "must be >= 0");
  if (scene.run.thermo_every <= 0) r.fail("thermo_every", "must be > 0");
}

void read_hopper_keys(TableReader& r, HopperConfig& h) {
  const std::string orifice = r.string("orifice", h.orifice == Orifice::Circle ? "circle" : "slot");
  if (orifice == "slot")
    h.orifice = Orifice::Slot;
  else if (orifice == "circle")
    h.orifice = Orifice::Circle;
  else
    r.fail("orifice", "must be \"slot\" (across the depth) or \"circle\" (a round orifice on the axis)");
  h.width = r.number("width", h.width);
  h.height = r.number("height", h.height);
  h.depth = r.number("depth", h.depth);
  h.opening = r.number("opening", h.opening);
  h.fill = r.integer("fill", h.fill);
  h.diameter = r.number("diameter", h.diameter);
  h.density = r.number("density", h.density);
  h.mu_wall = r.number("mu_wall", h.mu_wall);
  h.mu_side = r.number("mu_side", h.mu_side);
  h.band_height = r.number("band_height", h.band_height);
  h.band_mu = r.number("band_mu", h.band_mu);
  h.base_spacing = r.number("base_spacing", h.base_spacing);
  h.settle_ke = r.number("settle_ke", h.settle_ke);
  h.settle_max_time = r.number("settle_max_time", h.settle_max_time);
  h.settle_check_every = r.integer("settle_check_every", h.settle_check_every);
  h.settle_window = r.number("settle_window", h.settle_window);
  h.settle_quench = r.boolean("settle_quench", h.settle_quench);
  h.settle_base = r.boolean("settle_base", h.settle_base);
  h.settle_only = r.boolean("settle_only", h.settle_only);
  h.pile = r.string("pile", h.pile);
  h.flow_rate_rel_err = r.number("flow_rate_rel_err", h.flow_rate_rel_err);
  h.flow_rate_min_time = r.number("flow_rate_min_time", h.flow_rate_min_time);
  h.flow_rate_batches = r.integer("flow_rate_batches", h.flow_rate_batches);
  h.outlet_drop = r.number("outlet_drop", h.outlet_drop);
  h.clog_time = r.number("clog_time", h.clog_time);
  h.drain_max_time = r.number("drain_max_time", h.drain_max_time);
  h.drain_stop_fraction = r.number("drain_stop_fraction", h.drain_stop_fraction);
  h.sample_every = r.integer("sample_every", h.sample_every);
  h.packing_every = r.integer("packing_every", h.packing_every);
  h.field_every = r.integer("field_every", h.field_every);
  h.track_every = r.integer("track_every", h.track_every);
  h.field_cell = r.number("field_cell", h.field_cell);
  h.field_height = r.number("field_height", h.field_height);
  h.exit_bin = r.number("exit_bin", h.exit_bin);
  h.exit_samples = r.integer("exit_samples", h.exit_samples);
  h.steady_from = r.number("steady_from", h.steady_from);
  h.steady_to = r.number("steady_to", h.steady_to);
  h.steady_after = r.number("steady_after", h.steady_after);
  h.stress_every = r.integer("stress_every", h.stress_every);
  h.stress_slab = r.number("stress_slab", h.stress_slab);
  r.finish();
}

// The hopper's values, each checked with the reason it must hold.
void check_hopper(TableReader& r, const HopperConfig& h) {
  auto positive = [&](const char* key, double v) {
    if (!(v > 0) || !std::isfinite(v)) r.fail(key, "must be a positive number");
  };
  positive("width", h.width);
  positive("height", h.height);
  positive("diameter", h.diameter);
  positive("density", h.density);
  positive("base_spacing", h.base_spacing);
  positive("settle_ke", h.settle_ke);
  positive("settle_max_time", h.settle_max_time);
  positive("clog_time", h.clog_time);
  positive("drain_max_time", h.drain_max_time);
  positive("field_cell", h.field_cell);
  positive("field_height", h.field_height);
  positive("exit_bin", h.exit_bin);
  positive("outlet_drop", h.outlet_drop);
  positive("stress_slab", h.stress_slab);
  if (h.stress_slab > h.height)
    r.fail("stress_slab", "must not exceed the height (the slabs span 0 <= y < height)");
  if (!(h.depth >= h.diameter)) r.fail("depth", "must be at least one diameter");
  // A pile (settled without the base, not drained) has no opening: each scene
  // that drains it checks its own.
  const bool pile = h.settle_only && !h.settle_base;
  if (!pile && h.orifice == Orifice::Slot && !(h.opening > 0 && h.opening < h.width - 2 * h.diameter))
    r.fail("opening", "must be > 0 and leave at least one diameter of base on each side of the width");
  if (!pile && h.orifice == Orifice::Circle &&
      !(h.opening > 0 && h.opening < std::min(h.width, h.depth) - 2 * h.diameter))
    r.fail("opening",
           "must be > 0 and leave at least one diameter of base between the circular orifice and every wall "
           "(opening < min(width, depth) - 2 diameters)");
  if (h.fill < 1) r.fail("fill", "must be >= 1");
  if (!(h.drain_stop_fraction >= 0 && h.drain_stop_fraction < 1))
    r.fail("drain_stop_fraction", "must be in [0, 1)");
  if (h.height < 4 * h.diameter) r.fail("height", "must be at least 4 diameters");
  if (h.mu_wall < 0) r.fail("mu_wall", "must be >= 0");
  if (h.mu_side < 0) r.fail("mu_side", "must be >= 0");
  if (h.band_height < 0) r.fail("band_height", "must be >= 0");
  if (h.band_mu < 0) r.fail("band_mu", "must be >= 0");
  for (auto [key, v] : {std::pair<const char*, std::int64_t>{"settle_check_every", h.settle_check_every},
                        {"sample_every", h.sample_every}})
    if (v < 1) r.fail(key, "must be >= 1");
  // 0 switches a diagnostic off (it is then neither computed nor written).
  for (auto [key, v] : {std::pair<const char*, std::int64_t>{"packing_every", h.packing_every},
                        {"field_every", h.field_every},
                        {"track_every", h.track_every},
                        {"exit_samples", h.exit_samples},
                        {"stress_every", h.stress_every}})
    if (v < 0) r.fail(key, "must be >= 0 (0: off)");
  if (!(h.settle_window >= 0) || !std::isfinite(h.settle_window))
    r.fail("settle_window", "must be >= 0 (tau without a new kinetic-energy minimum; 0: off)");
  if (h.settle_only && h.settle_base)
    r.fail("settle_only", "needs settle_base = false (a pile that every opening can drain)");
  if (h.settle_only && !h.pile.empty())
    r.fail("settle_only", "and pile are alternatives: a pile is already settled");
  if (!(h.flow_rate_rel_err >= 0 && h.flow_rate_rel_err < 1))
    r.fail("flow_rate_rel_err", "must be in [0, 1) (target relative standard error of W; 0: off)");
  if (!(h.flow_rate_min_time >= 0) || !std::isfinite(h.flow_rate_min_time))
    r.fail("flow_rate_min_time", "must be >= 0 (tau)");
  if (h.flow_rate_batches < 4 || h.flow_rate_batches > 1000)
    r.fail("flow_rate_batches", "must be in [4, 1000] (batches of the batch-means error)");
  if (!(h.steady_from <= 1 && h.steady_to >= 0 && h.steady_to < h.steady_from))
    r.fail("steady_from", "and steady_to must satisfy 0 <= steady_to < steady_from <= 1");
  if (!(h.steady_after >= 0) || !std::isfinite(h.steady_after))
    r.fail("steady_after",
           "must be >= 0 (tau into the drain after which the steady window may start; 0: off)");
}

void read_particles(const toml::table* table, const std::string& path, const fs::path& base_dir,
                    Scene& scene) {
  TableReader r(table, "particles", path);
  if (!r.has("data"))
    r.fail("data", "is required: a LAMMPS data file (atom_style sphere), or a [hopper] section");
  fs::path data = r.string("data", "");
  if (data.is_relative()) data = base_dir / data;
  scene.particles.data = data.lexically_normal().string();
  for (double t : r.numbers("frozen_types")) {
    if (t != std::floor(t) || t < 1 || t > 1000000)
      r.fail("frozen_types", "must hold positive integer types (at most 10^6)");
    scene.particles.frozen_types.push_back(static_cast<int>(t));
  }
  r.finish();
  std::error_code ec;  // a name too long for the file system is "does not exist", not an exception
  if (!fs::exists(scene.particles.data, ec))
    throw InputError(path + ": particles.data file '" + scene.particles.data +
                     "' does not exist (relative paths resolve against the scene file's folder)");
}

// [[walls]]: each wall's contact law defaults to [contact] (kt to its own
// default unless [contact] gave kt).
void read_walls(const toml::node& node, const std::string& path, bool kt_given, Scene& scene) {
  const toml::array* arr = node.as_array();
  if (!arr) throw InputError(path + ": walls must be an array of tables [[walls]]");
  int index = 0;
  for (const auto& el : *arr) {
    const std::string where = "walls[" + std::to_string(index) + "]";
    if (!el.is_table()) throw InputError(path + ": " + where + " must be a table");
    TableReader r(el.as_table(), where, path);
    WallParams w;
    const std::string plane = r.string("plane", "");
    if (plane == "x")
      w.axis = 0;
    else if (plane == "y")
      w.axis = 1;
    else if (plane == "z")
      w.axis = 2;
    else
      r.fail("plane", "must be \"x\", \"y\" or \"z\" (got \"" + plane + "\")");
    w.has_lo = r.has("lo");
    w.has_hi = r.has("hi");
    w.lo = r.number("lo", 0.0);
    w.hi = r.number("hi", 0.0);
    w.contact = read_contact(r, scene.contact, kt_given);
    r.finish();
    if (!w.has_lo && !w.has_hi) r.fail("lo", "or hi is required: a wall needs at least one bound");
    if (w.has_lo && w.has_hi && !(w.lo < w.hi)) r.fail("lo", "must be below hi");
    check_contact(w.contact, where, path);
    scene.walls.push_back(w);
    ++index;
  }
  if (scene.walls.size() > static_cast<std::size_t>(kMaxWalls))
    throw InputError(path + ": at most " + std::to_string(kMaxWalls) + " [[walls]] entries");
}

void read_output(const toml::table* table, const std::string& path, Scene& scene) {
  TableReader r(table, "output", path);
  scene.output.dir = r.string("dir", scene.output.dir);
  scene.output.dump = r.string("dump", "");
  scene.output.dump_every = r.integer("dump_every", scene.output.dump_every);
  scene.output.final_data = r.string("final_data", "");
  scene.output.checkpoint_every = r.integer("checkpoint_every", 0);
  scene.output.snapshots_h5 = r.boolean("snapshots_h5", false);
  r.finish();
  if (scene.output.checkpoint_every < 0) r.fail("checkpoint_every", "must be >= 0");
  // Particle runs have no checkpoint or HDF5 snapshots: a key that would be
  // ignored is an error, not a silent default.
  if (!scene.hopper && scene.output.checkpoint_every > 0)
    r.fail("checkpoint_every",
           "is for hopper scenes only (a particle run has no checkpoint or resume); remove it");
  if (!scene.hopper && scene.output.snapshots_h5)
    r.fail("snapshots_h5",
           "is for hopper scenes only (a particle run writes its frames with output.dump); remove it");
  if (scene.output.final_data.find('/') != std::string::npos)
    r.fail("final_data", "is a file name inside output.dir, not a path");
  if (scene.output.dir.empty()) r.fail("dir", "must not be empty");
  if (scene.output.dump_every <= 0) r.fail("dump_every", "must be > 0");
  if (scene.output.dump.find('/') != std::string::npos)
    r.fail("dump", "is a file name inside output.dir, not a path");
}

void read_outlet(const toml::table* table, const std::string& path, Scene& scene) {
  TableReader r(table, "outlet", path);
  scene.outlet.enabled = r.has("below_y");
  scene.outlet.below_y = r.number("below_y", 0.0);
  scene.outlet.lost = r.boolean("lost", false);
  r.finish();
}

void read_physical(const toml::table* table, const std::string& path, Scene& scene) {
  TableReader r(table, "physical", path);
  scene.physical.diameter_m = r.number("diameter_m", scene.physical.diameter_m);
  scene.physical.density_g_cm3 = r.number("density_g_cm3", scene.physical.density_g_cm3);
  scene.physical.g_m_s2 = r.number("g_m_s2", scene.physical.g_m_s2);
  r.finish();
  if (!(scene.physical.diameter_m > 0)) r.fail("diameter_m", "must be > 0");
  if (!(scene.physical.density_g_cm3 > 0)) r.fail("density_g_cm3", "must be > 0");
  if (!(scene.physical.g_m_s2 > 0)) r.fail("g_m_s2", "must be > 0");
}

void read_neighbor(const toml::table* table, const std::string& path, Scene& scene) {
  TableReader r(table, "neighbor", path);
  scene.neighbor.skin = r.number("skin", scene.neighbor.skin);
  scene.neighbor.rebuild_every = r.integer("rebuild_every", 0);
  r.finish();
  if (scene.neighbor.rebuild_every < 0) r.fail("rebuild_every", "must be >= 0");
  if (!(scene.neighbor.skin > 0)) r.fail("skin", "must be > 0");
}

void read_safety(const toml::table* table, const std::string& path, Scene& scene) {
  TableReader r(table, "safety", path);
  scene.safety.max_overlap_fraction = r.number("max_overlap_fraction", scene.safety.max_overlap_fraction);
  r.finish();
  if (!(scene.safety.max_overlap_fraction > 0 && scene.safety.max_overlap_fraction <= 1))
    r.fail("max_overlap_fraction", "must be in (0, 1]");
}

}  // namespace

Scene detail::scene_from_table(const toml::table& root, const std::string& path, const std::string& text,
                               const std::vector<std::string>& overrides) {
  Scene scene;
  scene.source = path;
  scene.text = text;
  const fs::path base_dir = fs::absolute(fs::path(path)).parent_path();
  scene.overrides = overrides;
  check_sections(root, path);
  auto section = [&](const char* name) { return section_table(root, name, path); };
  read_run(section("run"), path, scene);
  if (root.contains("hopper")) {
    TableReader r(section("hopper"), "hopper", path);
    HopperConfig h;
    read_hopper_keys(r, h);
    check_hopper(r, h);
    scene.hopper = h;
    if (root.contains("particles"))
      throw InputError(path + ": a [hopper] scene builds its own particles; remove [particles]");
    if (root.contains("walls") || root.contains("outlet"))
      throw InputError(path +
                       ": a [hopper] scene builds its own walls and outlet; remove [[walls]] / [outlet]");
  }
  if (!scene.hopper) read_particles(section("particles"), path, base_dir, scene);
  bool kt_given = false;
  {  // [contact]
    TableReader r(section("contact"), "contact", path);
    kt_given = r.has("kt");
    scene.contact = read_contact(r, ContactParams{}, false);
    r.finish();
    check_contact(scene.contact, "contact", path);
  }
  if (scene.hopper) scene.gravity = {0.0, -1.0, 0.0};  // the study's g = 1 along -y
  {                                                    // [gravity]
    TableReader r(section("gravity"), "gravity", path);
    if (r.has("g")) {
      const auto g = r.numbers("g");
      if (g.size() != 3) r.fail("g", "must be an array of 3 numbers [gx, gy, gz]");
      scene.gravity = {g[0], g[1], g[2]};
    }
    r.finish();
  }
  if (const toml::node* wn = root.get("walls")) read_walls(*wn, path, kt_given, scene);
  read_outlet(section("outlet"), path, scene);
  read_physical(section("physical"), path, scene);
  read_neighbor(section("neighbor"), path, scene);
  read_safety(section("safety"), path, scene);
  read_output(section("output"), path, scene);
  return scene;
}

}  // namespace kdem
