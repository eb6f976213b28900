#include "kdem/engine.hpp"

#include <algorithm>
#include <climits>
#include <cmath>
#include <sstream>
#include <type_traits>

#include "core/engine_impl.hpp"
#include "core/kernels/compact.hpp"
#include "core/kernels/forces.hpp"
#include "core/kernels/history.hpp"
#include "core/kernels/integrate.hpp"
#include "core/kernels/neighbors.hpp"
#include "core/kernels/replicas.hpp"
#include "core/kernels/sums.hpp"
#include "core/kernels/wall_reach.hpp"
#include "kdem/compat.hpp"
#include "kdem/memory.hpp"

namespace kdem {

namespace {

// Scene -> kernel variants. Without specialisation every feature is on (the
// general kernels), which must give the same results: tests compare the two.
EngineFeatures derive_features(const EngineOptions& o, bool any_frozen) {
  EngineFeatures f;
  f.specialized = o.specialize_kernels;
  f.precision = o.precision;
  f.pair_friction = !f.specialized || o.contact.mu > 0.0;
  f.walls = o.walls.count;
  for (int w = 0; w < o.walls.count; ++w) {
    const bool frictional = !f.specialized || wall_is_frictional(o.walls.wall[w]);
    f.wall_friction.push_back(frictional);
    f.frictional_walls += frictional ? 1 : 0;
  }
  f.rotation = f.pair_friction || f.frictional_walls > 0;
  f.frozen = any_frozen;
  f.outlet = o.outlet;
  return f;
}

}  // namespace

EngineOptions engine_options(const Scene& scene) {
  EngineOptions o;
  o.dt = scene.run.dt;
  o.skin = scene.neighbor.skin;
  o.rebuild_every = scene.neighbor.rebuild_every;
  o.contact = scene.contact;
  for (int d = 0; d < 3; ++d) o.gravity[d] = scene.gravity[d];
  o.walls.count = static_cast<int>(scene.walls.size());
  for (std::size_t w = 0; w < scene.walls.size(); ++w) o.walls.wall[w] = scene.walls[w];
  o.outlet = scene.outlet.enabled;
  o.outlet_below_y = scene.outlet.below_y;
  o.max_overlap_fraction = scene.safety.max_overlap_fraction;
  o.specialize_kernels = scene.run.specialize_kernels;
  o.precision = scene.run.precision;
  return o;
}

// Both constructors read their scenes in place (a single run's particles are not
// copied into a ReplicaSpec first).
Engine::Engine(const EngineOptions& options, const HostParticles& hp, const std::vector<int>& frozen_types)
    : impl_(new Impl) {
  init({SceneRef{&options, &hp, &frozen_types}});
}

Engine::Engine(const std::vector<ReplicaSpec>& replicas) : impl_(new Impl) {
  std::vector<SceneRef> refs;
  for (const ReplicaSpec& spec : replicas)
    refs.push_back({&spec.options, &spec.particles, &spec.frozen_types});
  init(refs);
}

namespace {
bool is_frozen_type(const std::vector<int>& frozen_types, int type) {
  return std::find(frozen_types.begin(), frozen_types.end(), type) != frozen_types.end();
}
}  // namespace

// One replica's bookkeeping from its scene: options with the walls' history
// columns, its own features, the resolution-guard bounds, and its id offset
// (`next_offset` advances past its ids; `rmax` grows to its largest radius).
Engine::Replica Engine::make_replica(const SceneRef& spec, std::int64_t& next_offset, double& rmax) {
  const HostParticles& hp = *spec.particles;
  Replica rep;
  rep.options = *spec.options;
  rep.box_lo = hp.box_lo;
  rep.box_hi = hp.box_hi;
  rep.initial_count = static_cast<int>(hp.size());
  bool any_frozen = false;
  for (std::size_t i = 0; i < hp.size(); ++i)
    any_frozen = any_frozen || is_frozen_type(*spec.frozen_types, hp.type[i]);
  rep.features = derive_features(rep.options, any_frozen);
  // Each frictional wall's shear history (a 3-vector) gets its own columns;
  // the batch's column count and the saved state take it from here.
  rep.wall_columns = 0;
  for (int w = 0; w < rep.options.walls.count; ++w) {
    rep.options.walls.wall[w].history_column = rep.features.wall_friction[w] ? rep.wall_columns : -1;
    rep.wall_columns += rep.features.wall_friction[w] ? kWallShearColumns : 0;
  }
  // A contact at overlap delta = q Rs (Rs the smaller radius; the wall: R) has
  // omega^2 = 1.5 kn sqrt(R* delta) / meff and damping rate gamma_n sqrt(R* delta),
  // with R* <= Rs, 1/meff = 1/mi + 1/mj over its mobile spheres, and Rs no larger
  // than a mobile sphere's radius: omega^2 <= 3 kn sqrt(q) max(R/m) and rate <=
  // gamma_n sqrt(q) max(R), maxima over mobile spheres, kn and gamma_n over the laws.
  double r_over_m = 0.0, rmax_mobile = 0.0;
  std::int64_t max_id = 0;
  for (std::size_t i = 0; i < hp.size(); ++i) {
    rmax = std::max(rmax, hp.radius[i]);
    max_id = std::max(max_id, hp.id[i]);
    if (hp.id[i] < 0) throw std::invalid_argument("Engine: particle ids must not be negative");
    if (!is_frozen_type(*spec.frozen_types, hp.type[i])) {
      r_over_m = std::max(r_over_m, hp.radius[i] / hp.mass[i]);
      rmax_mobile = std::max(rmax_mobile, hp.radius[i]);
    }
  }
  double kn = rep.options.contact.kn, gamma_n = rep.options.contact.gamma_n;
  for (int k = 0; k < rep.options.walls.count; ++k) {
    kn = std::max(kn, rep.options.walls.wall[k].contact.kn);
    gamma_n = std::max(gamma_n, rep.options.walls.wall[k].contact.gamma_n);
  }
  rep.stiffness = 3.0 * kn * r_over_m;
  rep.damping = gamma_n * rmax_mobile;
  // Ids offset per replica, increasing with r: partners share a replica, so a
  // particle sums its contacts in the same order as in its single run, and the
  // history keys stay unique. Device ids are int (pair keys and the gather sort
  // hold two of them in 64 bits).
  rep.id_offset = next_offset;
  rep.id_slots = static_cast<int>(std::min<std::int64_t>(max_id + 1, INT32_MAX));
  next_offset += max_id + 1;
  if (next_offset > INT32_MAX)
    throw std::invalid_argument("Engine: the batch's particle ids (file id + replica offset) exceed 2^31");
  return rep;
}

namespace {
// Before anything is allocated: the engine's estimated memory against the free
// memory of the GPU it runs on, or of the host for a host backend.
void check_engine_memory(int particles) {
  const bool on_gpu = !std::is_same<MemSpace, Kokkos::HostSpace>::value;
  const std::uint64_t gpu_free = on_gpu ? compat::device_free_bytes() : 0;
  if (on_gpu && gpu_free > 0)
    check_memory_for(particles, gpu_free, "the engine", "free memory on the GPU");
  else if (!on_gpu)
    check_memory_for(particles, host_available_bytes(), "the engine", "this machine's free memory");
}
}  // namespace

void Engine::init(const std::vector<SceneRef>& specs) {
  if (specs.empty()) throw std::invalid_argument("Engine: a batch needs at least one replica");
  const int nrep = static_cast<int>(specs.size());
  const EngineOptions& first = *specs[0].options;
  int n = 0, wall_columns = 0;
  double rmax = 0.0;
  std::int64_t next_offset = 0;
  reps_.resize(nrep);
  features_ = EngineFeatures{};
  features_.pair_friction = features_.rotation = false;
  for (int r = 0; r < nrep; ++r) {
    // One timestep and one neighbour list for the whole batch.
    if (specs[r].options->dt != first.dt || specs[r].options->skin != first.skin)
      throw std::invalid_argument("Engine: replica " + std::to_string(r) +
                                  " has another dt or skin than replica 0; a batch shares both");
    if (specs[r].options->precision != first.precision)
      throw std::invalid_argument("Engine: replica " + std::to_string(r) +
                                  " has another run.precision than replica 0; a batch shares one");
    Replica& rep = reps_[r] = make_replica(specs[r], next_offset, rmax);
    // Replicas reuse the same columns: a particle only meets its own walls.
    wall_columns = std::max(wall_columns, rep.wall_columns);
    features_.pair_friction = features_.pair_friction || rep.features.pair_friction;
    features_.rotation = features_.rotation || rep.features.rotation;
    features_.frozen = features_.frozen || rep.features.frozen;
    features_.outlet = features_.outlet || rep.features.outlet;
    features_.specialized = features_.specialized && rep.features.specialized;
    features_.precision = rep.features.precision;  // the same in every replica (checked above)
    rep.begin = n;
    n += rep.initial_count;
    rep.end = n;
  }
  if (nrep == 1) features_ = reps_[0].features;
  check_engine_memory(n);
  auto& p = impl_->p;
  p.allocate(n, wall_columns, features_.rotation, "kdem::particles::", batch());
  impl_->scratch.allocate(n, wall_columns, features_.rotation, "kdem::particles_scratch::", batch());
  impl_->wall_reach = Kokkos::View<std::uint8_t*, MemSpace>(
      Kokkos::view_alloc(Kokkos::WithoutInitializing, "kdem::wall_reach"), n);
  p.count = n;
  upload_particles(specs);
  impl_->cell_width = 2.0 * rmax + first.skin;
  check_initial_spread(specs, impl_->cell_width);
  impl_->id_slots = static_cast<int>(next_offset);
  if (features_.pair_friction)
    impl_->history = kernels::HistoryMap<ExecSpace, MemSpace>(static_cast<std::uint32_t>(4 * n + 1024));
  Kokkos::deep_copy(impl_->pair_overlap, 0.0);
  Kokkos::deep_copy(impl_->wall_overlap, 0.0);
  if (batch()) {
    impl_->params = Kokkos::View<kernels::ReplicaParams*, MemSpace>(
        Kokkos::view_alloc(Kokkos::WithoutInitializing, "kdem::replica_params"), nrep);
    impl_->params_host = Kokkos::create_mirror_view(impl_->params);
    impl_->replica_overlap = Kokkos::View<double*, MemSpace>("kdem::replica_overlap", nrep);
    impl_->replica_begin = Kokkos::View<int*, MemSpace>(
        Kokkos::view_alloc(Kokkos::WithoutInitializing, "kdem::replica_begin"), nrep + 1);
    upload_params();
  }
}

// The replicas' particles into the (allocated) device views, replica after
// replica, with device ids offset per replica; forces, torques and wall shear zero.
void Engine::upload_particles(const std::vector<SceneRef>& specs) {
  auto& p = impl_->p;
  auto x = Kokkos::create_mirror_view(p.x);
  auto v = Kokkos::create_mirror_view(p.v);
  auto w = Kokkos::create_mirror_view(p.omega);
  auto radius = Kokkos::create_mirror_view(p.radius);
  auto mass = Kokkos::create_mirror_view(p.mass);
  auto id = Kokkos::create_mirror_view(p.id);
  auto type = Kokkos::create_mirror_view(p.type);
  auto replica = Kokkos::create_mirror_view(p.replica);
  auto flags = Kokkos::create_mirror_view(p.flags);
  for (std::size_t r = 0; r < specs.size(); ++r) {
    const HostParticles& hp = *specs[r].particles;
    for (int k = 0; k < reps_[r].initial_count; ++k) {
      const int i = reps_[r].begin + k;
      for (int c = 0; c < 3; ++c) {
        x(i, c) = hp.x[k][c];
        v(i, c) = hp.v[k][c];
        w(i, c) = hp.omega[k][c];
      }
      radius(i) = hp.radius[k];
      mass(i) = hp.mass[k];
      id(i) = static_cast<int>(hp.id[k] + reps_[r].id_offset);
      type(i) = hp.type[k];
      if (batch()) replica(i) = static_cast<int>(r);
      flags(i) = is_frozen_type(*specs[r].frozen_types, hp.type[k]) ? kFrozen : 0u;
    }
  }
  Kokkos::deep_copy(p.x, x);
  Kokkos::deep_copy(p.v, v);
  Kokkos::deep_copy(p.omega, w);
  Kokkos::deep_copy(p.radius, radius);
  Kokkos::deep_copy(p.mass, mass);
  Kokkos::deep_copy(p.id, id);
  Kokkos::deep_copy(p.type, type);
  Kokkos::deep_copy(p.replica, replica);
  Kokkos::deep_copy(p.flags, flags);
  Kokkos::deep_copy(p.force, 0.0);
  Kokkos::deep_copy(p.torque, 0.0);
  Kokkos::deep_copy(p.wall_shear, 0.0);
}

namespace {
kernels::ReplicaParams replica_params(const EngineOptions& o, bool retired) {
  kernels::ReplicaParams rp;
  rp.contact = o.contact;
  rp.walls = o.walls;
  for (int d = 0; d < 3; ++d) rp.gravity[d] = o.gravity[d];
  rp.outlet = o.outlet ? 1 : 0;
  rp.outlet_below_y = o.outlet_below_y;
  rp.retired = retired ? 1 : 0;
  return rp;
}

// Calls f with the scene parameters as the kernels read them: a batch's table on
// the device (one row per replica), or one run's values captured by value in the
// launch (OneScene). The one place that chooses between the two.
template <class F>
decltype(auto) with_scene(bool batch, const kernels::BatchScene<MemSpace>& table, const EngineOptions& single,
                          bool retired, F&& f) {
  if (batch) return f(table);
  return f(kernels::OneScene{replica_params(single, retired)});
}
}  // namespace

// A single run captures its parameters by value in every launch (OneScene); a
// batch keeps them in a small device view, refreshed whenever one changes.
void Engine::upload_params() {
  if (!batch()) return;
  for (int r = 0; r < replicas(); ++r)
    impl_->params_host(r) = replica_params(reps_[r].options, reps_[r].retired);
  Kokkos::deep_copy(impl_->params, impl_->params_host);
}

Engine::~Engine() = default;

int Engine::total_particles() const { return impl_->p.count; }

void Engine::rebuild(bool remove_outlet, bool history_in_map) {
  const ProfilingRegion region("kdem::rebuild");
  auto& m = *impl_;
  const bool friction = features_.pair_friction;
  if (!history_in_map && friction) {
    if (m.list.pairs > 0)
      kernels::save_history<ExecSpace>(m.space, m.p, m.list, m.history);
    else
      m.history.clear();
  }
  if (remove_outlet || purge_retired_) {
    m.bins.reserve(1, m.p.count);
    const int before = m.p.count;
    int leaving_retired = 0;  // not counted as removed through an outlet
    for (const Replica& rep : reps_)
      if (rep.retired) leaving_retired += rep.end - rep.begin;
    const int kept =
        with_scene(batch(), m.batch_scene(), reps_[0].options, reps_[0].retired, [&](const auto& scene) {
          return kernels::keep_order<ExecSpace>(m.space, m.p, scene, remove_outlet, m.bins.order);
        });
    kernels::gather_particles<ExecSpace>(m.space, m.p, m.scratch, m.bins.order, kept);
    std::swap(m.p, m.scratch);
    stats_.particles_removed += before - kept - leaving_retired;
    purge_retired_ = false;
  }
  const kernels::Box box = kernels::particle_bounds<ExecSpace>(m.space, m.p);
  bounds_at_build_ = {box.lo[0], box.lo[1], box.lo[2], box.hi[0], box.hi[1], box.hi[2]};
  const kernels::BinGrid grid =
      kernels::make_grid(box, m.cell_width, kernels::bin_budget(m.p.count), replicas());
  kernels::bin_sort_order<ExecSpace>(m.space, m.p, grid, m.bins);
  kernels::gather_particles<ExecSpace>(m.space, m.p, m.scratch, m.bins.order, m.p.count);
  std::swap(m.p, m.scratch);
  update_ranges(grid.cells());
  kernels::mark_build_positions<ExecSpace>(m.space, m.p);
  update_wall_reach();
  kernels::build_pair_list<ExecSpace>(m.space, m.p, grid, m.bins, reps_[0].options.skin, friction, m.list);
  if (friction) kernels::restore_history<ExecSpace>(m.space, m.p, m.list, m.history);
  stats_.list_builds += 1;
  stats_.pairs = m.list.pairs;
}

// After the sort by replica-major cell key each replica's particles are one
// index range, bounded by the bin offsets at the replica blocks.
void Engine::update_ranges(int cells) {
  auto& m = *impl_;
  const int nrep = replicas();
  std::vector<int> count(nrep);
  for (int r = 0; r < nrep; ++r) count[r] = reps_[r].end - reps_[r].begin;
  if (!batch()) {
    reps_[0].begin = 0;
    reps_[0].end = m.p.count;
  } else {
    kernels::replica_begins<ExecSpace>(m.space, m.bins.offset, m.replica_begin, nrep, cells);
    auto host = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), m.replica_begin);
    for (int r = 0; r < nrep; ++r) {
      reps_[r].begin = host(r);
      reps_[r].end = host(r + 1);
    }
  }
  for (int r = 0; r < nrep; ++r)
    if (!reps_[r].retired) reps_[r].removed += count[r] - (reps_[r].end - reps_[r].begin);
}

