// The hopper study protocol around the engine: build and fill, settle on a
// temporary floor, drain through the opening, measure on the device, analyse,
// write run.h5 / summary.json, checkpoint and resume.
#include "kdem/hopper.hpp"

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <memory>
#include <nlohmann/json.hpp>
#include <random>
#include <sstream>

#include "kdem/analysis.hpp"
#include "kdem/engine.hpp"
#include "kdem/h5.hpp"
#include "kdem/progress.hpp"
#include "kdem/run.hpp"
#include "kdem/snapshot.hpp"
#include "kdem/stability.hpp"
#include "kdem/stress.hpp"
#include "kernels/diagnostics.hpp"
#include "src/run_summary.hpp"

namespace fs = std::filesystem;

namespace kdem {

namespace {

volatile std::sig_atomic_t g_stop_signal = 0;
void on_stop_signal(int sig) { g_stop_signal = sig; }

// Uniform double in [0, 1) from the raw 64-bit output of mt19937_64, whose
// sequence the C++ standard fixes, so fills are the same on every platform.
double uniform01(std::mt19937_64& rng) { return static_cast<double>(rng() >> 11) * 0x1.0p-53; }

constexpr int kMobileType = 1;
constexpr int kBaseType = 2;

}  // namespace

namespace {

// Frozen base spheres (type 2) centred at y = 0, z = depth / 2, spaced
// base_spacing outwards from the opening; the spheres flanking the opening are
// centred at xc +- (a/2 + r), so the clear gap between them is exactly a.
int add_base(HostParticles& p, const HopperConfig& h, std::int64_t next_id) {
  const double r = 0.5 * h.diameter, xc = 0.5 * h.width;
  std::vector<double> xs;
  for (double off = 0.5 * h.opening + r; xc + off <= h.width + 1e-12; off += h.base_spacing) {
    xs.push_back(xc - off);
    xs.push_back(xc + off);
  }
  std::sort(xs.begin(), xs.end());
  for (double x : xs) p.push(next_id++, kBaseType, h.diameter, h.density, {x, 0.0, 0.5 * h.depth});
  return static_cast<int>(xs.size());
}

// `fill` uniform random centres in the box above the temporary floor; a sphere is
// kept only if it overlaps no sphere kept before it (sequential deletion in
// insertion order).
void add_fill(HostParticles& p, const HopperConfig& h, std::uint64_t seed, std::int64_t next_id) {
  const double d = h.diameter, r = 0.5 * d;
  std::mt19937_64 rng(seed);
  const double x_lo = r, x_hi = h.width - r;
  const double y_lo = r + r, y_hi = h.height - r;  // resting on the floor at y = r
  const double z_lo = r, z_hi = h.depth - r;
  const int ncx = std::max(1, static_cast<int>(h.width / d)),
            ncy = std::max(1, static_cast<int>(h.height / d));
  std::vector<std::vector<int>> cells(static_cast<std::size_t>(ncx) * ncy);
  std::vector<std::array<double, 3>> kept;
  auto cell_of = [&](double x, double y, int& cx, int& cy) {
    cx = std::min(ncx - 1, std::max(0, static_cast<int>(x / d)));
    cy = std::min(ncy - 1, std::max(0, static_cast<int>(y / d)));
  };
  auto overlaps_kept = [&](const std::array<double, 3>& c, int cx, int cy) {
    for (int dy = -1; dy <= 1; ++dy)
      for (int dx = -1; dx <= 1; ++dx) {
        const int x = cx + dx, y = cy + dy;
        if (x < 0 || y < 0 || x >= ncx || y >= ncy) continue;
        for (int j : cells[static_cast<std::size_t>(y) * ncx + x]) {
          const auto& q = kept[j];
          const double dd =
              (c[0] - q[0]) * (c[0] - q[0]) + (c[1] - q[1]) * (c[1] - q[1]) + (c[2] - q[2]) * (c[2] - q[2]);
          if (dd < d * d) return true;
        }
      }
    return false;
  };
  for (std::int64_t k = 0; k < h.fill; ++k) {
    const std::array<double, 3> c = {x_lo + (x_hi - x_lo) * uniform01(rng),
                                     y_lo + (y_hi - y_lo) * uniform01(rng),
                                     z_lo + (z_hi - z_lo) * uniform01(rng)};
    int cx, cy;
    cell_of(c[0], c[1], cx, cy);
    if (overlaps_kept(c, cx, cy)) continue;
    cells[static_cast<std::size_t>(cy) * ncx + cx].push_back(static_cast<int>(kept.size()));
    kept.push_back(c);
  }
  for (const auto& c : kept) p.push(next_id++, kMobileType, d, h.density, c);
}

// The box (for dumps and LAMMPS data files) encloses every sphere with a margin:
// LAMMPS rejects atoms on its upper bounds.
void set_hopper_box(HostParticles& p, const HopperConfig& h) {
  const double d = h.diameter;
  p.box_lo = {-d, -h.outlet_drop - 2 * d, -d};
  p.box_hi = {h.width + d, h.height + d, h.depth + d};
}

}  // namespace

HopperBuild build_hopper(const HopperConfig& h, std::uint64_t seed) {
  HopperBuild b;
  set_hopper_box(b.particles, h);
  b.base_count = add_base(b.particles, h, 1);
  add_fill(b.particles, h, seed, b.base_count + 1);
  b.inserted = static_cast<int>(h.fill);
  return b;
}

HopperBuild build_pile(const HopperConfig& h, std::uint64_t seed) {
  HopperBuild b;
  set_hopper_box(b.particles, h);
  add_fill(b.particles, h, seed, 1);
  b.inserted = static_cast<int>(h.fill);
  return b;
}

namespace {

// Pile: settled without the base (settle_base = false); the pile is written and
// either the run ends (settle_only) or the base goes in and the drain starts.
enum class Phase : int { Settle = 0, Drain = 1, Done = 2, Pile = 3 };

// Everything about the run's progress beyond the engine state; checkpointed.
struct HopperProgress {
  Phase phase = Phase::Settle;
  std::int64_t base_count = 0;
  std::int64_t inserted = 0;
  std::int64_t settle_steps = 0;
  bool settle_reached = false;
  double settle_ke = 0.0;
  std::string settle_reason;          // threshold, plateau or time_cap
  double settle_min_ke = 0.0;         // lowest mean KE per sphere past the free-fall floor
  std::int64_t settle_min_step = -1;  // ... and its step (-1: none yet)
  std::int64_t drain_start = 0;
  std::int64_t n0 = 0;
  std::int64_t last_removal = 0;
  std::int64_t last_count = 0;
  std::string end_reason;
  std::vector<double> settle_t, settle_ke_series;  // mean KE per sphere while settling
  std::vector<double> t, n;                        // N(t)
  std::vector<double> pack_t, pack_phi;            // packing fraction samples
  std::int64_t flow_samples = 0;                   // samples in the accumulators
  std::int64_t stress_samples = 0;                 // samples in the stress accumulators
  std::vector<double> stress_surface;              // free-surface height of each stress sample
  std::int64_t dump_bytes = 0;                     // LAMMPS dump size at the checkpoint
};

// Mobile spheres resting in or just above the opening (|x - xc| < a/2,
// -r <= y < 2d, speed below 0.1 sqrt(g d)): when the outflow has stopped, these
// are an arch (a clog); without them the hopper has drained down to its stagnant
// zones. A sphere falling through the opening is not resting.
int spheres_over_opening(const HostParticles& s, const HopperConfig& h, double g) {
  const double slow = 0.1 * std::sqrt(g * h.diameter);
  int count = 0;
  for (std::size_t i = 0; i < s.size(); ++i) {
    const double speed2 = s.v[i][0] * s.v[i][0] + s.v[i][1] * s.v[i][1] + s.v[i][2] * s.v[i][2];
    if (s.type[i] == kMobileType && std::fabs(s.x[i][0] - 0.5 * h.width) < 0.5 * h.opening &&
        s.x[i][1] >= -0.5 * h.diameter && s.x[i][1] < 2 * h.diameter && speed2 < slow * slow)
      ++count;
  }
  return count;
}

// Replica r's view of an engine. On a single run the unindexed calls are used:
// they are the reference that a batch member's indexed calls equal to the bit.
int replica_particles(const Engine& e, int r) {
  return e.replicas() == 1 ? e.particle_count() : e.particle_count(r);
}
HostParticles replica_snapshot(const Engine& e, int r) {
  return e.replicas() == 1 ? e.snapshot() : e.snapshot(r);
}
double replica_kinetic_energy(const Engine& e, int r) {
  return e.replicas() == 1 ? e.kinetic_energy() : e.kinetic_energy(r);
}

WallSet hopper_walls(const HopperConfig& h, const ContactParams& contact, bool with_floor) {
  WallSet ws;
  WallParams side;
  side.axis = 0;
  side.has_lo = side.has_hi = true;
  side.lo = 0.0;
  side.hi = h.width;
  side.contact = contact;
  side.contact.mu = h.mu_side;
  ws.wall[ws.count++] = side;
  WallParams face;
  face.axis = 2;
  face.has_lo = face.has_hi = true;
  face.lo = 0.0;
  face.hi = h.depth;
  face.contact = contact;
  face.contact.mu = h.mu_wall;
  if (h.band_height > 0) {
    face.has_band = true;
    face.band_below_y = h.band_height;
    face.band_mu = h.band_mu;
  }
  ws.wall[ws.count++] = face;
  if (with_floor) {  // the temporary plane on top of the base: y = r
    WallParams floor;
    floor.axis = 1;
    floor.has_lo = true;
    floor.lo = 0.5 * h.diameter;
    floor.contact = contact;
    ws.wall[ws.count++] = floor;
  }
  return ws;
}

kernels::HopperProbe make_probe(const HopperConfig& h, double g) {
  kernels::HopperProbe p;
  p.xc = 0.5 * h.width;
  p.half_open = 0.5 * h.opening;
  p.box_lo_y = -0.5 * h.diameter;
  p.box_hi_y = 0.5 * h.diameter;
  p.exit_bin = h.exit_bin;
  p.exit_bins = std::max(1, static_cast<int>(std::ceil(h.opening / h.exit_bin - 1e-9)));
  p.cell = h.field_cell;
  p.field_nx = std::max(1, static_cast<int>(std::ceil(h.width / h.field_cell - 1e-9)));
  p.field_ny = std::max(1, static_cast<int>(std::ceil(h.field_height / h.field_cell - 1e-9)));
  p.centre_ny = std::max(1, static_cast<int>(std::ceil(h.field_height - 1e-9)));
  p.g = g;
  return p;
}

kernels::StressProbe make_stress_probe(const HopperConfig& h) {
  kernels::StressProbe p;
  p.y0 = 0.0;  // the base
  p.h = h.stress_slab;
  p.slabs = std::max(1, static_cast<int>(std::ceil(h.height / h.stress_slab - 1e-9)));
  p.area = h.width * h.depth;
  return p;
}

using Acc = kernels::FlowAccumulators<MemSpace>;
using StressAcc = kernels::StressAccumulators<MemSpace>;

std::vector<std::int64_t> to_host(const Acc::acc_view& v) {
  auto h = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), v);
  std::vector<std::int64_t> out(v.extent(0));
  for (std::size_t i = 0; i < out.size(); ++i) out[i] = h(i);
  return out;
}

