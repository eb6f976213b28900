// Names shared by the study's spec (src/study/study_spec.cpp) and its run and analysis
// (src/study/study.cpp): sweep keys, numbers and values as they appear in folder names,
// labels and tables. Private to kdem; no Kokkos, no toml++.
#pragma once

#include <cctype>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <utility>
#include <vector>

namespace kdem::detail {

inline constexpr const char* kSeedKey = "run.seed";
inline constexpr const char* kOpeningKey = "hopper.opening";

// The shortest of 15..17 significant digits that reads back as the same double
// (0.9, not 0.90000000000000002), so names and tables stay readable.
inline std::string shortest_double(double v) {
  char buf[64];
  for (int digits = 15; digits <= 17; ++digits) {
    std::snprintf(buf, sizeof buf, "%.*g", digits, v);
    if (std::strtod(buf, nullptr) == v) break;
  }
  return buf;
}

// "hopper.opening" -> "opening".
inline std::string short_name(const std::string& key) { return key.substr(key.rfind('.') + 1); }

// s with every character but [A-Za-z0-9.-_] replaced by '_' (a folder name).
inline std::string folder_safe(std::string s) {
  for (char& c : s)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '.' || c == '-' || c == '_')) c = '_';
  return s;
}

// A TOML string literal without its quotes (numbers unchanged).
inline std::string unquote(const std::string& literal) {
  if (literal.size() >= 2 && literal.front() == '"') return literal.substr(1, literal.size() - 2);
  return literal;
}

// A replica's or pile's folder name: its axis settings in key order,
// "<short key><value>" joined by '_' (mu_wall0.3_opening14.0_seed2); `none` when
// it has no settings. No index: adding values to an axis leaves every existing
// name as it was, so a grown study finds its finished runs where they are.
inline std::string settings_folder_name(const std::vector<std::pair<std::string, std::string>>& settings,
                                        const char* none) {
  std::string name;
  for (const auto& [key, value] : settings)
    name += (name.empty() ? "" : "_") + short_name(key) + folder_safe(unquote(value));
  return name.empty() ? none : name;
}

// Study folders named before the names lost their index: "r0012_<name>" for a
// replica, "p0003_<name>" for a pile. Returns <name>, or "" for any other name.
inline std::string unindexed_name(const std::string& folder, char prefix) {
  if (folder.size() < 7 || folder[0] != prefix || folder[5] != '_') return "";
  for (int k = 1; k < 5; ++k)
    if (!std::isdigit(static_cast<unsigned char>(folder[static_cast<std::size_t>(k)]))) return "";
  return folder.substr(6);
}

}  // namespace kdem::detail
