// velocity GROUP set / zero linear|angular / create: recorded by SceneBuilder,
// applied to the atoms before the first run (apply_velocities) as LAMMPS'
// velocity.cpp does.
#include <array>
#include <cmath>
#include <optional>
#include <vector>

#include "kdem/errors.hpp"
#include "kdem/lammps_scene.hpp"
#include "lammps/scene_words.hpp"

namespace kdem::lammps {

using detail::number;
using detail::refuse;

// velocity GROUP set VX VY VZ [sum yes|no] [units box|lattice] | velocity GROUP
// zero linear|angular. units lattice (the default) scales by the lattice spacing, 1 for
// LAMMPS' default lattice (none 1.0): kdem has no other lattice.
void SceneBuilder::velocity(const Command& c) {
  const auto& w = c.words;
  const std::string forms =
      "velocity GROUP set VX VY VZ [sum yes|no] [units box|lattice], velocity GROUP zero linear|angular";
  if (w.size() < 3) refuse(c, "kdem takes " + forms);
  VelocityChange change;
  change.types = group_types(c, w[1]);
  if (w[2] == "zero") {
    if (w.size() != 4 || (w[3] != "linear" && w[3] != "angular"))
      refuse(c, "kdem takes velocity GROUP zero linear|angular (no keywords)");
    change.zero_linear = w[3] == "linear";
    change.zero_angular = w[3] == "angular";
    velocities_.push_back(change);
    return;
  }
  if (w[2] == "create") return velocity_create(c, change);
  if (w[2] != "set" || w.size() < 6)
    refuse(c, "velocity style " + w[2] + " is not one kdem runs (" + forms +
                  ", velocity GROUP create T SEED ...; no scale or ramp)");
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

// velocity GROUP create T SEED [dist uniform|gaussian] [mom yes|no] [rot no]
// [loop all|local|geom] [sum yes|no] [units box|lattice].
void SceneBuilder::velocity_create(const Command& c, VelocityChange change) {
  const auto& w = c.words;
  const std::string form =
      "velocity GROUP create T SEED [dist uniform|gaussian] [mom yes|no] [rot yes|no] [loop all|local|geom] "
      "[sum yes|no]";
  if (w.size() < 5 || (w.size() - 5) % 2 != 0) refuse(c, "kdem takes " + form);
  VelocityChange::Create create;
  create.temperature = number(c, w[3]);
  if (!(create.temperature >= 0)) refuse(c, "the temperature must be 0 or above");
  create.seed = detail::whole(c, w[4], 1, 2147483646);
  for (std::size_t k = 5; k < w.size(); k += 2) {
    const std::string &key = w[k], &value = w[k + 1];
    const bool yes_no = value == "yes" || value == "no";
    if (key == "dist" && (value == "uniform" || value == "gaussian"))
      create.gaussian = value == "gaussian";
    else if (key == "mom" && yes_no)
      create.zero_momentum = value == "yes";
    else if (key == "sum" && yes_no)
      change.sum = value == "yes";
    else if (key == "loop" && (value == "all" || value == "local" || value == "geom"))
      create.loop = value == "all"     ? VelocityChange::Create::Loop::All
                    : value == "local" ? VelocityChange::Create::Loop::Local
                                       : VelocityChange::Create::Loop::Geom;
    else if (key == "units" && (value == "box" || value == "lattice"))
      continue;  // create's velocities are temperatures: no unit
    else if (key == "rot" && yes_no)
      create.zero_rotation = value == "yes";
    else
      refuse(c, "kdem takes " + form + " (no temp or bias)");
  }
  change.create = create;
  velocities_.push_back(change);
}

namespace {

using Change = SceneBuilder::VelocityChange;

bool in_group(const Change& change, const HostParticles& p, std::size_t i) {
  return change.types.empty() || change.types.count(p.type[i]) > 0;
}

// LAMMPS' group->mass and group->vcm: sums in atom order, then p / M.
void zero_linear_momentum(const Change& change, HostParticles& p) {
  double mass = 0.0;
  std::array<double, 3> momentum{0, 0, 0};
  for (std::size_t i = 0; i < p.size(); ++i)
    if (in_group(change, p, i)) {
      mass += p.mass[i];
      for (int d = 0; d < 3; ++d) momentum[d] += p.v[i][d] * p.mass[i];
    }
  if (mass <= 0.0) return;
  for (std::size_t i = 0; i < p.size(); ++i)
    if (in_group(change, p, i))
      for (int d = 0; d < 3; ++d) p.v[i][d] -= momentum[d] / mass;
}

// LAMMPS' velocity zero angular and create's rot yes (velocity.cpp
// zero_rotation): the group's angular velocity about its centre of mass, from
// its angular momentum and the inertia tensor of its atoms as points (group.cpp
// xcm, angmom, inertia, omega: sums in atom order, the tensor inverted by its
// cofactors), taken out of every atom's velocity. LAMMPS falls back to an
// eigen-decomposition where the determinant is 1e-6 or less (atoms on a line);
// kdem does not repeat that and refuses.
void zero_angular_momentum(const Change& change, HostParticles& p) {
  double mass = 0.0;
  std::array<double, 3> cm{0, 0, 0}, angmom{0, 0, 0};
  for (std::size_t i = 0; i < p.size(); ++i)
    if (in_group(change, p, i)) mass += p.mass[i];
  for (std::size_t i = 0; i < p.size(); ++i)
    if (in_group(change, p, i))
      for (int d = 0; d < 3; ++d) cm[d] += p.x[i][d] * p.mass[i];
  if (mass > 0.0)
    for (double& c : cm) c /= mass;
  double in[3][3] = {};
  for (std::size_t i = 0; i < p.size(); ++i) {
    if (!in_group(change, p, i)) continue;
    const double dx = p.x[i][0] - cm[0], dy = p.x[i][1] - cm[1], dz = p.x[i][2] - cm[2], m = p.mass[i];
    const auto& v = p.v[i];
    angmom[0] += m * (dy * v[2] - dz * v[1]);
    angmom[1] += m * (dz * v[0] - dx * v[2]);
    angmom[2] += m * (dx * v[1] - dy * v[0]);
    in[0][0] += m * (dy * dy + dz * dz);
    in[1][1] += m * (dx * dx + dz * dz);
    in[2][2] += m * (dx * dx + dy * dy);
    in[0][1] -= m * dx * dy;
    in[1][2] -= m * dy * dz;
    in[0][2] -= m * dx * dz;
  }
  in[1][0] = in[0][1];
  in[2][1] = in[1][2];
  in[2][0] = in[0][2];
  const double det = in[0][0] * in[1][1] * in[2][2] + in[0][1] * in[1][2] * in[2][0] +
                     in[0][2] * in[1][0] * in[2][1] - in[0][0] * in[1][2] * in[2][1] -
                     in[0][1] * in[1][0] * in[2][2] - in[2][0] * in[1][1] * in[0][2];
  if (!(det > 1.0e-6))
    throw InputError("velocity zero angular / rot yes: the group's inertia tensor has determinant " +
                     std::to_string(det) +
                     ", not above LAMMPS' 1e-6 (its atoms lie on a line or nearly): LAMMPS then solves by "
                     "an eigen-decomposition, which kdem does not repeat");
  double inv[3][3] = {
      {in[1][1] * in[2][2] - in[1][2] * in[2][1], -(in[0][1] * in[2][2] - in[0][2] * in[2][1]),
       in[0][1] * in[1][2] - in[0][2] * in[1][1]},
      {-(in[1][0] * in[2][2] - in[1][2] * in[2][0]), in[0][0] * in[2][2] - in[0][2] * in[2][0],
       -(in[0][0] * in[1][2] - in[0][2] * in[1][0])},
      {in[1][0] * in[2][1] - in[1][1] * in[2][0], -(in[0][0] * in[2][1] - in[0][1] * in[2][0]),
       in[0][0] * in[1][1] - in[0][1] * in[1][0]}};
  std::array<double, 3> w{};
  for (int r = 0; r < 3; ++r) {
    for (double& x : inv[r]) x /= det;
    w[r] = inv[r][0] * angmom[0] + inv[r][1] * angmom[1] + inv[r][2] * angmom[2];
  }
  for (std::size_t i = 0; i < p.size(); ++i)
    if (in_group(change, p, i)) {
      const double dx = p.x[i][0] - cm[0], dy = p.x[i][1] - cm[1], dz = p.x[i][2] - cm[2];
      p.v[i][0] -= w[1] * dz - w[2] * dy;
      p.v[i][1] -= w[2] * dx - w[0] * dz;
      p.v[i][2] -= w[0] * dy - w[1] * dx;
    }
}

// LAMMPS' velocity create (velocity.cpp): a draw per atom, of every atom by id
// (loop all), of the group's in atom order after 100 warm-up draws (loop local,
// one rank), or of each of the group's from a generator reset by its position
// (loop geom), over sqrt(m); the group's momentum removed (mom yes); then
// scaled to T by its compute temp (dof 3N - 3, 1/dof as its tfactor).
void create_velocities(const Change& change, HostParticles& p) {
  const Change::Create& create = *change.create;
  const std::vector<std::array<double, 3>> held = p.v;
  ParkMiller random(create.seed);
  const auto draw = [&] {
    std::array<double, 3> v{};
    for (double& x : v) x = create.gaussian ? random.gaussian() : random.uniform() - 0.5;
    return v;
  };
  const auto assign = [&](std::size_t i, const std::array<double, 3>& v) {
    const double factor = 1.0 / std::sqrt(p.mass[i]);
    for (int d = 0; d < 3; ++d) p.v[i][d] = v[d] * factor;
  };
  using Loop = Change::Create::Loop;
  if (create.loop == Loop::Local) {
    for (int k = 0; k < 100; ++k) random.uniform();
    for (std::size_t i = 0; i < p.size(); ++i)
      if (in_group(change, p, i)) assign(i, draw());
  } else if (create.loop == Loop::Geom) {
    for (std::size_t i = 0; i < p.size(); ++i)
      if (in_group(change, p, i)) {
        random.reset(static_cast<std::int32_t>(create.seed), p.x[i]);
        assign(i, draw());
      }
  } else {
    std::vector<std::size_t> at(p.size() + 1, p.size());
    for (std::size_t i = 0; i < p.size(); ++i) {
      if (p.id[i] < 1 || p.id[i] > static_cast<std::int64_t>(p.size()) || at[p.id[i]] != p.size())
        throw InputError(
            "velocity create loop all: the atom IDs must be 1 to N (as LAMMPS asks); use loop local");
      at[p.id[i]] = i;
    }
    for (std::size_t id = 1; id <= p.size(); ++id) {
      const std::array<double, 3> v = draw();
      if (in_group(change, p, at[id])) assign(at[id], v);
    }
  }
  if (create.zero_momentum) zero_linear_momentum(change, p);
  if (create.zero_rotation) zero_angular_momentum(change, p);
  double t = 0.0, atoms = 0.0;
  for (std::size_t i = 0; i < p.size(); ++i)
    if (in_group(change, p, i)) {
      t += (p.v[i][0] * p.v[i][0] + p.v[i][1] * p.v[i][1] + p.v[i][2] * p.v[i][2]) * p.mass[i];
      atoms += 1.0;
    }
  const double dof = 3.0 * atoms - 3.0;
  if (!(dof > 0.0))
    throw InputError("velocity create: the group has " + std::to_string(static_cast<long>(atoms)) +
                     " atom(s), and a temperature needs 2 or more (3N - 3 degrees of freedom)");
  t *= 1.0 / (dof * 1.0);
  const double factor = std::sqrt(create.temperature / t);
  for (std::size_t i = 0; i < p.size(); ++i)
    if (in_group(change, p, i))
      for (int d = 0; d < 3; ++d) {
        p.v[i][d] *= factor;
        if (change.sum) p.v[i][d] += held[i][d];
      }
}

}  // namespace

void apply_velocities(const std::vector<SceneBuilder::VelocityChange>& changes, HostParticles& p) {
  for (const SceneBuilder::VelocityChange& change : changes) {
    if (change.zero_linear) {
      zero_linear_momentum(change, p);
      continue;
    }
    if (change.zero_angular) {
      zero_angular_momentum(change, p);
      continue;
    }
    if (change.create) {
      create_velocities(change, p);
      continue;
    }
    for (std::size_t i = 0; i < p.size(); ++i)
      if (in_group(change, p, i))
        for (int d = 0; d < 3; ++d)
          if (change.set[d]) p.v[i][d] = change.sum ? p.v[i][d] + *change.set[d] : *change.set[d];
  }
}

}  // namespace kdem::lammps
