// The hopper module's internals shared by its files (fill.cpp, checkpoint.cpp,
// results.cpp, protocol.cpp): the run's progress record, the accumulators and
// the functions one file provides to another. Not a public header.
#pragma once

#include <cmath>
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "hopper/kernels.hpp"
#include "kdem/analysis.hpp"
#include "kdem/engine.hpp"
#include "kdem/hopper.hpp"
#include "kdem/run.hpp"
#include "kdem/snapshot.hpp"
#include "kdem/stability.hpp"
#include "kdem/stress.hpp"

namespace kdem {
namespace hopper_detail {

constexpr int kMobileType = 1;
constexpr int kBaseType = 2;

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
  std::vector<double> pack_t, pack_phi;            // packing fraction samples (the opening box)
  std::vector<double> pack_phi_above;              // ... of the box one diameter high above the base
  std::int64_t flow_samples = 0;                   // samples in the accumulators
  std::int64_t stress_samples = 0;                 // samples in the stress accumulators
  std::vector<double> stress_surface;              // free-surface height of each stress sample
  // Every sphere in the opening box at each flow sample (hopper.exit_samples at
  // most; a sample that would pass that is dropped whole): x from the opening's
  // centre and h = v^2 / 2g, each sample's spheres sorted by (x, h).
  std::vector<double> exit_sample_x, exit_sample_h;
  std::int64_t exit_samples_dropped = 0;  // spheres of the samples dropped
  // The Lagrangian centre line (kernels::track_centre_line): samples taken, and
  // the host copy of the device ring (x, y, stamp per id, 3 columns) that a
  // checkpoint carries; empty when the run has not tracked.
  std::int64_t track_samples = 0;
  std::vector<double> track_x, track_y, track_z;  // track_z: the orifice only
  std::vector<std::int64_t> track_stamp;
  double bulk_packing = NAN;  // the pile's body when the drain starts (bulk_packing())
};

using Acc = kernels::FlowAccumulators<MemSpace>;
using StressAcc = kernels::StressAccumulators<MemSpace>;

inline std::vector<std::int64_t> to_host(const Acc::acc_view& v) {
  auto h = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), v);
  std::vector<std::int64_t> out(v.extent(0));
  for (std::size_t i = 0; i < out.size(); ++i) out[i] = h(i);
  return out;
}

inline void from_host(const Acc::acc_view& v, const std::vector<std::int64_t>& data) {
  if (data.size() != v.extent(0)) throw InputError("checkpoint accumulator size does not match the scene");
  auto h = Kokkos::create_mirror_view(v);
  for (std::size_t i = 0; i < data.size(); ++i) h(i) = data[i];
  Kokkos::deep_copy(v, h);
}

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
  kAccStressMass,
  kAccExitSpeed,
  kAccCentreLagCount,
  kAccCentreLagAy
};

inline std::vector<Acc::acc_view> acc_list(const Acc& a, const StressAcc& s) {
  return {a.exit_count,   a.exit_h,           a.field_count,  a.field_vx, a.field_vy,
          a.centre_count, a.centre_vy,        s.contact,      s.kinetic,  s.mass,
          a.exit_speed,   a.centre_lag_count, a.centre_lag_ay};
}

// --- fill.cpp -----------------------------------------------------------------

// The packing box's volume: one diameter high over the outlet (a x d x depth,
// or a disc pi D^2 / 4 x d).
inline double outlet_box_volume(const HopperConfig& h) {
  if (h.orifice == Orifice::Circle) return 0.25 * kPi * h.opening * h.opening * h.diameter;
  return h.opening * h.diameter * h.depth;
}

// Appends the frozen base (type 2, ids from next_id) with its centred opening;
// returns how many spheres it has.
int add_base(HostParticles& p, const HopperConfig& h, std::int64_t next_id);
// The box (for dumps and LAMMPS data files) around every sphere, with a margin.
void set_hopper_box(HostParticles& p, const HopperConfig& h);

// --- checkpoint.cpp: checkpoints and piles ---------------------------------------

// OUT/checkpoint.h5: the scene, the engine state, the progress, the
// accumulators and what the particle series hold; a sealed file, written as
// OUT/checkpoint.new.h5 and then made the last generation (the one before it
// kept as OUT/checkpoint.prev.h5).
void write_checkpoint(const std::filesystem::path& out, const Scene& scene, const Engine& engine,
                      const HopperProgress& hp, const Acc& acc, const StressAcc& stress,
                      const SeriesRecord& series);