void from_host(const Acc::acc_view& v, const std::vector<std::int64_t>& data) {
  if (data.size() != v.extent(0)) throw InputError("checkpoint accumulator size does not match the scene");
  auto h = Kokkos::create_mirror_view(v);
  for (std::size_t i = 0; i < data.size(); ++i) h(i) = data[i];
  Kokkos::deep_copy(v, h);
}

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

// --- checkpoints -------------------------------------------------------------

constexpr const char* kCheckpointKind = "kdem hopper checkpoint";  // the file's /kind

const char* kAccNames[] = {"exit_count",   "exit_h",    "field_count",    "field_vx",       "field_vy",
                           "centre_count", "centre_vy", "stress_contact", "stress_kinetic", "stress_mass"};
// Positions of the sums in acc_list (and in the host copies of it), as in kAccNames.
enum : std::size_t {
  kAccExitCount = 0,
  kAccExitH,
  kAccFieldCount,
  kAccFieldVx,
  kAccFieldVy,
  kAccCentreCount,
  kAccCentreVy,
  kAccStressContact,
  kAccStressKinetic,
  kAccStressMass
};

std::vector<Acc::acc_view> acc_list(const Acc& a, const StressAcc& s) {
  return {a.exit_count,   a.exit_h,    a.field_count, a.field_vx, a.field_vy,
          a.centre_count, a.centre_vy, s.contact,     s.kinetic,  s.mass};
}

// The scene a state belongs to: its text, path and --set overrides.
void write_scene_record(h5::File& f, const Scene& scene) {
  f.attr("/", "scene", scene.source);
  f.attr("/", "scene_text", scene.text);
  std::string overrides;
  for (const auto& o : scene.overrides) overrides += o + "\n";
  f.attr("/", "overrides", overrides);
}

void write_engine_state(h5::File& f, const EngineState& st) {
  f.attr("/", "step", st.step);
  f.attr("/", "list_builds", st.list_builds);
  f.attr("/", "particles_removed", st.particles_removed);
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
}

EngineState read_engine_state(const h5::File& f) {
  EngineState st;
  st.step = f.attr_int("/", "step");
  st.list_builds = f.attr_int("/", "list_builds");
  st.particles_removed = f.attr_int("/", "particles_removed");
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
  return st;
}

// What the settle phase leaves behind (in checkpoints and piles).
void write_settle_progress(h5::File& f, const HopperProgress& hp) {
  f.group("/progress");
  f.attr("/progress", "inserted", hp.inserted);
  f.attr("/progress", "settle_steps", hp.settle_steps);
  f.attr("/progress", "settle_reached", static_cast<std::int64_t>(hp.settle_reached));
  f.attr("/progress", "settle_ke", hp.settle_ke);
  f.attr("/progress", "settle_reason", hp.settle_reason.empty() ? std::string("-") : hp.settle_reason);
  f.attr("/progress", "settle_min_ke", hp.settle_min_ke);
  f.attr("/progress", "settle_min_step", hp.settle_min_step);
  f.write("/progress/settle_t", hp.settle_t);
  f.write("/progress/settle_ke", hp.settle_ke_series);
}

void read_settle_progress(const h5::File& f, HopperProgress& hp) {
  hp.inserted = f.attr_int("/progress", "inserted");
  hp.settle_steps = f.attr_int("/progress", "settle_steps");
  hp.settle_reached = f.attr_int("/progress", "settle_reached") != 0;
  hp.settle_ke = f.attr_double("/progress", "settle_ke");
  hp.settle_reason = f.attr_string("/progress", "settle_reason");
  if (hp.settle_reason == "-") hp.settle_reason.clear();
  hp.settle_min_ke = f.attr_double("/progress", "settle_min_ke");
  hp.settle_min_step = f.attr_int("/progress", "settle_min_step");
  hp.settle_t = f.read_double("/progress/settle_t");
  hp.settle_ke_series = f.read_double("/progress/settle_ke");
}

void write_checkpoint(const fs::path& out, const Scene& scene, const Engine& engine, const HopperProgress& hp,
                      const Acc& acc, const StressAcc& stress) {
  const fs::path final_path = out / "checkpoint.h5";
  const fs::path tmp = out / "checkpoint.h5.tmp";
  {
    h5::File f(tmp.string(), h5::File::Mode::Create);
    f.attr("/", "kind", std::string(kCheckpointKind));
    write_scene_record(f, scene);
    write_settle_progress(f, hp);
    f.attr("/progress", "phase", static_cast<std::int64_t>(hp.phase));
    f.attr("/progress", "base_count", hp.base_count);
    f.attr("/progress", "drain_start", hp.drain_start);
    f.attr("/progress", "n0", hp.n0);
    f.attr("/progress", "last_removal", hp.last_removal);
    f.attr("/progress", "last_count", hp.last_count);
    f.attr("/progress", "flow_samples", hp.flow_samples);
    f.attr("/progress", "stress_samples", hp.stress_samples);
    f.write("/progress/stress_surface", hp.stress_surface);
    f.attr("/progress", "dump_bytes", hp.dump_bytes);
    f.write("/progress/t", hp.t);
    f.write("/progress/n", hp.n);
    f.write("/progress/pack_t", hp.pack_t);
    f.write("/progress/pack_phi", hp.pack_phi);
    const auto views = acc_list(acc, stress);
    for (std::size_t k = 0; k < views.size(); ++k)
      f.write(std::string("/acc/") + kAccNames[k], to_host(views[k]));
    write_engine_state(f, engine.save_state());
  }
  fs::rename(tmp, final_path);
}

EngineState read_checkpoint(const fs::path& file, HopperProgress& hp,
                            std::vector<std::vector<std::int64_t>>& acc) {
  h5::File f(file.string(), h5::File::Mode::Read);
  read_settle_progress(f, hp);
  hp.phase = static_cast<Phase>(f.attr_int("/progress", "phase"));
  hp.base_count = f.attr_int("/progress", "base_count");
  hp.drain_start = f.attr_int("/progress", "drain_start");
  hp.n0 = f.attr_int("/progress", "n0");
  hp.last_removal = f.attr_int("/progress", "last_removal");
  hp.last_count = f.attr_int("/progress", "last_count");
  hp.flow_samples = f.attr_int("/progress", "flow_samples");
  hp.stress_samples = f.attr_int("/progress", "stress_samples");
  hp.stress_surface = f.read_double("/progress/stress_surface");
  hp.dump_bytes = f.attr_int("/progress", "dump_bytes");
  hp.t = f.read_double("/progress/t");
  hp.n = f.read_double("/progress/n");
  hp.pack_t = f.read_double("/progress/pack_t");
  hp.pack_phi = f.read_double("/progress/pack_phi");
  acc.clear();
  for (const char* name : kAccNames) acc.push_back(f.read_int(std::string("/acc/") + name));
  return read_engine_state(f);
}

// --- piles (hopper.settle_base = false) ---------------------------------------

// The scene keys a settled pile depends on: it drains only in a scene that agrees
// on every one (the opening, the drain and the measurements may differ).
std::vector<std::pair<std::string, double>> pile_keys(const Scene& s) {
  const HopperConfig& h = *s.hopper;
  return {{"hopper.width", h.width},
          {"hopper.height", h.height},
          {"hopper.depth", h.depth},
          {"hopper.fill", static_cast<double>(h.fill)},
          {"hopper.diameter", h.diameter},
          {"hopper.density", h.density},
          {"hopper.mu_wall", h.mu_wall},
          {"hopper.mu_side", h.mu_side},
          {"hopper.band_height", h.band_height},
          {"hopper.band_mu", h.band_mu},
          {"hopper.settle_ke", h.settle_ke},
          {"hopper.settle_max_time", h.settle_max_time},
          {"hopper.settle_check_every", static_cast<double>(h.settle_check_every)},
          {"hopper.settle_window", h.settle_window},
          {"run.seed", static_cast<double>(s.run.seed)},
          {"run.dt", s.run.dt},
          {"contact.kn", s.contact.kn},
          {"contact.kt", s.contact.kt},
          {"contact.gamma_n", s.contact.gamma_n},
          {"contact.gamma_t", s.contact.gamma_t},
          {"contact.mu", s.contact.mu},
          {"gravity.x", s.gravity[0]},
          {"gravity.y", s.gravity[1]},
          {"gravity.z", s.gravity[2]}};
}

