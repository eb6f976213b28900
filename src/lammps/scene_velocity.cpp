// velocity GROUP set / zero linear: recorded by SceneBuilder, applied to the
// atoms before the first run (apply_velocities) as LAMMPS' velocity.cpp does.
#include <array>
#include <optional>

#include "kdem/errors.hpp"
#include "kdem/lammps_scene.hpp"
#include "lammps/scene_words.hpp"

namespace kdem::lammps {

using detail::number;
using detail::refuse;

// velocity GROUP set VX VY VZ [sum yes|no] [units box|lattice] | velocity GROUP
// zero linear. units lattice (the default) scales by the lattice spacing, 1 for
// LAMMPS' default lattice (none 1.0): kdem has no other lattice.
void SceneBuilder::velocity(const Command& c) {
  const auto& w = c.words;
  const std::string forms =
      "velocity GROUP set VX VY VZ [sum yes|no] [units box|lattice], velocity GROUP zero linear";
  if (w.size() < 3) refuse(c, "kdem takes " + forms);
  VelocityChange change;
  change.types = group_types(c, w[1]);
  if (w[2] == "zero") {
    if (w.size() != 4 || w[3] != "linear")
      refuse(c, "kdem zeroes the linear momentum only (velocity GROUP zero linear)");
    change.zero_linear = true;
    velocities_.push_back(change);
    return;
  }
  if (w[2] != "set" || w.size() < 6)
    refuse(c, "velocity style " + w[2] + " is not one kdem runs (" + forms +
                  "; no create, scale or ramp: a granular fill starts at rest or at set velocities)");
  for (int d = 0; d < 3; ++d)
    if (w[3 + d] != "NULL") change.set[d] = number(c, w[3 + d]);
  for (std::size_t k = 6; k < w.size(); k += 2) {
    const std::string value = k + 1 < w.size() ? w[k + 1] : "";
    if (w[k] == "sum" && (value == "yes" || value == "no"))
      change.sum = value == "yes";
    else if (w[k] != "units" || (value != "box" && value != "lattice"))
      refuse(c, "kdem takes " + forms);
  }
  velocities_.push_back(change);
}

void apply_velocities(const std::vector<SceneBuilder::VelocityChange>& changes, HostParticles& p) {
  const auto in_group = [&](const SceneBuilder::VelocityChange& change, std::size_t i) {
    return change.types.empty() || change.types.count(p.type[i]) > 0;
  };
  for (const SceneBuilder::VelocityChange& change : changes) {
    if (change.zero_linear) {
      // LAMMPS' group->mass and group->vcm: sums in atom order, then p / M.
      double mass = 0.0;
      std::array<double, 3> momentum{0, 0, 0};
      for (std::size_t i = 0; i < p.size(); ++i)
        if (in_group(change, i)) {
          mass += p.mass[i];
          for (int d = 0; d < 3; ++d) momentum[d] += p.v[i][d] * p.mass[i];
        }
      if (mass <= 0.0) continue;
      for (std::size_t i = 0; i < p.size(); ++i)
        if (in_group(change, i))
          for (int d = 0; d < 3; ++d) p.v[i][d] -= momentum[d] / mass;
      continue;
    }
    for (std::size_t i = 0; i < p.size(); ++i)
      if (in_group(change, i))
        for (int d = 0; d < 3; ++d)
          if (change.set[d]) p.v[i][d] = change.sum ? p.v[i][d] + *change.set[d] : *change.set[d];
  }
}

}  // namespace kdem::lammps
