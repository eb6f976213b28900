// Scene TOML helpers shared by the scene parser and the commands that read their own
// sections from a scene-like file (kdem accuracy's [accuracy]): strict key checks,
// `--set` overrides, and building a Scene from an already parsed table. Internal to
// kdem_core (toml++ is a private dependency).
#pragma once

// toml++ does not compile under nvcc: only host-only translation units (target
// kdem_host, which defines KDEM_HOST_ONLY) may include it (docs/architecture.md).
#if !defined(KDEM_HOST_ONLY) || defined(KOKKOS_VERSION)
#error "src/scene/scene_toml.hpp (toml++) is for host-only sources of kdem_host, never with Kokkos"
#endif

#include <toml++/toml.h>

#include <cmath>
#include <cstdint>
#include <set>
#include <string>
#include <vector>

#include "kdem/scene.hpp"

namespace kdem::detail {

// Reads the keys of one table and remembers which were used, so that unknown keys
// can be reported with the list of known ones.
class TableReader {
 public:
  TableReader(const toml::table* table, std::string where, std::string file)
      : table_(table), where_(std::move(where)), file_(std::move(file)) {}

  bool has(const std::string& key) {
    known_.insert(key);
    return table_ && table_->contains(key);
  }

  double number(const std::string& key, double fallback) {
    if (!has(key)) return fallback;
    const toml::node& node = *table_->get(key);
    if (auto v = node.value<double>()) return *v;
    fail(key, "must be a number");
  }

  std::int64_t integer(const std::string& key, std::int64_t fallback) {
    if (!has(key)) return fallback;
    const toml::node& node = *table_->get(key);
    if (node.is_integer()) return *node.value<std::int64_t>();
    if (node.is_floating_point()) {
      const double v = *node.value<double>();
      if (std::floor(v) == v && std::fabs(v) < 9e15) return static_cast<std::int64_t>(v);
    }
    fail(key, "must be an integer");
  }

  bool boolean(const std::string& key, bool fallback) {
    if (!has(key)) return fallback;
    const toml::node& node = *table_->get(key);
    if (auto v = node.value<bool>()) return *v;
    fail(key, "must be true or false");
  }

  std::string string(const std::string& key, const std::string& fallback) {
    if (!has(key)) return fallback;
    const toml::node& node = *table_->get(key);
    if (auto v = node.value<std::string>()) return *v;
    fail(key, "must be a string");
  }

  std::vector<std::string> strings(const std::string& key) {
    std::vector<std::string> out;
    if (!has(key)) return out;
    const toml::array* arr = table_->get(key)->as_array();
    if (!arr) fail(key, "must be an array of strings");
    for (const auto& el : *arr) {
      auto v = el.value<std::string>();
      if (!v) fail(key, "must be an array of strings");
      out.push_back(*v);
    }
    return out;
  }

  std::vector<double> numbers(const std::string& key) {
    std::vector<double> out;
    if (!has(key)) return out;
    const toml::array* arr = table_->get(key)->as_array();
    if (!arr) fail(key, "must be an array of numbers");
    for (const auto& el : *arr) {
      auto v = el.value<double>();
      if (!v) fail(key, "must be an array of numbers");
      out.push_back(*v);
    }
    return out;
  }

  [[noreturn]] void fail(const std::string& key, const std::string& what) const {
    throw InputError(file_ + ": " + where_ + "." + key + " " + what);
  }

  // Throws on any key that no accessor asked for.
  void finish() const {
    if (!table_) return;
    for (const auto& [k, v] : *table_) {
      const std::string key(k.str());
      if (!known_.count(key)) {
        std::string list;
        for (const auto& n : known_) list += (list.empty() ? "" : ", ") + n;
        throw InputError(file_ + ": unknown key '" + where_ + "." + key + "' (known keys of [" + where_ +
                         "]: " + list + ")");
      }
    }
  }

 private:
  const toml::table* table_;
  std::string where_;
  std::string file_;
  std::set<std::string> known_;
};

// Applies `section.key=value` overrides (values parsed as TOML, else taken as bare
// strings; `walls.0.mu` indexes an array of tables).
void apply_overrides(toml::table& root, const std::vector<std::string>& overrides, const std::string& path);

// Parses scene text (TOML syntax errors become InputError with file:line:column)
// and applies the `section.key=value` overrides.
toml::table parse_scene_table(const std::string& text, const std::string& path,
                              const std::vector<std::string>& overrides);

// The Scene of a parsed (and overridden) table; `text` and `overrides` are kept for
// checkpoints. Every section and key is checked as in load_scene_text.
Scene scene_from_table(const toml::table& root, const std::string& path, const std::string& text,
                       const std::vector<std::string>& overrides);

}  // namespace kdem::detail
