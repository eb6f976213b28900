// LAMMPS' text dump of `dump ID GROUP custom N FILE COLUMNS`, as its
// dump_custom.cpp writes one frame: the header with the box bounds in %-1.16e,
// integer columns in %d, float columns in %g or dump_modify's format float,
// one space between columns; the rows sorted by id.
#include <algorithm>
#include <cstdio>
#include <numeric>

#include "kdem/lammps_scene.hpp"
#include "kdem/snapshot.hpp"

namespace kdem::lammps {

namespace {

// The value of `column` for particle i (its LAMMPS type for "type").
double column_value(const std::string& column, const HostParticles& p, const HostForces* f, std::size_t i,
                    const SceneBuilder& b) {
  if (column == "id") return static_cast<double>(p.id[i]);
  if (column == "type") return b.lammps_type(p.type[i]);
  if (column == "radius") return p.radius[i];
  if (column == "diameter") return 2.0 * p.radius[i];
  if (column == "mass") return p.mass[i];
  static const char* const vectors[] = {"x", "y", "z", "vx", "vy", "vz", "omegax", "omegay", "omegaz"};
  for (int k = 0; k < 9; ++k)
    if (column == vectors[k]) {
      const auto& v = k < 3 ? p.x[i] : k < 6 ? p.v[i] : p.omega[i];
      return v[k % 3];
    }
  static const char* const loads[] = {"fx", "fy", "fz", "tqx", "tqy", "tqz"};
  for (int k = 0; k < 6; ++k)
    if (column == loads[k]) return (k < 3 ? f->force[i] : f->torque[i])[k % 3];
  return 0.0;  // dump_columns() holds no other
}

}  // namespace

std::string lammps_dump_frame(const SceneBuilder::Dump& dump, std::int64_t step, const HostParticles& p,
                              const HostForces* forces, const SceneBuilder& builder) {
  std::vector<std::size_t> rows;
  for (std::size_t i = 0; i < p.size(); ++i)
    if (dump.types.empty() || dump.types.count(p.type[i])) rows.push_back(i);
  std::sort(rows.begin(), rows.end(), [&](std::size_t a, std::size_t b) { return p.id[a] < p.id[b]; });
  std::string columns;
  for (const std::string& c : dump.columns) columns += (columns.empty() ? "" : " ") + c;
  std::string text = dump_frame_header(step, rows.size(), p, columns);
  char field[128];
  for (std::size_t i : rows) {
    for (std::size_t k = 0; k < dump.columns.size(); ++k) {
      const std::string& c = dump.columns[k];
      const double v = column_value(c, p, forces, i, builder);
      if (c == "id" || c == "type")
        std::snprintf(field, sizeof field, "%lld", static_cast<long long>(v));
      else
        std::snprintf(field, sizeof field, dump.float_format.c_str(), v);
      if (k > 0) text += " ";
      text += field;
    }
    text += "\n";
  }
  return text;
}

}  // namespace kdem::lammps