// OUT/settled.h5: the settled pile's engine state, its settle record and the
// keys it depends on; written to a temporary name, then renamed.
void write_pile(const fs::path& out, const Scene& scene, const HopperProgress& hp, const EngineState& st) {
  const fs::path tmp = out / "settled.h5.tmp";
  {
    h5::File f(tmp.string(), h5::File::Mode::Create);
    f.attr("/", "kind", std::string("kdem hopper pile"));
    write_scene_record(f, scene);
    f.group("/pile");
    for (const auto& [key, v] : pile_keys(scene)) f.attr("/pile", key, v);
    write_settle_progress(f, hp);
    write_engine_state(f, st);
  }
  fs::rename(tmp, out / "settled.h5");
}

// The first pile key on which the pile file at `path` and the scene differ,
// written "key = pile value, this scene has value"; empty when they agree.
std::string pile_key_mismatch(const h5::File& f, const Scene& scene) {
  for (const auto& [key, v] : pile_keys(scene)) {
    const double pile_value = f.attr_double("/pile", key);
    if (pile_value != v)
      return key + " = " + std::to_string(pile_value) + ", this scene has " + std::to_string(v);
  }
  return {};
}

// The pile of scene.hopper->pile, checked against the scene (InputError naming
// the first key that differs).
EngineState read_pile(const Scene& scene, HopperProgress& hp) {
  const std::string& path = scene.hopper->pile;
  if (!fs::exists(path))
    throw InputError(scene.source + ": hopper.pile '" + path +
                     "' does not exist (a run with hopper.settle_base "
                     "= false writes OUT/settled.h5; paths are relative to the working directory)");
  try {
    h5::File f(path, h5::File::Mode::Read);
    if (f.attr_string("/", "kind") != "kdem hopper pile")
      throw InputError(scene.source + ": hopper.pile '" + path + "' is not a kdem settled pile");
    const std::string mismatch = pile_key_mismatch(f, scene);
    if (!mismatch.empty())
      throw InputError(scene.source + ": hopper.pile '" + path + "' was settled with " + mismatch +
                       ": a pile drains only in the scene it settled in (any opening, drain and "
                       "measurement keys)");
    read_settle_progress(f, hp);
    return read_engine_state(f);
  } catch (const InputError&) {
    throw;
  } catch (const std::runtime_error& e) {
    throw InputError(scene.source + ": hopper.pile '" + path + "' is not a readable kdem pile (" + e.what() +
                     ")");
  }
}

// The drain's starting state: the pile with this scene's base put in below the
// floor (ids after the pile's, no force and no history yet).
EngineState pile_with_base(const HopperConfig& h, const EngineState& pile, int& base_count) {
  EngineState st = pile;
  std::int64_t next_id = 1;
  for (std::int64_t id : pile.particles.id) next_id = std::max(next_id, id + 1);
  base_count = add_base(st.particles, h, next_id);
  const std::size_t n = st.particles.size();
  st.force.resize(n, {0.0, 0.0, 0.0});
  st.torque.resize(n, {0.0, 0.0, 0.0});
  st.flags.resize(n, kFrozen);
  st.wall_shear.resize(n * static_cast<std::size_t>(st.wall_columns), 0.0);
  return st;
}

// --- results -------------------------------------------------------------------

struct FieldResult {
  std::vector<double> vx, vy, speed, count;  // ny x nx, row-major
  std::vector<double> curve_x, curve10, curve50;
  double bulk_speed = 0;
  bool band_in_pile = false;
  double band_occupancy = 0;
};

double fixed_mean(std::int64_t sum, std::int64_t count) {
  return count > 0 ? static_cast<double>(sum) / kernels::kFixedScale / static_cast<double>(count)
                   : std::numeric_limits<double>::quiet_NaN();
}

FieldResult analyse_field(const kernels::HopperProbe& pr, double opening,
                          const std::vector<std::int64_t>& cnt, const std::vector<std::int64_t>& sx,
                          const std::vector<std::int64_t>& sy) {
  FieldResult r;
  const int nx = pr.field_nx, ny = pr.field_ny;
  const std::size_t cells = static_cast<std::size_t>(nx) * ny;
  r.vx.assign(cells, NAN);
  r.vy.assign(cells, NAN);
  r.speed.assign(cells, NAN);
  r.count.assign(cells, 0);
  for (std::size_t c = 0; c < cells; ++c) {
    r.count[c] = static_cast<double>(cnt[c]);
    if (cnt[c] == 0) continue;
    r.vx[c] = fixed_mean(sx[c], cnt[c]);
    r.vy[c] = fixed_mean(sy[c], cnt[c]);
    r.speed[c] = std::hypot(r.vx[c], r.vy[c]);
  }
  const SpeedCurves c = speed_curves(r.speed, r.count, nx, ny, pr.cell, opening);
  r.bulk_speed = c.bulk_speed;
  r.band_in_pile = c.band_in_pile;
  r.band_occupancy = c.band_occupancy;
  r.curve_x = c.curve_x;
  r.curve10 = c.curve10;
  r.curve50 = c.curve50;
  return r;
}

// The free surface of the sample just taken, from its per-slab masses.
double sample_surface(const kernels::StressProbe& pr, const StressAcc& a) {
  const std::vector<std::int64_t> moments = to_host(a.moments);
  std::vector<double> mass(static_cast<std::size_t>(pr.slabs));
  for (int k = 0; k < pr.slabs; ++k)
    mass[k] = static_cast<double>(moments[static_cast<std::size_t>(k) * kernels::kSlabMoments]);
  return surface_height(mass, pr.y0, pr.h);
}

struct StressProfile {
  std::vector<double> y, contact, kinetic, phi;  // contact, kinetic: slabs x 9, row-major
  std::vector<double> total_yy;
  double surface_mean = NAN, fit_y_min = 0;
  JanssenFit fit;
};

StressProfile analyse_stress(const HopperConfig& h, const kernels::StressProbe& pr, const HopperProgress& hp,
                             const std::vector<std::vector<std::int64_t>>& acc) {
  StressProfile r;
  const double samples = static_cast<double>(hp.stress_samples);
  auto mean = [&](std::int64_t sum) {
    return hp.stress_samples > 0 ? static_cast<double>(sum) / kernels::kFixedScale / samples
                                 : std::numeric_limits<double>::quiet_NaN();
  };
  const double volume = pr.h * pr.area;
  for (int k = 0; k < pr.slabs; ++k) {
    r.y.push_back(pr.y0 + (k + 0.5) * pr.h);
    for (int c = 0; c < kernels::kStressComponents; ++c) {
      const std::size_t i = static_cast<std::size_t>(k) * kernels::kStressComponents + c;
      r.contact.push_back(mean(acc[kAccStressContact][i]));
      r.kinetic.push_back(mean(acc[kAccStressKinetic][i]));
    }
    r.phi.push_back(mean(acc[kAccStressMass][k]) / h.density / volume);  // sphere volume = m / density
    const std::size_t yy = static_cast<std::size_t>(k) * kernels::kStressComponents + 4;
    r.total_yy.push_back(r.contact[yy] + r.kinetic[yy]);
  }
  if (!hp.stress_surface.empty()) {
    r.surface_mean = 0;
    for (double v : hp.stress_surface) r.surface_mean += v;
    r.surface_mean /= static_cast<double>(hp.stress_surface.size());
  }
  // Below about one opening width above the base the converging flow unloads the
  // pile: no Janssen column there.
  r.fit_y_min = h.opening;
  r.fit = fit_janssen_profile(r.y, r.total_yy, hp.stress_surface, r.fit_y_min);
  return r;
}

void write_stress(h5::File& f, const kernels::StressProbe& pr, const HopperProgress& hp,
                  const StressProfile& s) {
  f.group("/stress");
  f.attr("/stress", "description",
         std::string("slab-averaged stress, compressive positive: contact (1/V) sum f_a r_b w over touching "
                     "pairs, kinetic (1/V) sum m v'_a v'_b about the slab mean velocity; units m g / d^2"));
  f.attr("/stress", "components", std::string("xx,xy,xz,yx,yy,yz,zx,zy,zz"));
  f.attr("/stress", "slab", pr.h);
  f.attr("/stress", "y0", pr.y0);
  f.attr("/stress", "samples", hp.stress_samples);
  f.attr("/stress", "surface_mean", s.surface_mean);
  f.attr("/stress", "janssen_S", s.fit.S);
  f.attr("/stress", "janssen_S_err", s.fit.S_err);
  f.attr("/stress", "janssen_lambda", s.fit.lambda);
  f.attr("/stress", "janssen_lambda_err", s.fit.lambda_err);
  f.attr("/stress", "janssen_points", static_cast<std::int64_t>(s.fit.points));
  f.attr("/stress", "janssen_converged", static_cast<std::int64_t>(s.fit.ok));
  f.attr("/stress", "janssen_y_min", s.fit_y_min);
  f.attr("/stress", "janssen_rms", s.fit.rms);
  f.write("/stress/y", s.y);
  f.write("/stress/contact", s.contact, kernels::kStressComponents);
  f.write("/stress/kinetic", s.kinetic, kernels::kStressComponents);
  f.write("/stress/phi", s.phi);
  f.write("/stress/surface_y", hp.stress_surface);
}

// A finished run's measurements, computed once for run.h5, summary.json and the
// printed summary: the flow-rate fit over the steady window, the packing
// fraction at the opening (NAN without samples; sd 0 with one), the exit
// profile, velocity field, centre line and stress from the accumulators.
struct HopperResults {
  FlowFit fit;
  double phi_mean = NAN, phi_std = NAN;
  std::vector<double> dndt, fill_fraction;
  std::vector<double> exit_x, exit_h, exit_n;  // x from the opening centre, h = v^2 / 2g
  FieldResult field;
  std::vector<double> centre_y, centre_vy, centre_ay, centre_n;
  bool stress_on = false;
  StressProfile stress;
  int particles_now = 0;
  std::int64_t mobile_left = 0;
  double settle_time = 0;
};