// Which walls each particle can meet before the next list build, from its
// position at the build (the walls of its own replica).
void Engine::update_wall_reach() {
  auto& m = *impl_;
  const double skin = reps_[0].options.skin;
  with_scene(batch(), m.batch_scene(), reps_[0].options, false, [&](const auto& scene) {
    kernels::mark_wall_reach<ExecSpace>(m.space, m.p, scene, skin, m.wall_reach);
  });
}

void Engine::compute_forces(bool update_history, bool integrate) {
  const ProfilingRegion region("kdem::forces");
  auto& m = *impl_;
  kernels::StepParams sp;
  sp.dt = reps_[0].options.dt;
  sp.update_history = update_history;
  sp.integrate = integrate;
  auto forces = [&](auto variant, const auto& scene) {
    using Variant = decltype(variant);
    kernels::pair_forces<ExecSpace, Variant>(m.space, m.p, m.list, scene, sp, m.pair_overlap);
    kernels::finish_forces<ExecSpace, Variant>(m.space, m.p, m.list, scene, sp, m.wall_reach, m.wall_overlap);
  };
  // The one place where the features pick the kernel variants (for a batch, the
  // union of its replicas': the specialised kernels equal the general ones to
  // the bit, so a replica's result does not depend on its batch mates) and the
  // way the kernels read the scene parameters.
  if (batch()) kernels::reset_replica_overlap<ExecSpace>(m.space, m.replica_overlap);
  auto run = [&](auto variant) {
    with_scene(batch(), m.batch_scene(), reps_[0].options, false,
               [&](const auto& scene) { forces(variant, scene); });
  };
  auto pick = [&](auto real) {
    using Real = decltype(real);
    if (features_.pair_friction)
      run(kernels::AllFeatures<Real>{});
    else if (features_.rotation)
      run(kernels::FrictionlessPairs<Real>{});
    else
      run(kernels::NoFriction<Real>{});
  };
  if (features_.precision == Precision::Mixed)
    pick(float{});
  else
    pick(double{});
}

