// `kdem study` specs: the study file, its sweep expanded into replicas, and the
// shared piles (study.share_settle). Host code: toml++, no Kokkos.
#include <toml++/toml.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <set>
#include <sstream>

#include "kdem/io.hpp"
#include "kdem/study.hpp"
#include "scene/scene_toml.hpp"
#include "study/study_names.hpp"

namespace fs = std::filesystem;

namespace kdem {

using namespace detail;  // src/study/study_names.hpp

namespace {
constexpr std::size_t kMaxReplicas = 100000;  // a study's replicas, and so its seeds and batch size

// A TOML value as text that parses back to the same value (floats keep all 17
// digits and stay floats).
std::string toml_literal(const toml::node& node, const std::string& where, const std::string& file) {
  if (auto v = node.as_integer()) return std::to_string(v->get());
  if (auto v = node.as_floating_point()) {
    std::string s = shortest_double(v->get());
    if (s.find_first_of(".eEni") == std::string::npos) s += ".0";
    return s;
  }
  if (auto v = node.as_boolean()) return v->get() ? "true" : "false";
  if (auto v = node.as_string()) return toml_string(v->get());
  throw InputError(file + ": " + where +
                   " must be a number, string or boolean (or an array of them for a sweep)");
}

// [scene.section] key = value  ->  "section.key=value"
void flatten_scene(const toml::table& table, const std::string& prefix, const std::string& file,
                   std::vector<std::string>& out) {
  for (const auto& [k, v] : table) {
    const std::string key = prefix.empty() ? std::string(k.str()) : prefix + "." + std::string(k.str());
    if (const auto* t = v.as_table()) {
      flatten_scene(*t, key, file, out);
    } else if (const auto* a = v.as_array()) {
      std::string s = "[";
      for (std::size_t i = 0; i < a->size(); ++i)
        s += (i ? ", " : "") + toml_literal(*a->get(i), "scene." + key, file);
      out.push_back(key + "=" + s + "]");
    } else {
      out.push_back(key + "=" + toml_literal(v, "scene." + key, file));
    }
  }
}

// [sweep.section] key = [values]  ->  axis "section.key"
void collect_axes(const toml::table& table, const std::string& prefix, const std::string& file,
                  std::vector<StudyAxis>& out) {
  for (const auto& [k, v] : table) {
    const std::string key = prefix.empty() ? std::string(k.str()) : prefix + "." + std::string(k.str());
    if (const auto* t = v.as_table()) {
      collect_axes(*t, key, file, out);
      continue;
    }
    if (prefix.empty())
      throw InputError(file + ": sweep." + key +
                       " must be inside a section, e.g. [sweep.hopper] opening = [...]");
    StudyAxis axis;
    axis.key = key;
    if (const auto* a = v.as_array()) {
      for (const auto& el : *a) axis.values.push_back(toml_literal(el, "sweep." + key, file));
    } else {
      axis.values.push_back(toml_literal(v, "sweep." + key, file));
    }
    if (axis.values.empty()) throw InputError(file + ": sweep." + key + " has no values");
    out.push_back(axis);
  }
}

Scene study_scene(const Study& st, const std::vector<std::string>& overrides, const std::string& what) {
  try {
    return st.base_path.empty() ? load_scene_text(kDefaultSceneToml, "<default hopper scene>", overrides)
                                : load_scene(st.base_path, overrides);
  } catch (const InputError& e) {
    throw InputError(st.source + ": " + what + ": " + e.what());
  }
}

// study.share_settle: replicas that differ only in the opening drain one pile,
// settled once without the base (hopper.settle_base = false, settle_only) in
// OUT/piles/<name>; each member's scene gets hopper.pile = that settled.h5.
void share_piles(Study& st) {
  std::map<std::string, int> by_key;
  for (StudyReplica& rep : st.replicas) {
    if (!rep.scene.hopper->pile.empty())
      throw InputError(st.source + ": replica " + rep.name +
                       " sets hopper.pile, and study.share_settle makes "
                       "its own piles: set study.share_settle = false to drain a given pile");
    std::string key, name;
    std::vector<std::string> overrides;
    for (const std::string& o : rep.overrides)
      if (o.rfind(std::string(kOpeningKey) + "=", 0) != 0 && o.rfind("output.dir=", 0) != 0) {
        overrides.push_back(o);
        key += o + "\n";
      }
    auto [it, fresh] = by_key.emplace(key, static_cast<int>(st.piles.size()));
    if (fresh) {
      StudyPile pile;
      std::vector<std::pair<std::string, std::string>> settings;
      for (const auto& kv : rep.settings)
        if (kv.first != kOpeningKey) settings.push_back(kv);
      pile.name = settings_folder_name(settings, "pile");
      pile.overrides = overrides;
      pile.overrides.push_back("hopper.settle_base=false");
      pile.overrides.push_back("hopper.settle_only=true");
      pile.overrides.push_back("output.dir=" +
                               toml_string((fs::path(st.out_dir) / "piles" / pile.name).string()));
      pile.scene = study_scene(st, pile.overrides, "pile " + pile.name);
      st.piles.push_back(std::move(pile));
    }
    StudyPile& pile = st.piles[it->second];
    pile.members.push_back(rep.index);
    rep.pile = it->second;
    const std::string dir = rep.overrides.back();  // output.dir stays last
    rep.overrides.pop_back();
    rep.overrides.push_back("hopper.pile=" +
                            toml_string((fs::path(pile.scene.output.dir) / "settled.h5").string()));
    rep.overrides.push_back(dir);
    rep.scene = study_scene(st, rep.overrides, "replica " + rep.name);
  }
}

// [study]: name, base (resolved against the study file's folder), seeds and
// the execution keys; returns study.seeds.
std::int64_t read_study_section(const toml::table& root, const std::string& source, const std::string& dir,
                                Study& st) {
  detail::TableReader sr(root["study"].as_table(), "study", source);
  st.name = sr.string("name", fs::path(source).stem().string());
  const std::string base = sr.string("base", "");
  // Left out (-1): the base scene's run.seed, or a [sweep.run] seed axis; 0
  // given: no seed axis of its own, which finish_axes accepts only beside a
  // [sweep.run] seed axis (else it would silently drop the seeds).
  const std::int64_t seeds = sr.has("seeds") ? sr.integer("seeds", 0) : -1;
  if (sr.has("seeds") && seeds < 0)
    sr.fail("seeds", "must be >= 1 (the seeds 1..seeds), or 0 beside a [sweep.run] seed axis");
  // Found by fuzzing: 10^12 seeds made the seed axis before the replica limit was checked.
  if (seeds > static_cast<std::int64_t>(kMaxReplicas))
    sr.fail("seeds", "must be at most " + std::to_string(kMaxReplicas) + " (the replica limit)");
  const std::int64_t batch_size = sr.integer("batch_size", 0);
  if (batch_size < 0 || batch_size > static_cast<std::int64_t>(kMaxReplicas))
    sr.fail("batch_size",
            "must be 0 (auto: as many as fit batch_memory_mb), 1 (one after another) or a batch size");
  st.batch_size = static_cast<int>(batch_size);
  st.batch_memory_mb = sr.integer("batch_memory_mb", st.batch_memory_mb);
  st.share_settle = sr.boolean("share_settle", st.share_settle);
  st.zip = sr.strings("zip");
  if (st.batch_memory_mb <= 0) sr.fail("batch_memory_mb", "must be > 0 (MiB of device memory per batch)");
  sr.finish();
  if (!base.empty()) {
    fs::path p(base);
    if (p.is_relative()) p = fs::path(dir) / p;
    std::error_code ec;  // a name too long for the file system is "not found", not an exception
    if (!fs::exists(p, ec))
      throw InputError(source + ": study.base '" + base + "' not found (looked for " + p.string() + ")");
    if (!fs::is_regular_file(p, ec))  // a device (/dev/zero) or a folder would be read forever or not at all
      throw InputError(source + ": study.base '" + base + "' is not a regular file (looked for " +
                       p.string() + ")");
    st.base_path = p.string();
  }
  return seeds;
}

// study.seeds as a run.seed axis 1..seeds (or a [sweep.run] seed axis, not both);
// the axes sorted by key; no base override may set an axis or an output key.
void finish_axes(Study& st, std::int64_t seeds, const std::string& source) {
  detail::TableReader sr(nullptr, "study", source);
  const bool has_seed_axis =
      std::any_of(st.axes.begin(), st.axes.end(), [](const StudyAxis& a) { return a.key == kSeedKey; });
  if (seeds == 0 && !has_seed_axis)
    sr.fail("seeds",
            "= 0 gives no seeds: give study.seeds >= 1 (the seeds 1..seeds), a [sweep.run] seed "
            "axis, or leave study.seeds out to run the base scene's run.seed");
  if (seeds > 0) {
    if (has_seed_axis) sr.fail("seeds", "and a [sweep.run] seed axis are alternatives: give one");
    StudyAxis axis{kSeedKey, {}};
    for (std::int64_t s = 1; s <= seeds; ++s) axis.values.push_back(std::to_string(s));
    st.axes.push_back(axis);
  }
  std::sort(st.axes.begin(), st.axes.end(),
            [](const StudyAxis& a, const StudyAxis& b) { return a.key < b.key; });
  for (const std::string& o : st.base_overrides) {
    const std::string key = o.substr(0, o.find('='));
    for (const auto& a : st.axes)
      if (a.key == key)
        throw InputError(source + ": " + key + " is a sweep axis; set its values with --set sweep." + key +
                         "=[...] instead of a base-scene value");
    if (key == "output.dir" || key.rfind("output.", 0) == 0)
      throw InputError(source + ": " + key +
                       " is set per replica by the study; set the study's output.dir instead");
  }
}

// The sweep's dimensions, in the order of their first axis: every axis alone,
// except the axes named in study.zip, which make one dimension together (their
// k-th values are one point). A dimension may not repeat a point.
std::vector<std::vector<std::size_t>> sweep_dimensions(const Study& st) {
  detail::TableReader sr(nullptr, "study", st.source);
  std::vector<std::size_t> zipped;
  for (const std::string& key : st.zip) {
    auto it = std::find_if(st.axes.begin(), st.axes.end(), [&](const StudyAxis& a) { return a.key == key; });
    if (it == st.axes.end()) sr.fail("zip", "names '" + key + "', which is not a sweep axis");
    const auto k = static_cast<std::size_t>(it - st.axes.begin());
    if (std::find(zipped.begin(), zipped.end(), k) != zipped.end())
      sr.fail("zip", "names '" + key + "' twice");
    if (!zipped.empty() && it->values.size() != st.axes[zipped.front()].values.size())
      sr.fail("zip", "axes must have as many values each: " + st.zip.front() + " has " +
                         std::to_string(st.axes[zipped.front()].values.size()) + ", " + key + " has " +
                         std::to_string(it->values.size()));
    zipped.push_back(k);
  }
  if (zipped.size() == 1) sr.fail("zip", "needs at least two axes to step together");
  std::sort(zipped.begin(), zipped.end());
  std::vector<std::vector<std::size_t>> dims;
  for (std::size_t k = 0; k < st.axes.size(); ++k) {
    const bool in_zip = std::find(zipped.begin(), zipped.end(), k) != zipped.end();
    if (!in_zip)
      dims.push_back({k});
    else if (k == zipped.front())
      dims.push_back(zipped);
  }
  for (const auto& dim : dims) {
    std::set<std::string> seen;
    for (std::size_t v = 0; v < st.axes[dim.front()].values.size(); ++v) {
      std::string point;
      for (const std::size_t k : dim) point += st.axes[k].values[v] + "\n";
      if (seen.insert(point).second) continue;
      if (dim.size() == 1)
        throw InputError(st.source + ": sweep." + st.axes[dim.front()].key + " repeats a value");
      sr.fail("zip",
              "repeats a point: value " + std::to_string(v + 1) + " of every zipped axis is as before");
    }
  }
  return dims;
}

// The Cartesian product of the sweep's dimensions (the last fastest), each
// replica's scene parsed and checked.
void expand_replicas(Study& st) {
  const std::vector<std::vector<std::size_t>> dims = sweep_dimensions(st);
  double total_d = 1;  // in double: the product of many axes would wrap a size_t
  for (const auto& d : dims) total_d *= static_cast<double>(st.axes[d.front()].values.size());
  if (total_d > static_cast<double>(kMaxReplicas))
    throw InputError(st.source + ": the sweep expands to " + format_g(total_d, 6) + " replicas (limit " +
                     std::to_string(kMaxReplicas) + ")");
  const auto total = static_cast<std::size_t>(total_d);
  for (std::size_t r = 0; r < total; ++r) {
    StudyReplica rep;
    rep.index = static_cast<int>(r);
    std::size_t rest = r;
    std::vector<std::size_t> pick(st.axes.size());
    for (std::size_t d = dims.size(); d-- > 0;) {
      const std::size_t n = st.axes[dims[d].front()].values.size();
      for (const std::size_t k : dims[d]) pick[k] = rest % n;
      rest /= n;
    }
    rep.overrides = st.base_overrides;
    for (std::size_t k = 0; k < st.axes.size(); ++k) {
      const std::string& value = st.axes[k].values[pick[k]];
      rep.settings.emplace_back(st.axes[k].key, value);
      rep.overrides.push_back(st.axes[k].key + "=" + value);
    }
    rep.name = settings_folder_name(rep.settings, "base");
    rep.overrides.push_back("output.dir=" +
                            toml_string((fs::path(st.out_dir) / "replicas" / rep.name).string()));
    try {
      rep.scene = st.base_path.empty()
                      ? load_scene_text(kDefaultSceneToml, "<default hopper scene>", rep.overrides)
                      : load_scene(st.base_path, rep.overrides);
    } catch (const InputError& e) {
      throw InputError(st.source + ": replica " + rep.name + ": " + e.what());
    }
    if (!rep.scene.hopper)
      throw InputError(st.source + ": the base scene must be a [hopper] scene (kdem study sweeps hoppers)");
    st.replicas.push_back(std::move(rep));
  }
}

// Folder names are the settings made safe for a file system, so two values can
// meet in one name ("a b" and "a_b"): refused, naming both.
void check_unique_names(const Study& st) {
  std::map<std::string, std::string> seen;
  auto check = [&](const std::string& name, const std::string& what) {
    auto [it, fresh] = seen.emplace(name, what);
    if (!fresh)
      throw InputError(st.source + ": " + it->second + " and " + what + " both get the folder name '" + name +
                       "' (sweep values that differ only in characters other than letters, digits, '.', "
                       "'-' and '_'): give the axis values that differ in those characters");
  };
  for (const StudyReplica& rep : st.replicas) {
    std::string what = "replica";
    for (const auto& [k, v] : rep.settings) what += " " + k + "=" + v;
    check("replicas/" + rep.name, what);
  }
  for (const StudyPile& pile : st.piles) check("piles/" + pile.name, "pile " + pile.name);
}

}  // namespace

Study load_study_text(const std::string& text, const std::string& source, const std::string& dir,
                      const std::vector<std::string>& overrides) {
  std::vector<std::string> study_overrides, scene_sets;
  for (const std::string& o : overrides) {
    const std::string section = o.substr(0, o.find_first_of(".="));
    if (section == "study" || section == "sweep" || section == "scene" || section == "output")
      study_overrides.push_back(o);
    else
      scene_sets.push_back(o);  // a base-scene key for every replica
  }
  toml::table root = detail::parse_scene_table(text, source, study_overrides);
  for (const auto& [k, v] : root) {
    const std::string key(k.str());
    if (key != "study" && key != "sweep" && key != "scene" && key != "output")
      throw InputError(source + ": unknown section [" + key + "] (known: study, scene, sweep, output)");
  }
  Study st;
  st.source = source;
  const std::int64_t seeds = read_study_section(root, source, dir, st);
  if (const auto* scene = root["scene"].as_table()) flatten_scene(*scene, "", source, st.base_overrides);
  st.base_overrides.insert(st.base_overrides.end(), scene_sets.begin(), scene_sets.end());
  if (const auto* sweep = root["sweep"].as_table()) collect_axes(*sweep, "", source, st.axes);
  finish_axes(st, seeds, source);
  detail::TableReader outr(root["output"].as_table(), "output", source);
  st.out_dir = outr.string("dir", "study-out");
  outr.finish();
  if (st.out_dir.empty()) outr.fail("dir", "must not be empty");

  expand_replicas(st);
  if (st.share_settle) share_piles(st);
  check_unique_names(st);
  return st;
}

Study load_study(const std::string& path, const std::vector<std::string>& overrides) {
  std::error_code ec;
  if (fs::exists(path, ec) && !fs::is_regular_file(path, ec))  // a device or a pipe would be read forever
    throw InputError("study file '" + path +
                     "' is not a regular file (a TOML file, not a folder or a device)");
  std::ifstream in(path);
  if (!in) throw InputError("study file '" + path + "' cannot be read");
  std::stringstream text;
  text << in.rdbuf();
  return load_study_text(text.str(), path, fs::path(path).parent_path().string(), overrides);
}

}  // namespace kdem
