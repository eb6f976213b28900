// The DEM engine: owns the device state and advances it step by step, in the order
// of LAMMPS' Verlet loop with fix nve/sphere.
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "kdem/errors.hpp"
#include "kdem/io.hpp"
#include "kdem/particles.hpp"
#include "kdem/scene.hpp"
#include "kdem/types.hpp"

namespace kdem {

namespace kernels {
template <class MemorySpace>
struct RebuildSet;
}  // namespace kernels

struct EngineOptions {
  double dt = 1e-4;
  double skin = 0.2;
  std::int64_t rebuild_every = 0;
  ContactParams contact;
  double gravity[3] = {0, 0, 0};
  WallSet walls;
  bool outlet = false;
  double outlet_below_y = 0.0;
  // Bit d: a particle outside [lost_lo[d], lost_hi[d]) is removed at the next list
  // build, as LAMMPS loses an atom through a fixed face ([outlet] lost).
  int lost_axes = 0;
  double lost_lo[3] = {0, 0, 0}, lost_hi[3] = {0, 0, 0};
  bool lost_box_of_particles = false;  // the box: the particles' own (the data file's), not lost_lo/hi
  double max_overlap_fraction = 0.5;
  // Run kernels specialised to the scene's features (false: the general kernels,
  // every feature on; the results are the same, only slower and larger).
  bool specialize_kernels = true;
  // Contact arithmetic (types.hpp); a batch's replicas share one.
  Precision precision = Precision::Double;
};

// What a run needs, derived from the scene at set-up; it selects the compile-time
// kernel variants and which state is stored at all.
struct EngineFeatures {
  bool specialized = true;
  Precision precision = Precision::Double;
  bool pair_friction = true;  // tangential pair forces and their shear history
  bool rotation = true;       // some torque can arise, so spins are integrated
  int walls = 0;
  int frictional_walls = 0;
  std::vector<bool> wall_friction;  // per wall: tangential force and history
  bool frozen = false;              // frozen particles present
  bool outlet = false;
};

struct EngineStats {
  std::int64_t list_builds = 0;
  std::int64_t particles_removed = 0;
  std::int64_t pairs = 0;  // pairs in the current list
};

EngineOptions engine_options(const Scene& scene);

// Everything needed to continue a run bit-identically: particle state in engine
// order (with forces, used by the next half kick), wall and pair shear history.
struct EngineState {
  std::int64_t step = 0;
  std::int64_t list_builds = 0;  // statistics, continued on restore
  std::int64_t particles_removed = 0;
  std::int64_t particles_lost = 0;
  HostParticles particles;
  std::vector<std::array<double, 3>> force, torque;
  std::vector<std::uint32_t> flags;
  int wall_columns = 0;
  std::vector<double> wall_shear;  // particle-major: [i * wall_columns + c]
  // Touching pairs: global ids (a < b) and shear oriented from a to b.
  std::vector<std::int64_t> pair_a, pair_b;
  std::vector<std::array<double, 3>> pair_shear;
};

// One member of a batch: a scene of its own, as a single Engine would take it.
struct ReplicaSpec {
  EngineOptions options;
  HostParticles particles;
  std::vector<int> frozen_types;
};

// A batch of independent replicas in one set of views (docs/ensembles.md); a
// single run is a batch of one. Each replica's trajectory is bit-identical to
// its run as a batch of one. Per-replica state and results are addressed by the
// replica index only; the calls without one are about the engine as a whole
// (step, save/restore, the union of features, the total particle count, memory).
class Engine {
 public:
  Engine(const EngineOptions& options, const HostParticles& particles, const std::vector<int>& frozen_types);
  // A batch: every replica must have the same dt and skin (a batch advances with
  // one timestep; each replica rebuilds its own list segment at its own
  // triggers, kernels/segments.hpp); everything else may differ.
  explicit Engine(const std::vector<ReplicaSpec>& replicas);
  ~Engine();
  Engine(const Engine&) = delete;
  Engine& operator=(const Engine&) = delete;

