// The words of the family's commands, read as SceneBuilder's files read them:
// a refusal names the file, line and whole command (src/lammps only).
#pragma once

#include <cmath>
#include <cstdint>
#include <exception>
#include <string>

#include "kdem/errors.hpp"
#include "kdem/lammps_input.hpp"

namespace kdem::lammps::detail {

[[noreturn]] inline void refuse(const Command& c, const std::string& why) {
  std::string line;
  for (const auto& w : c.words) line += (line.empty() ? "" : " ") + w;
  throw InputError(c.where() + ": " + line + ": " + why);
}

inline void expect_words(const Command& c, std::size_t n, const std::string& form) {
  if (c.words.size() != n) refuse(c, "kdem takes it as `" + form + "`");
}

inline void expect_value(const Command& c, std::size_t at, const std::string& value, const std::string& why) {
  if (c.words.size() <= at || c.words[at] != value) refuse(c, why);
}

inline double number(const Command& c, const std::string& word) {
  std::size_t used = 0;
  double v = 0;
  try {
    v = std::stod(word, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used != word.size() || !std::isfinite(v)) refuse(c, "'" + word + "' is not a number");
  return v;
}

// A whole number in [lo, hi], checked before any cast (a number beyond the
// integers is a refusal, not undefined behaviour).
inline std::int64_t whole(const Command& c, const std::string& word, std::int64_t lo, std::int64_t hi) {
  const double v = number(c, word);
  if (v != std::floor(v) || v < static_cast<double>(lo) || v > static_cast<double>(hi))
    refuse(c,
           "'" + word + "' is not a whole number from " + std::to_string(lo) + " to " + std::to_string(hi));
  return static_cast<std::int64_t>(v);
}

}  // namespace kdem::lammps::detail