void Engine::setup() {
  rebuild(false);
  compute_forces(/*update_history=*/false, /*integrate=*/false);
  setup_done_ = true;
  check();
}

void Engine::setup_next_run() {
  if (!setup_done_) return setup();
  rebuild(false);
  compute_forces(/*update_history=*/false, /*integrate=*/false);
  check();
}

void Engine::step() {
  if (!setup_done_) setup();
  const ProfilingRegion region("kdem::step");
  auto& m = *impl_;
  const double dt = reps_[0].options.dt;
  auto integrate = [&](const auto& scene) {
    return features_.rotation ? kernels::initial_integrate<ExecSpace, true>(m.space, m.p, dt, scene,
                                                                            m.pair_overlap, m.wall_overlap)
                              : kernels::initial_integrate<ExecSpace, false>(m.space, m.p, dt, scene,
                                                                             m.pair_overlap, m.wall_overlap);
  };
  kernels::StepStatus status;
  {
    const ProfilingRegion phase("kdem::step::integrate");
    status = with_scene(batch(), m.batch_scene(), reps_[0].options, false, integrate);
  }
  check_overlap(status.max_overlap, true);
  ++step_;
  if (status.non_finite > 0) fail_non_finite(step_);
  // Batch-wide: one replica's trigger rebuilds every replica's list, which
  // changes no trajectory (results do not depend on the rebuild schedule).
  const double trigger = 0.5 * reps_[0].options.skin;
  bool scheduled = false;
  for (const Replica& rep : reps_)
    scheduled = scheduled || (rep.options.rebuild_every > 0 && step_ % rep.options.rebuild_every == 0);
  if (status.below_outlet > 0)
    rebuild(true);
  else if (status.max_disp2 > trigger * trigger || scheduled)
    rebuild(false);
  compute_forces(/*update_history=*/true, /*integrate=*/true);
}