  // Builds the list and computes the initial forces (no history update), as
  // LAMMPS' run set-up does. Called once before the first step.
  void setup();
  // The set-up LAMMPS gives every later `run` of a script: the list rebuilt and the
  // forces evaluated again at the current positions and full-step velocities (a
  // step's own were at the half step), with no history increment but the Coulomb
  // rescale kept. It changes the trajectory (damping and friction see the other
  // velocity), so a script's runs match LAMMPS' only with it (lammps_run).
  void setup_next_run();
  // Advances one timestep. Throws SimulationError on a NaN/Inf or excess overlap.
  void step();
  // Checks the state left by the last force evaluation (overlap, non-finite).
  void check();
  // Snapshot of the whole state / continue from one (instead of setup()).
  // Single runs only (a batch throws std::logic_error).
  EngineState save_state() const;
  void restore_state(const EngineState& state);
  // A batch's start from one single-run state per replica (instead of setup()),
  // each replica then continuing as its single run from restore_state(states[r])
  // would, bit for bit. The states' particles must be the ones the replicas were
  // made with, in the same order. The engine's step starts at 0: each replica's
  // own step is its state's step plus current_step().
  void restore_replicas(const std::vector<EngineState>& states);
  // The execution-space instance every kernel of this engine runs on; callers
  // that launch kernels on the engine's views (the hopper's measurements) use it
  // too, so their work is ordered after the step's without a fence.
  const ExecSpace& execution_space() const;
  const ParticleViews<MemSpace>& device_particles() const;
  // The neighbour list; after step() its force terms are those of the current
  // positions (valid where touch is 1), for measurements such as the stress.
  const PairList<MemSpace>& device_pairs() const;

  // --- Batches: replica r's own scene and results ---------------------------
  int replicas() const { return static_cast<int>(reps_.size()); }
  // Scene changes between phases (e.g. removing a temporary floor). The wall
  // count may shrink, never grow; a wall keeps its history column.
  void set_walls(int replica, const WallSet& walls);
  void set_outlet(int replica, bool enabled, double below_y);
  void set_gravity(int replica, const std::array<double, 3>& g);
  // Particles outside [lo[d], hi[d]) along each axis d of the bit mask `axes` leave
  // at the replica's next list build (0: none do).
  void set_lost_box(int replica, int axes, const std::array<double, 3>& lo, const std::array<double, 3>& hi);
  // Removes the replica's particles now (the others continue unaffected); its
  // results then read as empty. Irreversible.
  void retire(int replica);
  bool retired(int replica) const;
  int particle_count(int replica) const;
  // The replica's own list builds (each replica rebuilds alone; a single run's
  // are the engine's).
  std::int64_t list_builds(int replica) const;
  // Mobile particles removed through the replica's outlet.
  std::int64_t particles_removed(int replica) const;
  // Particles removed because they left the lost box (set_lost_box).
  std::int64_t particles_lost(int replica) const;
  // With the replica's own ids and box; bit-identical to a single run's values.
  HostParticles snapshot(int replica) const;
  // The forces and torques of the step just taken, row for row as snapshot(r):
  // pairs, walls and gravity summed, zero on a frozen particle.
  HostForces forces(int replica) const;
  double kinetic_energy(int replica) const;
  // LAMMPS' energy computes: the translational and/or rotational energy of the
  // replica's particles whose type is in `types` (empty: every type), frozen ones
  // included; summed in id order, so independent of the thread count.
  double energy(int replica, bool translational, bool rotational, const std::vector<int>& types) const;
  EngineFeatures features(int replica) const;
  const EngineOptions& options(int replica) const;
  // Device id = file id + id_offset(replica) (ids are unique across the batch).
  std::int64_t id_offset(int replica) const;
  // One more than the largest file id of the replica's particles.
  int id_slots(int replica) const;
  // Replica r's particles are device_particles() rows [first, second): valid
  // after every step (the ranges change only at list builds). A single run's
  // range is all particles. Measurement kernels take it to see one replica only.
  std::pair<int, int> replica_range(int replica) const;
  // Sets the replica's mobile velocities and spins to zero (between steps).
  void quench(int replica);

  std::int64_t current_step() const { return step_; }
  // Particles in the engine, over every replica (a single run: its particles).
  int total_particles() const;
  const EngineStats& stats() const { return stats_; }
  // The bounding box of the particles' centres at the last list build, over
  // every replica: {lo x, lo y, lo z, hi x, hi y, hi z} (read by the build's
  // binning anyway, so free to ask).
  const std::array<double, 6>& bounds_at_build() const { return bounds_at_build_; }
  // The feature set now: the variants chosen at set-up, with the current walls and
  // outlet (a hopper removes its floor and opens its outlet between phases). For a
  // batch, the union over its replicas (what chose the kernels); features(r) is
  // one replica's own.
  EngineFeatures features() const;
  // Bytes held by the engine's device views (particles, scratch, lists, bins,
  // history map), at their current capacities.
  std::size_t memory_bytes() const;