void packing_stats(const std::vector<double>& phi, HopperResults& r) {
  if (phi.empty()) return;
  r.phi_mean = 0;
  for (double v : phi) r.phi_mean += v;
  r.phi_mean /= phi.size();
  double var = 0;
  for (double v : phi) var += (v - r.phi_mean) * (v - r.phi_mean);
  r.phi_std = phi.size() > 1 ? std::sqrt(var / (phi.size() - 1)) : 0.0;
}

// The centre line's v_y per 1x1 cell and a_y = v_y dv_y/dy by central differences.
void centreline(const kernels::HopperProbe& pr, const std::vector<std::vector<std::int64_t>>& acc,
                HopperResults& r) {
  for (int y = 0; y < pr.centre_ny; ++y) {
    r.centre_y.push_back(y + 0.5);
    r.centre_vy.push_back(fixed_mean(acc[kAccCentreVy][y], acc[kAccCentreCount][y]));
    r.centre_n.push_back(static_cast<double>(acc[kAccCentreCount][y]));
  }
  for (int y = 0; y < pr.centre_ny; ++y) {
    const int lo = std::max(0, y - 1), hi = std::min(pr.centre_ny - 1, y + 1);
    r.centre_ay.push_back(hi > lo ? r.centre_vy[y] * (r.centre_vy[hi] - r.centre_vy[lo]) /
                                        (r.centre_y[hi] - r.centre_y[lo])
                                  : NAN);
  }
}

HopperResults hopper_results(const Scene& scene, const Engine& engine, int replica, const HopperProgress& hp,
                             const kernels::HopperProbe& pr, const kernels::StressProbe& spr,
                             const std::vector<std::vector<std::int64_t>>& acc) {
  const HopperConfig& h = *scene.hopper;
  HopperResults r;
  r.fit = fit_flow_rate(hp.t, hp.n, static_cast<double>(hp.n0), h.steady_from, h.steady_to,
                        static_cast<int>(h.flow_rate_batches), h.steady_after);
  packing_stats(hp.pack_phi, r);
  r.dndt = central_derivative(hp.t, hp.n);
  r.fill_fraction.resize(hp.n.size());
  for (std::size_t i = 0; i < r.fill_fraction.size(); ++i)
    r.fill_fraction[i] = hp.n0 > 0 ? hp.n[i] / static_cast<double>(hp.n0) : 0.0;
  for (int b = 0; b < pr.exit_bins; ++b) {
    r.exit_x.push_back(-pr.half_open + (b + 0.5) * pr.exit_bin);
    r.exit_h.push_back(fixed_mean(acc[kAccExitH][b], acc[kAccExitCount][b]));
    r.exit_n.push_back(static_cast<double>(acc[kAccExitCount][b]));
  }
  r.field = analyse_field(pr, h.opening, acc[kAccFieldCount], acc[kAccFieldVx], acc[kAccFieldVy]);
  centreline(pr, acc, r);
  r.stress_on = h.stress_every > 0;
  if (r.stress_on) r.stress = analyse_stress(h, spr, hp, acc);
  r.particles_now = replica_particles(engine, replica);
  r.mobile_left = r.particles_now - hp.base_count;
  r.settle_time = hp.settle_steps * scene.run.dt;
  return r;
}

// run.h5 root attributes and /parameters: what ran, with which keys.
void write_run_parameters(h5::File& f, const Scene& scene, const RuntimeInfo& info,
                          const HopperProgress& hp) {
  const HopperConfig& h = *scene.hopper;
  const double dt = scene.run.dt;
  f.attr("/", "kdem_version", info.kdem_version);
  f.attr("/", "backend", info.backend);
  f.attr("/", "kokkos_version", info.kokkos_version);
  f.attr("/", "threads", static_cast<std::int64_t>(info.threads));
  f.attr("/", "scene", scene.source);
  f.attr("/", "units", std::string("reduced: length d (sphere diameter), mass m, time tau = sqrt(d/g)"));
  f.attr("/", "end_reason", hp.end_reason);
  f.group("/parameters");
  const std::pair<const char*, double> params[] = {{"width", h.width},
                                                   {"height", h.height},
                                                   {"depth", h.depth},
                                                   {"opening", h.opening},
                                                   {"diameter", h.diameter},
                                                   {"density", h.density},
                                                   {"mu_wall", h.mu_wall},
                                                   {"mu_side", h.mu_side},
                                                   {"band_height", h.band_height},
                                                   {"band_mu", h.band_mu},
                                                   {"base_spacing", h.base_spacing},
                                                   {"settle_ke", h.settle_ke},
                                                   {"settle_max_time", h.settle_max_time},
                                                   {"outlet_drop", h.outlet_drop},
                                                   {"clog_time", h.clog_time},
                                                   {"drain_max_time", h.drain_max_time},
                                                   {"field_cell", h.field_cell},
                                                   {"field_height", h.field_height},
                                                   {"exit_bin", h.exit_bin},
                                                   {"steady_from", h.steady_from},
                                                   {"steady_to", h.steady_to},
                                                   {"steady_after", h.steady_after},
                                                   {"dt", dt},
                                                   {"skin", scene.neighbor.skin},
                                                   {"kn", scene.contact.kn},
                                                   {"kt", scene.contact.kt},
                                                   {"gamma_n", scene.contact.gamma_n},
                                                   {"gamma_t", scene.contact.gamma_t},
                                                   {"mu", scene.contact.mu},
                                                   {"gravity_y", scene.gravity[1]},
                                                   {"physical_diameter_m", scene.physical.diameter_m},
                                                   {"physical_density_g_cm3", scene.physical.density_g_cm3},
                                                   {"physical_g_m_s2", scene.physical.g_m_s2}};
  for (const auto& [k, v] : params) f.attr("/parameters", k, v);
  f.attr("/parameters", "fill", h.fill);
  f.attr("/parameters", "seed", static_cast<std::int64_t>(scene.run.seed));
  f.attr("/parameters", "sample_every", h.sample_every);
  f.attr("/parameters", "packing_every", h.packing_every);
  f.attr("/parameters", "field_every", h.field_every);
  f.attr("/parameters", "stress_every", h.stress_every);
  f.attr("/parameters", "stress_slab", h.stress_slab);
}

// run.h5 measurement groups: N(t), flow, packing, exit profile, field, centre
// line and stress.
void write_run_measurements(h5::File& f, const Scene& scene, const HopperProgress& hp, const HopperResults& r,
                            const kernels::HopperProbe& pr, const kernels::StressProbe& spr) {
  const HopperConfig& h = *scene.hopper;
  const FlowFit& fit = r.fit;
  const FieldResult& field = r.field;
  f.group("/timeseries");
  f.attr("/timeseries", "description",
         std::string("N(t): mobile spheres in the system; t from the start of the drain"));
  f.write("/timeseries/t", hp.t);
  f.write("/timeseries/N", hp.n);
  f.write("/timeseries/fill_fraction", r.fill_fraction);
  f.write("/timeseries/dNdt", r.dndt);
  f.group("/flow");
  f.attr("/flow", "rate", fit.rate);
  f.attr("/flow", "rate_err", fit.rate_err);
  f.attr("/flow", "rate_g_per_s", rate_g_per_s(fit.rate, scene.physical));
  f.attr("/flow", "rate_err_g_per_s", rate_g_per_s(fit.rate_err, scene.physical));
  f.attr("/flow", "t_begin", fit.t_begin);
  f.attr("/flow", "t_end", fit.t_end);
  f.attr("/flow", "points", static_cast<std::int64_t>(fit.points));
  f.attr("/flow", "rate_err_ols", fit.rate_err_ols);
  f.attr("/flow", "batches", static_cast<std::int64_t>(fit.batches));
  f.attr("/flow", "rel_err_target", h.flow_rate_rel_err);
  f.attr("/flow", "units", std::string("particles/tau"));
  f.group("/packing");
  f.write("/packing/t", hp.pack_t);
  f.write("/packing/phi", hp.pack_phi);
  f.attr("/packing", "mean", r.phi_mean);
  f.attr("/packing", "std", r.phi_std);
  f.group("/exit");
  f.write("/exit/x", r.exit_x);
  f.write("/exit/h", r.exit_h);
  f.write("/exit/count", r.exit_n);
  f.attr("/exit", "description",
         std::string("h = v^2/2g of spheres in the opening box, by x from the opening centre"));
  f.group("/field");
  f.attr("/field", "cell", pr.cell);
  f.attr("/field", "nx", static_cast<std::int64_t>(pr.field_nx));
  f.attr("/field", "ny", static_cast<std::int64_t>(pr.field_ny));
  f.attr("/field", "bulk_speed", field.bulk_speed);
  f.attr("/field", "band_in_pile", static_cast<std::int64_t>(field.band_in_pile));
  f.attr("/field", "band_occupancy", field.band_occupancy);
  f.attr("/field", "samples", hp.flow_samples);
  f.write("/field/vx", field.vx, pr.field_nx);
  f.write("/field/vy", field.vy, pr.field_nx);
  f.write("/field/speed", field.speed, pr.field_nx);
  f.write("/field/count", field.count, pr.field_nx);
  f.write("/field/curve_x", field.curve_x);
  f.write("/field/curve10_y", field.curve10);
  f.write("/field/curve50_y", field.curve50);
  f.group("/centreline");
  f.write("/centreline/y", r.centre_y);
  f.write("/centreline/vy", r.centre_vy);
  f.write("/centreline/ay", r.centre_ay);
  f.write("/centreline/count", r.centre_n);
  if (r.stress_on) write_stress(f, spr, hp, r.stress);
}