const ExecSpace& Engine::execution_space() const { return impl_->space; }
const ParticleViews<MemSpace>& Engine::device_particles() const { return impl_->p; }

const PairList<MemSpace>& Engine::device_pairs() const { return impl_->list; }

void Engine::set_walls(int r, const WallSet& walls) {
  Replica& rep = reps_.at(r);
  const std::string who =
      batch() ? "Engine::set_walls (replica " + std::to_string(r) + ")" : "Engine::set_walls";
  if (walls.count > rep.options.walls.count)
    throw std::logic_error(who + ": the wall count may not grow during a run");
  WallSet next = walls;
  for (int w = 0; w < next.count; ++w) {
    // A wall keeps its history column; one without history cannot gain friction.
    next.wall[w].history_column = rep.options.walls.wall[w].history_column;
    if (next.wall[w].history_column < 0 && rep.features.specialized && wall_is_frictional(next.wall[w]))
      throw std::logic_error(who + ": wall " + std::to_string(w) + " was frictionless at set-up");
  }
  rep.options.walls = next;
  upload_params();
  // The reach of the moved walls (before set-up, set-up's list build marks it).
  if (setup_done_) update_wall_reach();
}

void Engine::set_outlet(int r, bool enabled, double below_y) {
  Replica& rep = reps_.at(r);
  rep.options.outlet = enabled;
  rep.options.outlet_below_y = below_y;
  upload_params();
}

