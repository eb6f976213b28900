// Names shared by the study's spec (src/study/study_spec.cpp) and its run and analysis
// (src/study/study.cpp): sweep keys, numbers and values as they appear in folder names,
// labels and tables. Private to kdem; no Kokkos, no toml++.
#pragma once

#include <cctype>
#include <cstdio>
#include <cstdlib>
#include <string>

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

}  // namespace kdem::detail
