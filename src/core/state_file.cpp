#include "core/state_file.hpp"

#include <array>
#include <string>
#include <vector>

namespace kdem {

namespace {

void write_vec3(h5::File& f, const std::string& path, const std::vector<std::array<double, 3>>& v) {
  std::vector<double> flat;
  flat.reserve(v.size() * 3);
  for (const auto& a : v) flat.insert(flat.end(), a.begin(), a.end());
  f.write(path, flat, 3);
}

std::vector<std::array<double, 3>> read_vec3(const h5::File& f, const std::string& path) {
  const auto flat = f.read_double(path);
  std::vector<std::array<double, 3>> v(flat.size() / 3);
  for (std::size_t i = 0; i < v.size(); ++i) v[i] = {flat[3 * i], flat[3 * i + 1], flat[3 * i + 2]};
  return v;
}

std::vector<std::int64_t> to_i64(const std::vector<int>& v) {
  return std::vector<std::int64_t>(v.begin(), v.end());
}

}  // namespace

void write_engine_state(h5::File& f, const EngineState& st) {
  f.attr("/", "step", st.step);
  f.attr("/", "list_builds", st.list_builds);
  f.attr("/", "particles_removed", st.particles_removed);
  f.attr("/", "particles_lost", st.particles_lost);
  const HostParticles& p = st.particles;
  f.write("/state/id", std::vector<std::int64_t>(p.id.begin(), p.id.end()));
  f.write("/state/type", to_i64(p.type));
  f.write("/state/radius", p.radius);
  f.write("/state/mass", p.mass);
  write_vec3(f, "/state/x", p.x);
  write_vec3(f, "/state/v", p.v);
  write_vec3(f, "/state/omega", p.omega);
  write_vec3(f, "/state/force", st.force);
  write_vec3(f, "/state/torque", st.torque);
  f.write("/state/flags", std::vector<std::int64_t>(st.flags.begin(), st.flags.end()));
  f.write("/state/wall_shear", st.wall_shear, static_cast<std::size_t>(st.wall_columns));
  f.attr("/state", "wall_columns", static_cast<std::int64_t>(st.wall_columns));
  f.write("/state/pair_a", st.pair_a);
  f.write("/state/pair_b", st.pair_b);
  write_vec3(f, "/state/pair_shear", st.pair_shear);
  // The box of dumps and data files (a resumed run's dump frames keep it).
  f.write("/state/box",
          std::vector<double>{p.box_lo[0], p.box_lo[1], p.box_lo[2], p.box_hi[0], p.box_hi[1], p.box_hi[2]});
}

EngineState read_engine_state(const h5::File& f) {
  EngineState st;
  st.step = f.attr_int("/", "step");
  st.list_builds = f.attr_int("/", "list_builds");
  st.particles_removed = f.attr_int("/", "particles_removed");
  // Written since the lost box (issue 40); earlier states lost none.
  st.particles_lost = f.has_attr("/", "particles_lost") ? f.attr_int("/", "particles_lost") : 0;
  HostParticles& p = st.particles;
  p.id = f.read_int("/state/id");
  const auto type = f.read_int("/state/type");
  p.type.assign(type.begin(), type.end());
  p.radius = f.read_double("/state/radius");
  p.mass = f.read_double("/state/mass");
  p.x = read_vec3(f, "/state/x");
  p.v = read_vec3(f, "/state/v");
  p.omega = read_vec3(f, "/state/omega");
  st.force = read_vec3(f, "/state/force");
  st.torque = read_vec3(f, "/state/torque");
  const auto flags = f.read_int("/state/flags");
  st.flags.assign(flags.begin(), flags.end());
  st.wall_columns = static_cast<int>(f.attr_int("/state", "wall_columns"));
  st.wall_shear = f.read_double("/state/wall_shear");
  st.pair_a = f.read_int("/state/pair_a");
  st.pair_b = f.read_int("/state/pair_b");
  st.pair_shear = read_vec3(f, "/state/pair_shear");
  // A sealed file is kdem's own, but its arrays are checked against each other
  // all the same: the engine would index past a short one.
  const std::size_t n = p.id.size();
  const bool agree = p.type.size() == n && p.radius.size() == n && p.mass.size() == n && p.x.size() == n &&
                     p.v.size() == n && p.omega.size() == n && st.force.size() == n &&
                     st.torque.size() == n && st.flags.size() == n && st.wall_columns >= 0 &&
                     st.wall_shear.size() == n * static_cast<std::size_t>(st.wall_columns) &&
                     st.pair_b.size() == st.pair_a.size() && st.pair_shear.size() == st.pair_a.size();
  if (!agree) throw std::runtime_error("/state: its arrays disagree in length with /state/id");
  const auto box = f.read_double("/state/box");
  if (box.size() != 6)
    throw std::runtime_error("/state/box holds " + std::to_string(box.size()) + " values, not 6");
  p.box_lo = {box[0], box[1], box[2]};
  p.box_hi = {box[3], box[4], box[5]};
  return st;
}

}  // namespace kdem