// The generation a resumed run of OUT continues from: the sound one with the
// latest step. `damaged` lists the others that exist, each with why (a line
// each). Throws InputError when none is sound.
std::filesystem::path choose_checkpoint(const std::filesystem::path& out, std::string* damaged = nullptr);
// Renames the damaged generations of OUT to <name>.damaged, so that the next
// checkpoint does not push the sound one out.
void set_damaged_checkpoints_aside(const std::filesystem::path& out);
// The state of a checkpoint, with its progress, accumulators and series record.
EngineState read_checkpoint(const std::filesystem::path& file, HopperProgress& hp,
                            std::vector<std::vector<std::int64_t>>& acc, SeriesRecord& series);
// OUT/settled.h5 of a settle_only run.
void write_pile(const std::filesystem::path& out, const Scene& scene, const HopperProgress& hp,
                const EngineState& st);
// The pile of scene.hopper->pile, checked against the scene (InputError naming
// the first key that differs).
EngineState read_pile(const Scene& scene, HopperProgress& hp);
// The drain's starting state: the pile with this scene's base put in below the
// floor (`base_count` gets the base's size).
EngineState pile_with_base(const HopperConfig& h, const EngineState& pile, int& base_count);

// --- results.cpp: the finished run's measurements and outputs ------------------

struct FieldResult {
  std::vector<double> vx, vy, speed, count;  // ny x nx, row-major
  std::vector<double> curve_x, curve10, curve50;
  double bulk_speed = 0;
  bool band_in_pile = false;
  double band_occupancy = 0;
};

struct StressProfile {
  std::vector<double> y, contact, kinetic, phi;  // contact, kinetic: slabs x 9, row-major
  std::vector<double> total_yy;
  double surface_mean = NAN, fit_y_min = 0;
  JanssenFit fit;
};

// A finished run's measurements, computed once for run.h5, summary.json and the
// printed summary: the flow-rate fit over the steady window, the packing
// fraction at the opening (NAN without samples; sd 0 with one), the exit
// profile, velocity field, centre line and stress from the accumulators.
struct HopperResults {
  FlowFit fit;
  double phi_mean = NAN, phi_std = NAN;
  double phi_above_mean = NAN, phi_above_std = NAN;  // the box r <= y < r + d
  double exit_speed = NAN, exit_speed_centre = NAN;  // mean |v| in the opening box: all, |x| < d/2
  std::vector<double> exit_v;                        // mean |v| per exit bin
  std::vector<double> dndt, fill_fraction;
  std::vector<double> exit_x, exit_h, exit_n;  // x from the opening centre, h = v^2 / 2g
  std::vector<double> exit_h_sd;               // standard deviation of h per bin, over the exit samples
  FieldResult field;
  std::vector<double> centre_y, centre_vy, centre_ay, centre_n;
  std::vector<double> centre_ay_lag, centre_n_lag;  // tracked spheres' finite differences (track_every)
  bool stress_on = false;
  StressProfile stress;
  int particles_now = 0;
  std::int64_t mobile_left = 0;
  double settle_time = 0;
};

// The packing fraction of a pile's body (Beverloo's rho_b = phi_b rho): the
// spheres' volume inside a box clear of the base, the walls and the free
// surface, at the start of the drain (the pile at rest). NAN where the pile is too
// shallow for such a box (docs/hopper.md, "Bulk packing").
double bulk_packing(const HostParticles& s, const HopperConfig& h);
// The free surface of the stress accumulators' mass profile (one sample).
double sample_surface(const kernels::StressProbe& pr, const StressAcc& a);
HopperResults hopper_results(const Scene& scene, const Engine& engine, int replica, const HopperProgress& hp,
                             const kernels::HopperProbe& pr, const kernels::StressProbe& spr,
                             const std::vector<std::vector<std::int64_t>>& acc);
// OUT/run.h5, written to a temporary name, then renamed.
void write_run_h5(const std::filesystem::path& out, const Scene& scene, const RuntimeInfo& info,
                  const Engine& engine, int replica, const HopperProgress& hp, const HopperResults& r,
                  const kernels::HopperProbe& pr, const kernels::StressProbe& spr);
// OUT/summary.json; what could not be measured is null, never 0.
void write_hopper_summary(const std::filesystem::path& out, const Scene& scene, const TimestepEstimate& est,
                          const RuntimeInfo& info, const Engine& engine, int replica, std::int64_t steps,
                          const HopperProgress& hp, const HopperResults& r, double wall_seconds,
                          double particle_steps);

}  // namespace hopper_detail
}  // namespace kdem