void Engine::retire(int r) {
  Replica& rep = reps_.at(r);
  if (rep.retired) return;
  rep.retired = true;
  purge_retired_ = true;
  upload_params();
  // A list build between steps changes no trajectory (as on a restore); before
  // set-up, set-up's own build removes them.
  if (setup_done_) rebuild(false);
}

bool Engine::retired(int r) const { return reps_.at(r).retired; }

int Engine::particle_count(int r) const { return reps_.at(r).end - reps_.at(r).begin; }

std::int64_t Engine::particles_removed(int r) const { return reps_.at(r).removed; }

const EngineOptions& Engine::options(int r) const { return reps_.at(r).options; }

std::int64_t Engine::id_offset(int r) const { return reps_.at(r).id_offset; }
int Engine::id_slots(int r) const { return reps_.at(r).id_slots; }

std::pair<int, int> Engine::replica_range(int r) const {
  // A single run's bookkeeping range is only refreshed at list builds; its
  // particles are always all rows.
  if (!batch()) return {0, impl_->p.count};
  const Replica& rep = reps_.at(r);
  return {rep.begin, rep.end};
}

void Engine::quench(int r) {
  const auto [begin, end] = replica_range(r);
  kernels::zero_motion<ExecSpace>(impl_->space, impl_->p, begin, end);
}