// run.h5 /settle and /final_state (sorted by id); output.final_data gets the
// same end state as a LAMMPS data file.
void write_run_end_state(h5::File& f, const fs::path& out, const Scene& scene, const Engine& engine,
                         int replica, const HopperProgress& hp, const HopperResults& r) {
  const HopperConfig& h = *scene.hopper;
  f.group("/settle");
  f.attr("/settle", "time", r.settle_time);
  f.attr("/settle", "reached", static_cast<std::int64_t>(hp.settle_reached));
  f.attr("/settle", "ke_per_particle", hp.settle_ke);
  f.attr("/settle", "reason", hp.settle_reason);
  f.attr("/settle", "quench", static_cast<std::int64_t>(h.settle_quench));
  f.attr("/settle", "base", static_cast<std::int64_t>(h.settle_base && h.pile.empty()));
  f.attr("/settle", "pile", h.pile);
  f.write("/settle/t", hp.settle_t);
  f.write("/settle/ke_per_particle", hp.settle_ke_series);
  const HostParticles s = replica_snapshot(engine, replica);
  std::vector<std::size_t> order(s.size());
  for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return s.id[a] < s.id[b]; });
  std::vector<std::int64_t> id, type;
  std::vector<double> radius, x, v, w;
  for (std::size_t k : order) {
    id.push_back(s.id[k]);
    type.push_back(s.type[k]);
    radius.push_back(s.radius[k]);
    x.insert(x.end(), s.x[k].begin(), s.x[k].end());
    v.insert(v.end(), s.v[k].begin(), s.v[k].end());
    w.insert(w.end(), s.omega[k].begin(), s.omega[k].end());
  }
  f.group("/final_state");
  f.write("/final_state/id", id);
  f.write("/final_state/type", type);
  f.write("/final_state/radius", radius);
  f.write("/final_state/x", x, 3);
  f.write("/final_state/v", v, 3);
  f.write("/final_state/omega", w, 3);
  // output.final_data: the same end state (base included) as a LAMMPS data file.
  if (!scene.output.final_data.empty()) write_lammps_data((out / scene.output.final_data).string(), s);
}

// OUT/run.h5, written to a temporary name, then renamed.
void write_run_h5(const fs::path& out, const Scene& scene, const RuntimeInfo& info, const Engine& engine,
                  int replica, const HopperProgress& hp, const HopperResults& r,
                  const kernels::HopperProbe& pr, const kernels::StressProbe& spr) {
  const fs::path tmp = out / "run.h5.tmp";
  {
    h5::File f(tmp.string(), h5::File::Mode::Create);
    write_run_parameters(f, scene, info, hp);
    write_run_measurements(f, scene, hp, r, pr, spr);
    write_run_end_state(f, out, scene, engine, replica, hp, r);
  }
  fs::rename(tmp, out / "run.h5");
}

// OUT/summary.json; what could not be measured is null, never 0.
void write_hopper_summary(const fs::path& out, const Scene& scene, const TimestepEstimate& est,
                          const RuntimeInfo& info, const Engine& engine, int replica,
                          const HopperProgress& hp, const HopperResults& r, double wall_seconds,
                          double particle_steps) {
  const HopperConfig& h = *scene.hopper;
  const FlowFit& fit = r.fit;
  nlohmann::json j = summary_header(info, scene, "hopper");
  j["contact_time"] = est.contact_time;
  j["stable_dt"] = est.stable_dt;
  j["opening"] = h.opening;
  j["mu_wall"] = h.mu_wall;
  j["steps"] = engine.current_step();
  j["particles"] = r.particles_now;
  j["particles_inserted"] = hp.inserted;
  j["particles_initial"] = hp.n0;
  j["particles_left"] = r.mobile_left;
  j["settle_time"] = r.settle_time;
  j["settle_reached"] = hp.settle_reached;
  j["settle_ke_per_particle"] = hp.settle_ke;
  j["settle_reason"] = hp.settle_reason;
  j["settle_quench"] = h.settle_quench;
  j["pile"] = h.pile.empty() ? nlohmann::json(nullptr) : nlohmann::json(h.pile);
  auto num = [](double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); };
  j["flow_rate"] = fit.rate;
  j["flow_rate_err"] = num(fit.rate_err);
  j["flow_rate_rel_err"] = num(fit.rate > 0 ? fit.rate_err / fit.rate : NAN);
  j["flow_rate_err_ols"] = fit.rate_err_ols;
  j["flow_rate_batches"] = fit.batches;
  j["flow_rate_g_per_s"] = rate_g_per_s(fit.rate, scene.physical);
  j["flow_rate_err_g_per_s"] = num(rate_g_per_s(fit.rate_err, scene.physical));
  j["flow_fit_points"] = fit.points;
  j["flow_fit_window"] = {fit.t_begin, fit.t_end};
  j["steady_window_time"] = fit.t_end - fit.t_begin;
  j["packing_fraction_outlet"] = num(r.phi_mean);
  j["packing_fraction_outlet_std"] = num(r.phi_std);
  j["packing_samples"] = hp.pack_phi.size();
  j["clogged"] = hp.end_reason == "clogged";
  j["end_reason"] = hp.end_reason;
  if (r.stress_on) {
    j["stress_samples"] = hp.stress_samples;
    j["janssen_S"] = num(r.stress.fit.S);
    j["janssen_S_err"] = num(r.stress.fit.S_err);
    j["janssen_lambda"] = num(r.stress.fit.lambda);
    j["janssen_lambda_err"] = num(r.stress.fit.lambda_err);
    j["janssen_fit_points"] = r.stress.fit.points;
    j["janssen_converged"] = r.stress.fit.ok;
  }
  j["drain_time"] = hp.t.empty() ? 0.0 : hp.t.back();
  j["wall_seconds"] = wall_seconds;
  j["particle_steps_per_second"] = wall_seconds > 0 ? particle_steps / wall_seconds : 0.0;
  j["list_builds"] = engine.stats().list_builds;
  std::vector<std::string> diagnostics = {"flow_rate"};
  if (h.packing_every > 0) diagnostics.push_back("packing_fraction");
  if (h.field_every > 0) {
    diagnostics.push_back("exit_profile");
    diagnostics.push_back("velocity_field");
    diagnostics.push_back("centreline_acceleration");
  }
  if (r.stress_on) diagnostics.push_back("stress");
  if (!scene.output.dump.empty()) diagnostics.push_back("dump");
  j["features"] = features_json(engine, diagnostics, replica);
  add_memory_report(j, engine, static_cast<int>(hp.n0 + hp.base_count));
  write_file_atomic((out / "summary.json").string(), j.dump(2) + "\n");
}

// Installs the SIGINT/SIGTERM handlers that set g_stop_signal for its lifetime.
struct StopSignals {
  void (*old_int)(int);
  void (*old_term)(int);
  StopSignals() {
    g_stop_signal = 0;
    old_int = std::signal(SIGINT, on_stop_signal);
    old_term = std::signal(SIGTERM, on_stop_signal);
  }
  ~StopSignals() {
    std::signal(SIGINT, old_int);
    std::signal(SIGTERM, old_term);
  }
  StopSignals(const StopSignals&) = delete;
  StopSignals& operator=(const StopSignals&) = delete;
};

// One hopper's protocol on one replica of an engine: fill, settle -> drain ->
// done with its own thresholds, walls and outlet, its measurements on its own
// particle range, its outputs. The single run (a batch of one, run_hopper) and
// every member of a batch (run_hopper_batch) go through this one code path, so
// a batch member's results are its single run's.
class HopperReplica {
 public:
  HopperReplica(const Scene& scene_in, const RuntimeInfo& info) : scene_(scene_in), info_(info) {
    const HopperConfig& h = *scene_.hopper;
    std::fprintf(stderr, "kdem %s | backend %s | Kokkos %s | %d thread(s) | hopper a=%g mu_W=%g seed=%llu\n",
                 info.kdem_version.c_str(), info.backend.c_str(), info.kokkos_version.c_str(), info.threads,
                 h.opening, h.mu_wall, static_cast<unsigned long long>(scene_.run.seed));
    out_ = scene_.output.dir;
    std::error_code ec;
    fs::create_directories(out_, ec);
    if (ec) throw InputError("output.dir '" + out_.string() + "' cannot be created: " + ec.message());
    est_ = hopper_timestep_estimate(scene_, g_);
    apply_timestep_policy(scene_, est_);
    dt_ = scene_.run.dt;
    std::fprintf(stderr,
                 "[dt] %.4g (Hertz contact time %.4g at impact speed %.3g: t_c/%.0f; stable limit %.3g)\n",
                 dt_, est_.contact_time, est_.impact_speed, est_.contact_time / dt_, est_.stable_dt);
    probe_ = make_probe(h, g_);
    acc_.allocate(probe_);
    stress_probe_ = make_stress_probe(h);
    stress_acc_.allocate(stress_probe_);
    settle_cap_ = static_cast<std::int64_t>(std::ceil(h.settle_max_time / dt_));
    // The fill starts at rest, so its kinetic energy is small at first: settling
    // cannot end before a sphere from the top of the box could have reached the floor.
    fall_steps_ = static_cast<std::int64_t>(
        std::ceil(std::sqrt(2.0 * std::max(0.0, h.height - 1.5 * h.diameter) / g_) / dt_));
    settle_window_steps_ = static_cast<std::int64_t>(std::ceil(h.settle_window / dt_));
    clog_steps_ = static_cast<std::int64_t>(std::ceil(h.clog_time / dt_));
    drain_cap_ = static_cast<std::int64_t>(std::ceil(h.drain_max_time / dt_));
  }
  HopperReplica(const HopperReplica&) = delete;
  HopperReplica& operator=(const HopperReplica&) = delete;

  // |gravity| and the timestep estimate of a hopper scene (spheres falling
  // through the box height hit at up to sqrt(2 g H)).
  static TimestepEstimate hopper_timestep_estimate(const Scene& scene, double& g) {
    const HopperConfig& h = *scene.hopper;
    g = std::sqrt(scene.gravity[0] * scene.gravity[0] + scene.gravity[1] * scene.gravity[1] +
                  scene.gravity[2] * scene.gravity[2]);
    if (!(g > 0)) throw InputError(scene.source + ": a hopper needs gravity ([gravity] g must be non-zero)");
    const double sphere_mass = h.density * M_PI * h.diameter * h.diameter * h.diameter / 6.0;
    return estimate_timestep(scene.contact, 0.5 * sphere_mass, 0.25 * h.diameter,
                             scene.run.max_speed > 0 ? scene.run.max_speed : std::sqrt(2.0 * g * h.height),
                             scene.run.dt_fraction);
  }