 private:
  // Host-side bookkeeping of one replica (a single run has one).
  struct Replica {
    EngineOptions options;    // walls with their history columns
    int wall_columns = 0;     // the wall-history columns its frictional walls use
    EngineFeatures features;  // its own, as its single run derives them
    std::array<double, 3> box_lo{0, 0, 0}, box_hi{0, 0, 0};
    std::int64_t id_offset = 0;
    int id_slots = 0;       // max file id + 1
    int initial_count = 0;  // particles at set-up
    // Bounds for the resolution guard (see resolution()): Hertz laws' (scaling with
    // the overlap) and Hooke laws' (linear: constant).
    double stiffness = 0.0, damping = 0.0, linear_stiffness = 0.0, linear_damping = 0.0;
    // Its rows: [begin, end) its particles, then dead rows up to its block's end,
    // initial_count + 1 rows after begin (kernels/segments.hpp).
    int begin = 0, end = 0;
    int pairs = 0;  // pairs in its list segment
    std::int64_t list_builds = 0;
    std::array<double, 6> box_at_build{0, 0, 0, 0, 0, 0};
    std::int64_t removed = 0;
    std::int64_t lost = 0;
    bool retired = false;
  };
  struct Impl;
  std::unique_ptr<Impl> impl_;
  std::vector<Replica> reps_;
  EngineStats stats_;
  std::array<double, 6> bounds_at_build_{};
  EngineFeatures features_;  // the union over replicas: picks the kernel variant
  std::int64_t step_ = 0;
  bool setup_done_ = false;

  struct SceneRef {
    const EngineOptions* options;
    const HostParticles* particles;
    const std::vector<int>* frozen_types;
  };
  void init(const std::vector<SceneRef>& scenes);
  static Replica make_replica(const SceneRef& spec, std::int64_t& next_offset, double& rmax);
  // InputError when the spheres spread so far that a neighbour cell would hold
  // thousands of them (engine_checks.cpp).
  static void check_initial_spread(const std::vector<SceneRef>& specs, double cell_width);
  void upload_particles(const std::vector<SceneRef>& specs);
  bool batch() const { return reps_.size() > 1; }
  void upload_params();
  // The list build of the replicas with kRebuild in `plan` (bits per replica:
  // kernels/segments.hpp); whole_plan() is every replica.
  void rebuild(const std::vector<int>& plan, bool history_in_map = false);
  std::vector<int> setup_plan() const;
  std::vector<int> whole_plan() const;
  void allocate_segments(int rows);
  void sort_members(const std::vector<int>& members, int lo, int hi);
  void build_member_lists(const std::vector<int>& members, int lo, int hi);
  bool segments_need_resizing(const std::vector<int>& members) const;
  void resize_segments();
  std::array<double, 6> union_of_build_boxes() const;
  void compute_forces(bool update_history, bool integrate);
  void update_wall_reach(const kernels::RebuildSet<MemSpace>& set);
  void load_history_map(const EngineState& state);
  // Overlap and resolution guards: `batch_max` is the largest overlap over the
  // batch; each replica is checked against its own limits.
  void check_overlap(double batch_max, bool positions_advanced);
  HostParticles snapshot_range(int begin, int end, std::int64_t id_offset, const Replica& box) const;
  double kinetic_energy_range(int begin, int end, std::int64_t id_offset, int slots, int capacity) const;
  [[noreturn]] void fail_non_finite(std::int64_t step) const;
  // `resolution` > 1: the contact's stiffness at this overlap breaks the explicit
  // stability limit (see resolution()); the message then says so.
  [[noreturn]] void fail_overlap(int replica, std::int64_t step, double ratio, bool positions_advanced,
                                 double resolution = 0.0) const;
  // The same found in the state as given, before any step: an InputError.
  [[noreturn]] void fail_initial_overlap(int replica, double ratio, const std::string& culprit,
                                         double resolution) const;
  // dt / (explicit-integration limit) for the stiffest contact that an overlap of
  // `ratio` of the smaller radius can be in replica r (an upper bound; > 1 is unstable).
  double resolution(int replica, double ratio) const;
};

}  // namespace kdem