namespace {
template <class View>
std::size_t view_bytes(const View& v) {
  return v.span() * sizeof(typename View::value_type);
}

template <class Particles>
std::size_t particle_bytes(const Particles& p) {
  return view_bytes(p.x) + view_bytes(p.v) + view_bytes(p.omega) + view_bytes(p.force) +
         view_bytes(p.torque) + view_bytes(p.x_at_build) + view_bytes(p.radius) + view_bytes(p.mass) +
         view_bytes(p.id) + view_bytes(p.type) + view_bytes(p.replica) + view_bytes(p.flags) +
         view_bytes(p.wall_shear);
}
}  // namespace

// The union over the replicas, which is what chose the kernels: a feature is on
// when any replica needs it; wall w is frictional when it is in any replica.
EngineFeatures Engine::features() const {
  EngineFeatures f = features_;
  f.walls = 0;
  f.outlet = false;
  f.wall_friction.clear();
  for (int r = 0; r < static_cast<int>(reps_.size()); ++r) {
    const EngineFeatures one = features(r);
    f.outlet = f.outlet || one.outlet;
    f.walls = std::max(f.walls, one.walls);
    f.wall_friction.resize(static_cast<std::size_t>(f.walls), false);
    for (int w = 0; w < one.walls; ++w) f.wall_friction[w] = f.wall_friction[w] || one.wall_friction[w];
  }
  f.frictional_walls = static_cast<int>(std::count(f.wall_friction.begin(), f.wall_friction.end(), true));
  return f;
}