  const Scene& scene() const { return scene_; }
  const HopperProgress& progress() const { return hp_; }
  double dt() const { return dt_; }
  std::int64_t settle_cap() const { return settle_cap_; }
  bool done() const { return hp_.phase == Phase::Done; }

  // A fresh run: the filled hopper (also written as OUT/initial.data) as the
  // engine's scene for the settle phase.
  ReplicaSpec fill() {
    const HopperConfig& h = *scene_.hopper;
    const HopperBuild b = h.settle_base ? build_hopper(h, scene_.run.seed) : build_pile(h, scene_.run.seed);
    hp_.base_count = b.base_count;
    hp_.inserted = b.inserted;
    std::fprintf(stderr, "[fill] %d spheres inserted, %zu kept after overlap deletion, %d base spheres\n",
                 b.inserted, b.particles.size() - b.base_count, b.base_count);
    // The filled hopper as a LAMMPS data file: the same scene can be run in LAMMPS.
    write_lammps_data((out_ / "initial.data").string(), b.particles);
    fs::remove(out_ / "checkpoint.h5");
    return {settle_options(), b.particles, std::vector<int>{kBaseType}};
  }

  // A drain from hopper.pile: the pile's settle record, and the pile with this
  // scene's base as the state to restore (into an engine made with
  // settle_options()); then attach() and start_pile_drain().
  EngineState pile_start() {
    const EngineState pile = read_pile(scene_, hp_);
    int base = 0;
    EngineState st = pile_with_base(*scene_.hopper, pile, base);
    hp_.base_count = base;
    std::fprintf(stderr, "[pile] %s: %zu settled spheres, settle %s after %.4g tau; %d base spheres put in\n",
                 scene_.hopper->pile.c_str(), pile.particles.size(), hp_.settle_reason.c_str(),
                 hp_.settle_steps * dt_, base);
    return st;
  }

  // Settling without the base has ended (phase Pile): writes OUT/settled.h5 from
  // the engine's state. With settle_only the run is done; otherwise returns the
  // pile with the base, to restore into a new engine before start_pile_drain().
  EngineState settled(const EngineState& pile) {
    write_pile(out_, scene_, hp_, pile);
    std::fprintf(stderr, "%s[settle] %s: %s after %.4g tau: mean KE per sphere %.3g; pile written to %s\n",
                 progress_ && isatty(fileno(stderr)) ? "\n" : "", out_.c_str(), hp_.settle_reason.c_str(),
                 hp_.settle_steps * dt_, hp_.settle_ke, (out_ / "settled.h5").c_str());
    if (scene_.hopper->settle_only) {
      hp_.phase = Phase::Done;
      hp_.end_reason = "settled";
      return {};
    }
    int base = 0;
    EngineState st = pile_with_base(*scene_.hopper, pile, base);
    hp_.base_count = base;
    return st;
  }

  bool pile_ready() const { return hp_.phase == Phase::Pile; }
  void start_pile_drain() { start_drain(engine_->current_step()); }

  // A resumed run: progress and accumulators from OUT/checkpoint.h5, and the
  // engine state to restore (into an engine made with settle_options()).
  EngineState read_resume() {
    std::vector<std::vector<std::int64_t>> acc_host;
    EngineState st;
    try {
      st = read_checkpoint(out_ / "checkpoint.h5", hp_, acc_host);
    } catch (const std::runtime_error& e) {
      throw InputError((out_ / "checkpoint.h5").string() + " is not a readable kdem checkpoint (" + e.what() +
                       "); start the run again without --resume");
    }
    const auto views = acc_list(acc_, stress_acc_);
    for (std::size_t k = 0; k < views.size(); ++k) from_host(views[k], acc_host[k]);
    resumed_ = true;
    return st;
  }

  // The settle phase's scene; a resumed engine keeps the settle wall columns too.
  EngineOptions settle_options() const {
    EngineOptions opt = engine_options(scene_);
    opt.walls = hopper_walls(*scene_.hopper, scene_.contact, /*with_floor=*/true);
    opt.outlet = false;
    return opt;
  }

  // Binds the replica to replica r of a set-up (or restored) engine and opens
  // its snapshot outputs; `progress` (may be null) is the single run's line.
  void attach(Engine& engine, int r, Progress* progress) {
    engine_ = &engine;
    r_ = r;
    progress_ = progress;
    if (hp_.phase == Phase::Drain) open_outlet();
    if (snapshots_) return;  // a new engine for the drain from the pile: outputs stay open
    const fs::path dump_path = scene_.output.dump.empty() ? fs::path() : out_ / scene_.output.dump;
    if (!dump_path.empty()) {
      if (resumed_ && fs::exists(dump_path))
        fs::resize_file(dump_path, static_cast<std::uintmax_t>(hp_.dump_bytes));
      dump_.reset(std::fopen(dump_path.c_str(), resumed_ ? "ab" : "wb"));
      if (!dump_) throw InputError("cannot open dump file '" + dump_path.string() + "'");
    }
    snapshots_ = std::make_unique<SnapshotSeries>(out_, scene_.output.snapshots_h5);
    if (resumed_) snapshots_->resume(engine.current_step());
    if (!resumed_ && engine.current_step() == 0) write_snapshot(0);
  }

  int particles() const { return replica_particles(*engine_, r_); }

  // Before each engine step: the particle-steps this replica is about to take.
  void before_step() { particle_steps_ += particles(); }

  // After each engine step: the protocol's step (phase changes, samples, end).
  void after_step() {
    const HopperConfig& h = *scene_.hopper;
    const std::int64_t step = engine_->current_step();
    if (hp_.phase == Phase::Settle) {
      hp_.settle_steps = step;
      if (step % h.settle_check_every == 0 || step >= settle_cap_) settle_check(step);
    } else if (hp_.phase == Phase::Drain) {
      drain_step(step);
    }
    if (step % scene_.output.dump_every == 0) write_snapshot(step);  // dump_every > 0: the parser
  }

  void checkpoint() {
    hp_.dump_bytes = dump_ ? static_cast<std::int64_t>(std::ftell(dump_.get())) : 0;
    if (dump_) std::fflush(dump_.get());
    write_checkpoint(out_, scene_, *engine_, hp_, acc_, stress_acc_);
  }

  // The finished run's outputs (run.h5, summary.json; the checkpoint removed)
  // and its summary on stdout. `wall` is the seconds its engine has run.
  void finish(double wall) {
    const HopperConfig& h = *scene_.hopper;
    dump_.reset();
    if (h.settle_only) return finish_pile(wall);
    std::vector<std::vector<std::int64_t>> acc_host;
    for (const auto& v : acc_list(acc_, stress_acc_)) acc_host.push_back(to_host(v));
    const HopperResults results = hopper_results(scene_, *engine_, r_, hp_, probe_, stress_probe_, acc_host);
    write_run_h5(out_, scene_, info_, *engine_, r_, hp_, results, probe_, stress_probe_);
    write_hopper_summary(out_, scene_, est_, info_, *engine_, r_, hp_, results, wall, particle_steps_);
    fs::remove(out_ / "checkpoint.h5");
    print_summary(results, wall);
  }

  // The run's summary on stdout, as in summary.json.
  void print_summary(const HopperResults& headline, double wall) const {
    const HopperConfig& h = *scene_.hopper;
    const FlowFit& fit = headline.fit;
    const double phi = headline.phi_mean, phi_sd = headline.phi_std;
    std::printf("hopper a = %g, mu_W = %g, seed %llu (%s)\n", h.opening, h.mu_wall,
                static_cast<unsigned long long>(scene_.run.seed), scene_.source.c_str());
    std::printf("  spheres        %lld after overlap deletion of %lld inserted\n",
                static_cast<long long>(hp_.n0), static_cast<long long>(hp_.inserted));
    std::printf("  settle         %.4g tau, mean KE per sphere %.3g (%s)%s%s\n", hp_.settle_steps * dt_,
                hp_.settle_ke, hp_.settle_reason.c_str(), h.pile.empty() ? "" : ", from pile ",
                h.pile.c_str());
    // As summary.json: what could not be measured says so (null there), never 0.
    if (fit.points < 2)
      std::printf("  flow rate      none (fewer than 2 N(t) samples in the steady window)\n");
    else
      std::printf(
          "  flow rate      W = %.4g +- %s spheres/tau = %.4g g/s (fit over t = %.4g..%.4g, %d points; "
          "error by batch means)\n",
          fit.rate, std::isfinite(fit.rate_err) ? format_g(fit.rate_err, 2).c_str() : "n/a (< 4 batches)",
          rate_g_per_s(fit.rate, scene_.physical), fit.t_begin, fit.t_end, fit.points);
    if (hp_.pack_phi.empty())
      std::printf("  packing        none (no sample in the steady window)\n");
    else
      std::printf("  packing        %.4g +- %s at the opening (%zu samples)\n", phi,
                  hp_.pack_phi.size() > 1 ? format_g(phi_sd, 2).c_str() : "n/a", hp_.pack_phi.size());
    std::printf("  end            %s after %.4g tau of drain, %lld spheres left\n", hp_.end_reason.c_str(),
                hp_.t.empty() ? 0.0 : hp_.t.back(), static_cast<long long>(particles() - hp_.base_count));
    std::printf("  run            %.1f s, %.3g particle-steps/s, %d thread(s) %s\n", wall,
                wall > 0 ? particle_steps_ / wall : 0.0, info_.threads, info_.backend.c_str());
    std::printf("  outputs        %s/summary.json, %s/run.h5 (kdem plot %s)\n", out_.c_str(), out_.c_str(),
                out_.c_str());
  }