EngineFeatures Engine::features(int r) const {
  const Replica& rep = reps_.at(r);
  EngineFeatures f = rep.features;
  f.outlet = rep.options.outlet;
  f.walls = rep.options.walls.count;
  f.wall_friction.clear();
  f.frictional_walls = 0;
  for (int w = 0; w < rep.options.walls.count; ++w) {
    const bool frictional = rep.options.walls.wall[w].history_column >= 0;
    f.wall_friction.push_back(frictional);
    f.frictional_walls += frictional ? 1 : 0;
  }
  return f;
}

std::size_t Engine::memory_bytes() const {
  const auto& m = *impl_;
  const auto& l = m.list;
  std::size_t bytes = particle_bytes(m.p) + particle_bytes(m.scratch) + view_bytes(m.wall_reach);
  bytes += view_bytes(l.offsets) + view_bytes(l.owner) + view_bytes(l.partner) + view_bytes(l.shear) +
           view_bytes(l.force_terms) + view_bytes(l.torque_terms) + view_bytes(l.touch) +
           view_bytes(l.reduced) + view_bytes(l.gather_offsets) + view_bytes(l.gather) +
           view_bytes(l.gather_code) + view_bytes(l.gather_cursor);
  bytes += view_bytes(m.bins.count) + view_bytes(m.bins.offset) + view_bytes(m.bins.cursor) +
           view_bytes(m.bins.order);
  bytes += view_bytes(m.sum_blocks) + view_bytes(m.ke_by_id);
  bytes += view_bytes(m.params) + view_bytes(m.replica_overlap) + view_bytes(m.replica_begin);
  // UnorderedMap: keys, values, a next index and the hash head per slot, plus
  // its occupancy bitset (about one bit per slot).
  if (features_.pair_friction)
    bytes += static_cast<std::size_t>(m.history.capacity()) *
             (sizeof(std::uint64_t) + sizeof(kernels::Shear3) + 2 * sizeof(std::uint32_t));
  return bytes;
}

HostParticles Engine::snapshot(int r) const {
  const Replica& rep = reps_.at(r);
  return snapshot_range(rep.begin, rep.end, rep.id_offset, rep);
}