 private:
  Scene scene_;
  RuntimeInfo info_;
  fs::path out_;
  double g_ = 0, dt_ = 0;
  TimestepEstimate est_;
  HopperProgress hp_;
  kernels::HopperProbe probe_;
  Acc acc_;
  kernels::StressProbe stress_probe_;
  StressAcc stress_acc_;
  std::int64_t settle_cap_ = 0, fall_steps_ = 0, settle_window_steps_ = 0, clog_steps_ = 0, drain_cap_ = 0;
  bool resumed_ = false;
  Engine* engine_ = nullptr;
  int r_ = 0;
  Progress* progress_ = nullptr;
  std::unique_ptr<std::FILE, int (*)(std::FILE*)> dump_{nullptr, std::fclose};
  std::unique_ptr<SnapshotSeries> snapshots_;
  double particle_steps_ = 0;

  // A settle_only run's summary.json: the pile in OUT/settled.h5 and its cost.
  void finish_pile(double wall) {
    nlohmann::json j = summary_header(info_, scene_, "hopper_pile");
    j["steps"] = engine_->current_step();
    j["particles_inserted"] = hp_.inserted;
    j["particles"] = particles();
    j["settle_time"] = hp_.settle_steps * dt_;
    j["settle_reached"] = hp_.settle_reached;
    j["settle_reason"] = hp_.settle_reason;
    j["settle_ke_per_particle"] = hp_.settle_ke;
    j["pile"] = (out_ / "settled.h5").string();
    j["wall_seconds"] = wall;
    j["particle_steps"] = particle_steps_;
    j["particle_steps_per_second"] = wall > 0 ? particle_steps_ / wall : 0.0;
    write_file_atomic((out_ / "summary.json").string(), j.dump(2) + "\n");
    fs::remove(out_ / "checkpoint.h5");
    std::printf("hopper pile, seed %llu (%s): %d spheres settled (%s) after %.4g tau in %.1f s -> %s\n",
                static_cast<unsigned long long>(scene_.run.seed), scene_.source.c_str(), particles(),
                hp_.settle_reason.c_str(), hp_.settle_steps * dt_, wall, (out_ / "settled.h5").c_str());
  }

  void write_snapshot(std::int64_t step) {
    if (!dump_ && !scene_.output.snapshots_h5) return;
    const HostParticles s = replica_snapshot(*engine_, r_);
    if (dump_) append_dump_frame(dump_.get(), step, s);
    snapshots_->write(step, step * dt_, s);
  }

  // Settling ends at the first check past the free-fall floor with the mean KE
  // per sphere below settle_ke (threshold), or with no new minimum of it for
  // settle_window (plateau: the pile creeps at a level this contact law does
  // not leave), or at settle_max_time (time_cap).
  void settle_check(std::int64_t step) {
    const HopperConfig& h = *scene_.hopper;
    const std::int64_t mobile = particles() - hp_.base_count;
    hp_.settle_ke = mobile > 0 ? replica_kinetic_energy(*engine_, r_) / mobile : 0.0;
    hp_.settle_t.push_back(step * dt_);
    hp_.settle_ke_series.push_back(hp_.settle_ke);
    const bool past_floor = step >= fall_steps_;
    if (past_floor && (hp_.settle_min_step < 0 || hp_.settle_ke < hp_.settle_min_ke)) {
      hp_.settle_min_ke = hp_.settle_ke;
      hp_.settle_min_step = step;
    }
    if (past_floor && hp_.settle_ke < h.settle_ke)
      hp_.settle_reason = "threshold";
    else if (past_floor && settle_window_steps_ > 0 && step - hp_.settle_min_step >= settle_window_steps_)
      hp_.settle_reason = "plateau";
    else if (step >= settle_cap_)
      hp_.settle_reason = "time_cap";
    else
      return;
    hp_.settle_reached = hp_.settle_reason != "time_cap";
    if (h.settle_base)
      start_drain(step);
    else
      hp_.phase = Phase::Pile;
  }

  void open_outlet() {
    const HopperConfig& h = *scene_.hopper;
    if (engine_->replicas() == 1) {
      engine_->set_walls(hopper_walls(h, scene_.contact, false));
      engine_->set_outlet(true, -h.outlet_drop);
    } else {
      engine_->set_walls(r_, hopper_walls(h, scene_.contact, false));
      engine_->set_outlet(r_, true, -h.outlet_drop);
    }
  }

  void start_drain(std::int64_t step) {
    const HopperConfig& h = *scene_.hopper;
    hp_.phase = Phase::Drain;
    hp_.drain_start = step;
    open_outlet();
    if (h.settle_quench) engine_->quench(r_);
    hp_.n0 = particles() - hp_.base_count;
    hp_.last_count = hp_.n0;
    hp_.last_removal = step;
    hp_.t.push_back(0.0);
    hp_.n.push_back(static_cast<double>(hp_.n0));
    if (progress_) progress_->set_phase("drain");
    std::fprintf(stderr,
                 "%s[settle] %s: %s after %.4g tau%s: mean KE per sphere %.3g (threshold %.3g)%s; draining "
                 "%lld spheres\n",
                 progress_ && isatty(fileno(stderr)) ? "\n" : "", out_.c_str(),
                 hp_.settle_reached ? "settled" : "NOT settled (time cap reached)", hp_.settle_steps * dt_,
                 hp_.settle_reason == "plateau" ? " (plateau: no new KE minimum for settle_window)" : "",
                 hp_.settle_ke, h.settle_ke, h.settle_quench ? ", quenched" : "",
                 static_cast<long long>(hp_.n0));
  }

  // The flow rate over the steady window so far has a batch-means relative error
  // below flow_rate_rel_err, and the window has lasted flow_rate_min_time.
  bool flow_rate_known() const {
    const HopperConfig& h = *scene_.hopper;
    const FlowFit fit = fit_flow_rate(hp_.t, hp_.n, static_cast<double>(hp_.n0), h.steady_from, h.steady_to,
                                      static_cast<int>(h.flow_rate_batches), h.steady_after);
    return fit.batches > 0 && fit.rate > 0 && fit.t_end - fit.t_begin >= h.flow_rate_min_time &&
           fit.rate_err < h.flow_rate_rel_err * fit.rate;
  }

  void drain_step(std::int64_t step) {
    const HopperConfig& h = *scene_.hopper;
    const std::int64_t mobile = particles() - hp_.base_count;
    const std::int64_t ds = step - hp_.drain_start;
    if (mobile < hp_.last_count) {
      hp_.last_count = mobile;
      hp_.last_removal = step;
    }
    if (ds % h.sample_every == 0) {
      hp_.t.push_back(ds * dt_);
      hp_.n.push_back(static_cast<double>(mobile));
    }
    const double frac = hp_.n0 > 0 ? static_cast<double>(mobile) / hp_.n0 : 0.0;
    if (in_steady_window(frac, ds * dt_, h.steady_from, h.steady_to, h.steady_after)) {
      const auto [begin, end] = engine_->replica_range(r_);
      if (h.field_every > 0 && ds % h.field_every == 0) {
        kernels::accumulate_flow<ExecSpace>(engine_->device_particles(), begin, end, probe_, acc_);
        hp_.flow_samples += 1;
      }
      if (h.packing_every > 0 && ds % h.packing_every == 0) {
        const long long vol =
            kernels::opening_volume_fixed<ExecSpace>(engine_->device_particles(), begin, end, probe_);
        hp_.pack_t.push_back(ds * dt_);
        hp_.pack_phi.push_back(static_cast<double>(vol) / kernels::kFixedScale /
                               (h.opening * h.diameter * h.depth));
      }
      if (h.stress_every > 0 && ds % h.stress_every == 0) {
        kernels::accumulate_stress<ExecSpace>(engine_->device_particles(), begin, end,
                                              engine_->device_pairs(), stress_probe_, stress_acc_);
        hp_.stress_surface.push_back(sample_surface(stress_probe_, stress_acc_));
        hp_.stress_samples += 1;
      }
    }
    std::string reason;
    if (mobile == 0)
      reason = "empty";
    else if (frac < h.drain_stop_fraction)
      reason = "stop_fraction";
    else if (step - hp_.last_removal >= clog_steps_)
      reason = spheres_over_opening(replica_snapshot(*engine_, r_), h, g_) > 0 ? "clogged" : "stalled";
    else if (ds >= drain_cap_)
      reason = "drain_max_time";
    else if (h.flow_rate_rel_err > 0 && ds % h.sample_every == 0 && flow_rate_known())
      reason = "flow_rate_known";
    if (!reason.empty()) {
      if (ds % h.sample_every != 0) {  // close the series at the end
        hp_.t.push_back(ds * dt_);
        hp_.n.push_back(static_cast<double>(mobile));
      }
      hp_.end_reason = reason;
      hp_.phase = Phase::Done;
    }
  }
};

}  // namespace

std::string pile_mismatch(const Scene& scene, const std::string& path) {
  try {
    h5::File f(path, h5::File::Mode::Read);
    if (f.attr_string("/", "kind") != "kdem hopper pile") return "it is not a kdem settled pile";
    const std::string mismatch = pile_key_mismatch(f, scene);
    return mismatch.empty() ? std::string() : "it was settled with " + mismatch;
  } catch (const std::runtime_error& e) {
    return std::string("it is not a readable kdem pile (") + e.what() + ")";
  }
}