HostParticles Engine::snapshot_range(int begin, int end, std::int64_t id_offset, const Replica& box) const {
  const auto& p = impl_->p;
  auto radius = host_rows(p.radius, begin, end);
  auto mass = host_rows(p.mass, begin, end);
  auto id = host_rows(p.id, begin, end);
  auto type = host_rows(p.type, begin, end);
  HostParticles out;
  out.box_lo = box.box_lo;
  out.box_hi = box.box_hi;
  const int n = end - begin;
  out.id.resize(n);
  out.type.resize(n);
  out.radius.resize(n);
  out.mass.resize(n);
  out.x.resize(n);
  out.v.resize(n);
  out.omega.resize(n);
  for (int i = 0; i < n; ++i) {
    out.id[i] = id(i) - id_offset;
    out.type[i] = type(i);
    out.radius[i] = radius(i);
    out.mass[i] = mass(i);
  }
  for (int c = 0; c < 3; ++c) {
    auto x = host_rows(p.x, begin, end, c);
    auto v = host_rows(p.v, begin, end, c);
    auto w = host_rows(p.omega, begin, end, c);
    for (int i = 0; i < n; ++i) {
      out.x[i][c] = x(i);
      out.v[i][c] = v(i);
      out.omega[i][c] = w(i);
    }
  }
  return out;
}

HostForces Engine::forces(int r) const {
  const Replica& rep = reps_.at(r);
  const auto& p = impl_->p;
  HostForces out;
  out.force.resize(rep.end - rep.begin);
  out.torque.resize(rep.end - rep.begin);
  for (int c = 0; c < 3; ++c) {
    auto f = host_rows(p.force, rep.begin, rep.end, c);
    auto t = host_rows(p.torque, rep.begin, rep.end, c);
    for (int i = 0; i < rep.end - rep.begin; ++i) {
      out.force[i][c] = f(i);
      out.torque[i][c] = t(i);
    }
  }
  return out;
}

double Engine::kinetic_energy(int r) const {
  const Replica& rep = reps_.at(r);
  return kinetic_energy_range(rep.begin, rep.end, rep.id_offset, rep.id_slots, rep.initial_count);
}

double Engine::energy(int r, bool translational, bool rotational, const std::vector<int>& types) const {
  const Replica& rep = reps_.at(r);
  // One mask per group, made the first time it is asked for: thermo lines read
  // the same computes at every line, and allocate nothing after the first.
  auto found = impl_->energy_groups.find(types);
  if (found == impl_->energy_groups.end()) {
    const int size = types.empty() ? 0 : *std::max_element(types.begin(), types.end()) + 1;
    Kokkos::View<std::uint8_t*, Kokkos::HostSpace> mask("kdem::energy_group", size);
    for (int t : types)
      if (t >= 0) mask(t) = 1;
    Kokkos::View<std::uint8_t*, MemSpace> group("kdem::energy_group", size);
    Kokkos::deep_copy(group, mask);
    found = impl_->energy_groups.emplace(types, group).first;
  }
  if (static_cast<int>(impl_->ke_by_id.extent(0)) < impl_->id_slots)
    impl_->ke_by_id = Kokkos::View<double*, MemSpace>("kdem::ke_by_id", impl_->id_slots);
  kernels::EnergyParts<MemSpace> parts;
  parts.translational = translational;
  parts.rotational = rotational;
  parts.frozen = true;
  parts.in_group = found->second;
  return kernels::energy_sum<ExecSpace>(impl_->space, impl_->p, rep.begin, rep.end,
                                        static_cast<int>(rep.id_offset), rep.id_slots, rep.initial_count,
                                        impl_->ke_by_id, impl_->sum_blocks, parts);
}

// Particles [begin, end) whose ids lie in [id_offset, id_offset + slots). A
// replica's call repeats its single run's sum exactly: the same slots, in the same
// blocks of the same order.
double Engine::kinetic_energy_range(int begin, int end, std::int64_t id_offset, int slots,
                                    int capacity) const {
  if (static_cast<int>(impl_->ke_by_id.extent(0)) < impl_->id_slots)
    impl_->ke_by_id = Kokkos::View<double*, MemSpace>("kdem::ke_by_id", impl_->id_slots);
  return kernels::energy_sum<ExecSpace>(impl_->space, impl_->p, begin, end, static_cast<int>(id_offset),
                                        slots, capacity, impl_->ke_by_id, impl_->sum_blocks);
}

}  // namespace kdem