Scene scene_from_checkpoint(const std::string& out_dir) {
  const fs::path file = fs::path(out_dir) / "checkpoint.h5";
  if (!fs::exists(file))
    throw InputError("--resume " + out_dir +
                     ": no checkpoint.h5 there (a finished run removes it; a run killed "
                     "before its first checkpoint left none: start it again)");
  std::unique_ptr<h5::File> fp;
  try {
    fp = std::make_unique<h5::File>(file.string(), h5::File::Mode::Read);
  } catch (const std::runtime_error& e) {
    throw InputError(file.string() + " is not a readable kdem checkpoint (" + e.what() +
                     "); start the run again without --resume");
  }
  h5::File& f = *fp;
  std::string kind;
  try {
    kind = f.attr_string("/", "kind");
  } catch (const std::runtime_error&) {
    kind = "(none)";
  }
  if (kind != kCheckpointKind)
    throw InputError(file.string() + " is not a kdem hopper checkpoint (its kind is '" + kind +
                     "', expected '" + kCheckpointKind + "'); start the run again without --resume");
  std::vector<std::string> overrides;
  std::stringstream ss(f.attr_string("/", "overrides"));
  for (std::string line; std::getline(ss, line);)
    if (!line.empty()) overrides.push_back(line);
  overrides.push_back("output.dir=" + toml_string(out_dir));
  return load_scene_text(f.attr_string("/", "scene_text"), f.attr_string("/", "scene"), overrides);
}

int run_hopper(const Scene& scene_in, bool resume) {
  const RuntimeInfo info = runtime_info();
  HopperReplica rep(scene_in, info);
  const Scene& scene = rep.scene();
  const double dt = rep.dt();
  const fs::path out = scene.output.dir;
  std::unique_ptr<Engine> engine;
  if (resume) {
    const EngineState st = rep.read_resume();
    engine = std::make_unique<Engine>(rep.settle_options(), st.particles, std::vector<int>{kBaseType});
    engine->restore_state(st);
    std::fprintf(stderr, "kdem: resuming at step %lld (%s)\n", static_cast<long long>(st.step),
                 rep.progress().phase == Phase::Settle ? "settle" : "drain");
  } else if (!scene.hopper->pile.empty()) {
    const EngineState st = rep.pile_start();
    engine = std::make_unique<Engine>(rep.settle_options(), st.particles, std::vector<int>{kBaseType});
    engine->restore_state(st);
  } else {
    const ReplicaSpec spec = rep.fill();
    engine = std::make_unique<Engine>(spec.options, spec.particles, spec.frozen_types);
    engine->setup();
  }
  const HopperProgress& hp = rep.progress();
  Progress progress("settle", 0, scene.run.thermo_every);
  if (hp.phase == Phase::Drain) progress.set_phase("drain");
  rep.attach(*engine, 0, &progress);
  if (!resume && !scene.hopper->pile.empty()) rep.start_pile_drain();
  const StopSignals signals;
  const std::int64_t checkpoint_every = scene.output.checkpoint_every;
  const auto start = std::chrono::steady_clock::now();
  while (!rep.done()) {
    rep.before_step();
    engine->step();
    rep.after_step();
    if (rep.pile_ready()) {  // settled without the base: write the pile, put the base in
      const EngineState st = rep.settled(engine->save_state());
      if (!rep.done()) {
        engine = std::make_unique<Engine>(rep.settle_options(), st.particles, std::vector<int>{kBaseType});
        engine->restore_state(st);
        rep.attach(*engine, 0, &progress);
        rep.start_pile_drain();
      }
    }
    const std::int64_t step = engine->current_step();
    if (progress.wants_update(step)) {
      double eta = -1;
      if (hp.phase == Phase::Settle) {  // an upper bound: the time to the settling cap
        const double elapsed =
            std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
        eta = elapsed / static_cast<double>(std::max<std::int64_t>(1, step)) *
              static_cast<double>(rep.settle_cap() - step);
      }
      if (hp.phase == Phase::Drain && hp.t.size() > 2) {
        const double rate = (hp.n.front() - hp.n.back()) / std::max(hp.t.back(), dt);
        const double elapsed =
            std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
        const double sim_left = rate > 0 ? hp.n.back() / rate : -1;
        if (sim_left >= 0) eta = elapsed / static_cast<double>(step) * (sim_left / dt);
      }
      progress.update(step, step * dt, engine->particle_count() - static_cast<int>(hp.base_count),
                      step % scene.run.thermo_every == 0 ? engine->kinetic_energy() : 0.0, eta);
    }
    if (g_stop_signal != 0) {
      progress.finish();
      rep.checkpoint();
      std::fprintf(stderr,
                   "kdem: stopped by signal %d at step %lld; checkpoint written. Continue with: kdem run "
                   "--resume %s\n",
                   static_cast<int>(g_stop_signal), static_cast<long long>(step), out.c_str());
      return 130;
    }
    if (checkpoint_every > 0 && step % checkpoint_every == 0 && !rep.done()) rep.checkpoint();
  }
  progress.finish();
  engine->check();
  rep.finish(std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
  return 0;
}

HopperCalibration calibrate_hopper(const Scene& scene_in, int mobile, int steps) {
  Scene scene = scene_in;
  double g = 0;
  apply_timestep_policy(scene, HopperReplica::hopper_timestep_estimate(scene, g));
  const HopperConfig& h = *scene.hopper;
  HostParticles p;
  set_hopper_box(p, h);
  const int base = add_base(p, h, 1);
  const double d = h.diameter, s = 0.9995 * d;
  const int per_row = std::max(1, static_cast<int>((h.width - d) / s));
  for (int k = 0; k < mobile; ++k) {
    const int row = k / per_row, col = k % per_row;
    const double x = 0.5 * d + col * s + (row % 2 ? 0.5 * s : 0.0);
    const double y = d + row * s * std::sqrt(0.75);
    p.push(base + 1 + k, kMobileType, d, h.density, {std::min(x, h.width - 0.5 * d), y, 0.5 * h.depth});
  }
  EngineOptions opt = engine_options(scene);
  opt.walls = hopper_walls(h, scene.contact, /*with_floor=*/true);
  Engine engine(opt, p, std::vector<int>{kBaseType});
  engine.setup();
  for (int k = 0; k < 20; ++k) engine.step();
  HopperCalibration c;
  c.particles = engine.particle_count();
  c.steps = steps;
  const auto start = std::chrono::steady_clock::now();
  for (int k = 0; k < steps; ++k) engine.step();
  engine.check();
  c.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  c.particle_steps_per_second = c.seconds > 0 ? static_cast<double>(c.particles) * steps / c.seconds : 0.0;
  return c;
}

double hopper_timestep(const Scene& scene_in) {
  Scene scene = scene_in;
  double g = 0;
  apply_timestep_policy(scene, HopperReplica::hopper_timestep_estimate(scene, g));
  return scene.run.dt;
}

int run_hopper_batch(const std::vector<Scene>& scenes, BatchStats* stats,
                     const std::function<void(std::size_t)>& finished) {
  if (scenes.empty()) return 0;
  const RuntimeInfo info = runtime_info();
  std::vector<std::unique_ptr<HopperReplica>> reps;
  std::vector<ReplicaSpec> specs;
  for (const Scene& s : scenes) {
    reps.push_back(std::make_unique<HopperReplica>(s, info));
    const HopperReplica& first = *reps.front();
    // One timestep and one neighbour list for the batch (docs/ensembles.md).
    if (reps.back()->dt() != first.dt() || s.neighbor.skin != first.scene().neighbor.skin)
      throw InputError("run_hopper_batch: " + s.output.dir + " has dt " + std::to_string(reps.back()->dt()) +
                       " and skin " + std::to_string(s.neighbor.skin) + ", the batch's first replica dt " +
                       std::to_string(first.dt()) + " and skin " +
                       std::to_string(first.scene().neighbor.skin) +
                       ": a batch shares both (group the scenes by them)");
    if (!s.hopper->settle_base || !s.hopper->pile.empty())
      throw InputError("run_hopper_batch: " + s.output.dir +
                       " settles without its base or drains a pile: such "
                       "runs change engines between phases and run alone (run_hopper)");
    specs.push_back(reps.back()->fill());
  }
  Engine engine(specs);
  specs.clear();  // the engine holds its own copy
  engine.setup();
  for (std::size_t r = 0; r < reps.size(); ++r) reps[r]->attach(engine, static_cast<int>(r), nullptr);
  const StopSignals signals;
  const auto start = std::chrono::steady_clock::now();
  double particle_steps = 0;
  std::size_t left = reps.size();
  std::vector<char> running(reps.size(), 1);
  std::fprintf(stderr, "[batch] %zu replicas, %d particles in one engine\n", reps.size(),
               engine.particle_count());
  while (left > 0) {
    particle_steps += engine.particle_count();
    for (std::size_t r = 0; r < reps.size(); ++r)
      if (running[r]) reps[r]->before_step();
    engine.step();
    // Every replica measures this step before any leaves: retiring rebuilds the
    // list, whose force terms are then stale until the next step.
    bool any_done = false;
    for (std::size_t r = 0; r < reps.size(); ++r)
      if (running[r]) {
        reps[r]->after_step();
        any_done = any_done || reps[r]->done();
      }
    if (any_done) {
      engine.check();
      const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
      for (std::size_t r = 0; r < reps.size(); ++r)
        if (running[r] && reps[r]->done()) reps[r]->finish(wall);
      for (std::size_t r = 0; r < reps.size(); ++r) {
        if (!running[r] || !reps[r]->done()) continue;
        // Its particles leave the engine at once (a list build between steps
        // that no other replica's trajectory notices).
        engine.retire(static_cast<int>(r));
        running[r] = 0;
        --left;
        if (finished) finished(r);
      }
    }
    if (g_stop_signal != 0 && left > 0) {
      // No per-replica checkpoints in a batch: the unfinished replicas have
      // written nothing but initial.data and start again from scratch.
      std::fprintf(stderr, "kdem: batch stopped by signal %d at step %lld; %zu of %zu replicas finished\n",
                   static_cast<int>(g_stop_signal), static_cast<long long>(engine.current_step()),
                   reps.size() - left, reps.size());
      return 130;
    }
  }
  if (stats) {
    stats->replicas = static_cast<int>(reps.size());
    stats->steps = engine.current_step();
    stats->list_builds = engine.stats().list_builds;
    stats->particle_steps = particle_steps;
    stats->wall_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  }
  return 0;
}

}  // namespace kdem
