#include "kdem/engine.hpp"

#include <algorithm>
#include <climits>
#include <cmath>
#include <sstream>
#include <type_traits>

#include "core/engine_impl.hpp"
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
  f.pair_friction = !f.specialized || law_is_frictional(o.contact, o.contact.mu);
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
  o.lost_axes = scene.outlet.lost ? 7 : 0;
  o.lost_box_of_particles = scene.outlet.lost;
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
  if (rep.options.lost_box_of_particles)
    for (int d = 0; d < 3; ++d) {
      rep.options.lost_lo[d] = hp.box_lo[d];
      rep.options.lost_hi[d] = hp.box_hi[d];
    }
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
  // A Hertz contact at overlap delta = q Rs (Rs the smaller radius; the wall: R)
  // has omega^2 = 1.5 kn sqrt(R* delta) / meff and damping rate gamma_n sqrt(R*
  // delta), with R* <= Rs, 1/meff = 1/mi + 1/mj over its mobile spheres, and Rs no
  // larger than a mobile sphere's radius: omega^2 <= 3 kn sqrt(q) max(R/m) and rate
  // <= gamma_n sqrt(q) max(R), maxima over mobile spheres, kn and gamma_n over the
  // Hertz laws. A Hooke contact's omega^2 = kn / meff <= 2 kn max(1/m) and rate
  // gamma_n, whatever the overlap.
  double r_over_m = 0.0, rmax_mobile = 0.0, inv_m = 0.0;
  std::int64_t max_id = 0;
  for (std::size_t i = 0; i < hp.size(); ++i) {
    rmax = std::max(rmax, hp.radius[i]);
    max_id = std::max(max_id, hp.id[i]);
    if (hp.id[i] < 0) throw std::invalid_argument("Engine: particle ids must not be negative");
    if (!is_frozen_type(*spec.frozen_types, hp.type[i])) {
      r_over_m = std::max(r_over_m, hp.radius[i] / hp.mass[i]);
      rmax_mobile = std::max(rmax_mobile, hp.radius[i]);
      inv_m = std::max(inv_m, 1.0 / hp.mass[i]);
    }
  }
  double kn[2] = {0.0, 0.0}, gamma_n[2] = {0.0, 0.0};  // [Hertz, Hooke]
  auto include = [&](const ContactParams& c) {
    const int h = c.law == ContactLaw::HertzHistory ? 0 : 1;
    kn[h] = std::max(kn[h], c.kn);
    gamma_n[h] = std::max(gamma_n[h], c.gamma_n);
  };
  include(rep.options.contact);
  for (int k = 0; k < rep.options.walls.count; ++k) include(rep.options.walls.wall[k].contact);
  rep.stiffness = 3.0 * kn[0] * r_over_m;
  rep.damping = gamma_n[0] * rmax_mobile;
  rep.linear_stiffness = 2.0 * kn[1] * inv_m;
  rep.linear_damping = gamma_n[1];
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
    // Its block of rows: its particles, then one sentinel row that is always
    // dead (kernels/segments.hpp).
    rep.begin = n;
    rep.end = n + rep.initial_count;
    n += rep.initial_count + 1;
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
  allocate_segments(n);
  Kokkos::deep_copy(impl_->pair_overlap, 0.0);
  Kokkos::deep_copy(impl_->wall_overlap, 0.0);
  if (batch()) {
    impl_->params = Kokkos::View<kernels::ReplicaParams*, MemSpace>(
        Kokkos::view_alloc(Kokkos::WithoutInitializing, "kdem::replica_params"), nrep);
    impl_->params_host = Kokkos::create_mirror_view(impl_->params);
    impl_->replica_overlap = Kokkos::View<double*, MemSpace>("kdem::replica_overlap", nrep);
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
    // The sentinel: radius 0 (never in contact), mass 1, dead.
    const int sentinel = reps_[r].end;
    for (int c = 0; c < 3; ++c) x(sentinel, c) = v(sentinel, c) = w(sentinel, c) = 0.0;
    radius(sentinel) = 0.0;
    mass(sentinel) = 1.0;
    id(sentinel) = -1;
    type(sentinel) = 0;
    if (batch()) replica(sentinel) = static_cast<int>(r);
    flags(sentinel) = kFrozen | kGone;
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
  rp.lost = o.lost_axes;
  for (int d = 0; d < 3; ++d) {
    rp.lost_lo[d] = o.lost_lo[d];
    rp.lost_hi[d] = o.lost_hi[d];
  }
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

int Engine::total_particles() const {
  int n = 0;
  for (const Replica& rep : reps_) n += rep.end - rep.begin;
  return n;
}

std::int64_t Engine::list_builds(int r) const { return reps_.at(r).list_builds; }

namespace {
// The device view's values in its host mirror, allocated once; on a host
// backend the mirror is the view itself and nothing is copied (as
// create_mirror_view_and_copy, which allocated a mirror per call on a GPU).
template <class HostView, class DeviceView>
void read_back(const ExecSpace& space, const HostView& host, const DeviceView& device) {
  if (host.data() == device.data()) return;
  Kokkos::deep_copy(space, host, device);
  space.fence();
}

// The per-slot views of `list` at `slots` slots (the row arrays are kept).
// Frictionless pairs keep no shear and make no torque: those views stay empty.
void allocate_pair_slots(PairList<MemSpace>& list, int slots, bool pair_friction) {
  using int_view = Kokkos::View<int*, MemSpace>;
  using vec3_view = PairList<MemSpace>::vec3_view;
  auto alloc = [](const char* label) {
    return Kokkos::view_alloc(Kokkos::WithoutInitializing, std::string(label));
  };
  const int friction_slots = pair_friction ? slots : 0;
  list.owner = int_view(alloc("kdem::pair_owner"), slots);
  list.partner = int_view(alloc("kdem::pair_partner"), slots);
  list.shear = vec3_view(alloc("kdem::pair_shear"), friction_slots);
  list.force_terms = vec3_view(alloc("kdem::pair_force_terms"), slots);
  list.torque_terms = vec3_view(alloc("kdem::pair_torque_terms"), friction_slots);
  list.touch = Kokkos::View<std::uint8_t*, MemSpace>(alloc("kdem::pair_touch"), slots);
  list.reduced = Kokkos::View<double* [2], Kokkos::LayoutRight, MemSpace>(alloc("kdem::pair_reduced"), slots);
  list.gather = Kokkos::View<std::uint64_t*, MemSpace>(alloc("kdem::gather"), 2 * slots);
  list.gather_code = int_view(alloc("kdem::gather_code"), 2 * slots);
}
}  // namespace

// The per-replica blocks on the device, and the list's row arrays (rows + 1).
void Engine::allocate_segments(int rows) {
  auto& m = *impl_;
  const int nrep = replicas();
  auto ints = [](const char* label, int size) {
    return Kokkos::View<int*, MemSpace>(std::string(label), size);
  };
  m.plan = ints("kdem::rebuild_plan", nrep);
  m.all_plan = ints("kdem::rebuild_all", nrep);
  Kokkos::deep_copy(m.all_plan, kernels::kRebuild);
  m.row_base = ints("kdem::row_base", nrep + 1);
  m.row_end = ints("kdem::row_end", nrep);
  m.row_end_next = ints("kdem::row_end_next", nrep);
  m.pair_base = ints("kdem::pair_base", nrep + 1);
  m.pair_base_host.assign(static_cast<std::size_t>(nrep) + 1, 0);
  m.seg_pairs = ints("kdem::segment_pairs", nrep);
  m.members = ints("kdem::build_members", nrep);
  m.key_base = ints("kdem::key_base", nrep);
  m.grids = Kokkos::View<kernels::BinGrid*, MemSpace>("kdem::replica_grids", nrep);
  m.member_box = Kokkos::View<double* [6], Kokkos::LayoutRight, MemSpace>("kdem::replica_box", nrep);
  m.report = Kokkos::View<int* [3], Kokkos::LayoutRight, MemSpace>("kdem::build_report", nrep);
  // Host copies of a build's inputs and outputs, allocated once (no host
  // allocation per list build on a GPU).
  m.plan_host = Kokkos::create_mirror_view(m.plan);
  m.members_host = Kokkos::create_mirror_view(m.members);
  m.grids_host = Kokkos::create_mirror_view(m.grids);
  m.key_base_host = Kokkos::create_mirror_view(m.key_base);
  m.member_box_host = Kokkos::create_mirror_view(m.member_box);
  m.report_host = Kokkos::create_mirror_view(m.report);
  m.row_scan = ints("kdem::row_scan", rows + 1);
  auto base = Kokkos::create_mirror_view(m.row_base);
  auto end = Kokkos::create_mirror_view(m.row_end);
  for (int r = 0; r < nrep; ++r) {
    base(r) = reps_[r].begin;
    end(r) = reps_[r].end;
  }
  base(nrep) = rows;
  Kokkos::deep_copy(m.row_base, base);
  Kokkos::deep_copy(m.row_end, end);
  m.list.offsets = ints("kdem::pair_offsets", rows + 1);
  m.list.gather_offsets = ints("kdem::gather_offsets", rows + 1);
  m.list.gather_cursor = ints("kdem::gather_cursor", rows + 1);
}

// The list build of the replicas with kRebuild in `plan` (kernels/segments.hpp):
// each member's particles sorted within its rows (those leaving through its
// outlet with kRemoveOutlet, or all of a retired one, dropped), its pairs and
// gather list rebuilt in its segment, its history carried over by id. The other
// replicas are not touched. history_in_map: the map already holds the members'
// shear (a restore).
void Engine::rebuild(const std::vector<int>& plan, bool history_in_map) {
  const ProfilingRegion region("kdem::rebuild");
  auto& m = *impl_;
  std::vector<int> members;
  for (int r = 0; r < replicas(); ++r)
    if (plan[r] & kernels::kRebuild) members.push_back(r);
  if (members.empty()) return;
  const int lo = reps_[members.front()].begin, hi = reps_[members.back()].end + 1;
  const auto& plan_host = m.plan_host;
  const auto& members_host = m.members_host;
  for (int r = 0; r < replicas(); ++r) plan_host(r) = plan[r];
  for (std::size_t k = 0; k < members.size(); ++k) members_host(k) = members[k];
  Kokkos::deep_copy(m.space, m.plan, plan_host);
  Kokkos::deep_copy(m.space, m.members, members_host);
  const bool friction = features_.pair_friction;
  if (friction && !history_in_map)
    kernels::save_history<ExecSpace>(m.space, m.p, m.list, m.rebuild_set(m.plan, lo, hi), m.history);
  sort_members(members, lo, hi);
  const kernels::RebuildSet<MemSpace> set = m.rebuild_set(m.plan, lo, hi);
  kernels::mark_build_positions<ExecSpace>(m.space, m.p, set);
  update_wall_reach(set);
  build_member_lists(members, lo, hi);
  if (friction)
    kernels::restore_history<ExecSpace>(m.space, m.p, m.list, m.rebuild_set(m.plan, lo, hi), m.history);
  kernels::reset_plan<ExecSpace>(m.space, m.plan);
  stats_.list_builds += 1;
  stats_.pairs = 0;
  for (int r : members) reps_[r].list_builds += 1;
  for (const Replica& rep : reps_) stats_.pairs += rep.pairs;
}

// Sorts each member's live particles by cell within its rows (kernels/segments.hpp),
// the leaving ones last and then dead; the members' ends on the device and the
// bounds at the build on the host.
void Engine::sort_members(const std::vector<int>& members, int lo, int hi) {
  auto& m = *impl_;
  const kernels::RebuildSet<MemSpace> set = m.rebuild_set(m.plan, lo, hi);
  kernels::member_bounds<ExecSpace>(m.space, m.p, set, m.members, static_cast<int>(members.size()),
                                    m.member_box);
  read_back(m.space, m.member_box_host, m.member_box);
  const auto& box = m.member_box_host;
  const auto& grids = m.grids_host;
  const auto& key_base = m.key_base_host;
  int bins = 0;
  for (int r : members) {
    Replica& rep = reps_[r];
    kernels::Box b;
    for (int d = 0; d < 3; ++d) {
      b.lo[d] = box(r, d);
      b.hi[d] = box(r, 3 + d);
      rep.box_at_build[d] = b.lo[d];
      rep.box_at_build[3 + d] = b.hi[d];
    }
    const int count = rep.end - rep.begin;
    const long budget = batch() ? std::max<long>(8L * count, 4096L) : kernels::bin_budget(count);
    grids(r) = kernels::make_grid(b, m.cell_width, budget);
    key_base(r) = bins;
    bins += grids(r).cells() + 2;  // and the keys of those leaving and those lost
  }
  Kokkos::deep_copy(m.space, m.grids, grids);
  Kokkos::deep_copy(m.space, m.key_base, key_base);
  m.member_grids = kernels::MemberGrids<MemSpace>{m.grids, m.key_base, bins};
  with_scene(batch(), m.batch_scene(), reps_[0].options, reps_[0].retired, [&](const auto& scene) {
    kernels::member_sort_order<ExecSpace>(m.space, m.p, scene, set, m.member_grids, m.bins);
  });
  kernels::member_gather<ExecSpace>(m.space, m.p, m.scratch, set, m.member_grids, m.bins, m.row_end_next);
  std::swap(m.row_end, m.row_end_next);
  bounds_at_build_ = union_of_build_boxes();
}

// The members' pair lists and gather lists in their segments, the segments
// resized first (relayout_pairs) when a member outgrew its own or the list holds
// much more slack than pairs.
void Engine::build_member_lists(const std::vector<int>& members, int lo, int hi) {
  auto& m = *impl_;
  const double skin = reps_[0].options.skin;
  auto stencil = [&]() {
    return kernels::MemberStencil<MemSpace>{
        m.p.x, m.p.radius, m.p.flags, m.bins.offset, m.rebuild_set(m.plan, lo, hi), m.member_grids, skin};
  };
  kernels::member_pair_count<ExecSpace>(m.space, stencil(), m.row_scan, m.seg_pairs, m.report);
  read_back(m.space, m.report_host, m.report);
  const auto& report = m.report_host;
  for (int r : members) {
    Replica& rep = reps_[r];
    const int end = report(r, 0), lost = report(r, 2);
    if (!rep.retired) {
      rep.removed += rep.end - end - lost;
      rep.lost += lost;
      stats_.particles_removed += rep.end - end - lost;
    }
    rep.end = end;
    rep.pairs = report(r, 1);
  }
  if (segments_need_resizing(members)) resize_segments();
  kernels::member_pair_fill<ExecSpace>(m.space, m.p, stencil(), m.row_scan, features_.pair_friction, m.list);
  const int k_lo = m.pair_base_host[members.front()], k_hi = m.pair_base_host[members.back() + 1];
  kernels::member_slack_inert<ExecSpace>(m.space, m.rebuild_set(m.plan, lo, hi), m.list, k_lo, k_hi);
  kernels::member_gather_list<ExecSpace>(m.space, m.p, m.rebuild_set(m.plan, lo, hi), m.row_scan, k_lo, k_hi,
                                         m.list);
  m.list.pairs = m.pair_base_host[replicas() - 1] + reps_.back().pairs;
}

bool Engine::segments_need_resizing(const std::vector<int>& members) const {
  const auto& base = impl_->pair_base_host;
  for (int r : members)
    if (reps_[r].pairs > base[r + 1] - base[r]) return true;
  long pairs = 0;
  for (const Replica& rep : reps_) pairs += rep.pairs;
  return base.back() > 2 * pairs + 4096L * replicas();
}

// New segment capacities for every replica (its pairs and an eighth, the last
// segment half again: its slack is past the loop's end), the list reallocated
// and the other replicas' pairs moved into it.
void Engine::resize_segments() {
  auto& m = *impl_;
  const int nrep = replicas();
  std::vector<int> base(static_cast<std::size_t>(nrep) + 1, 0);
  for (int r = 0; r < nrep; ++r) {
    const int pairs = reps_[r].pairs;
    base[r + 1] = base[r] + pairs + (r + 1 == nrep ? pairs / 2 : pairs / 8) + 64;
  }
  const int slots = base[nrep];
  PairList<MemSpace> next = m.list;  // the row arrays stay
  allocate_pair_slots(next, slots, features_.pair_friction);
  Kokkos::View<int*, MemSpace> next_base("kdem::pair_base", nrep + 1);
  auto host = Kokkos::create_mirror_view(next_base);
  for (int r = 0; r <= nrep; ++r) host(r) = base[r];
  Kokkos::deep_copy(m.space, next_base, host);
  // The moved replicas: every replica but the members.
  kernels::relayout_pairs<ExecSpace>(m.space, m.rebuild_set(m.plan, 0, m.p.count), m.list, m.list.pairs,
                                     next_base, slots, m.p.count, next);
  m.list = next;
  m.pair_base = next_base;
  m.pair_base_host = base;
}

// Which walls each particle of the set's members can meet before the next list
// build, from its position at its replica's last build (the walls of its own replica).
void Engine::update_wall_reach(const kernels::RebuildSet<MemSpace>& set) {
  auto& m = *impl_;
  const double skin = reps_[0].options.skin;
  with_scene(batch(), m.batch_scene(), reps_[0].options, false, [&](const auto& scene) {
    kernels::mark_wall_reach<ExecSpace>(m.space, m.p, scene, set, skin, m.wall_reach);
  });
}

std::array<double, 6> Engine::union_of_build_boxes() const {
  std::array<double, 6> u{0, 0, 0, 0, 0, 0};
  bool any = false;
  for (const Replica& rep : reps_) {
    if (rep.end == rep.begin) continue;
    for (int d = 0; d < 3; ++d) {
      u[d] = any ? std::min(u[d], rep.box_at_build[d]) : rep.box_at_build[d];
      u[3 + d] = any ? std::max(u[3 + d], rep.box_at_build[3 + d]) : rep.box_at_build[3 + d];
    }
    any = true;
  }
  return u;
}

std::vector<int> Engine::whole_plan() const { return std::vector<int>(reps_.size(), kernels::kRebuild); }
// A run's set-up build is one of LAMMPS' (its exchange loses atoms outside the box).
std::vector<int> Engine::setup_plan() const {
  return std::vector<int>(reps_.size(), kernels::kRebuild | kernels::kRemoveLost);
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
  rebuild(setup_plan());
  compute_forces(/*update_history=*/false, /*integrate=*/false);
  setup_done_ = true;
  check();
}

void Engine::setup_next_run() {
  if (!setup_done_) return setup();
  rebuild(setup_plan());
  compute_forces(/*update_history=*/false, /*integrate=*/false);
  check();
}

void Engine::step() {
  if (!setup_done_) setup();
  const ProfilingRegion region("kdem::step");
  auto& m = *impl_;
  const double dt = reps_[0].options.dt;
  const double trigger = 0.5 * reps_[0].options.skin, trigger2 = trigger * trigger;
  auto integrate = [&](const auto& scene) {
    return features_.rotation
               ? kernels::initial_integrate<ExecSpace, true>(m.space, m.p, dt, scene, m.pair_overlap,
                                                             m.wall_overlap, trigger2, m.plan)
               : kernels::initial_integrate<ExecSpace, false>(m.space, m.p, dt, scene, m.pair_overlap,
                                                              m.wall_overlap, trigger2, m.plan);
  };
  kernels::StepStatus status;
  {
    const ProfilingRegion phase("kdem::step::integrate");
    status = with_scene(batch(), m.batch_scene(), reps_[0].options, false, integrate);
  }
  check_overlap(status.max_overlap, true);
  ++step_;
  if (status.non_finite > 0) fail_non_finite(step_);
  // Each replica rebuilds on its own trigger (the kernel marked it in the plan)
  // or schedule; the others keep their lists.
  const bool triggered = status.max_disp2 > trigger2 || status.below_outlet > 0 || status.outside_box > 0;
  bool scheduled = false;
  for (const Replica& rep : reps_)
    scheduled = scheduled || (rep.options.rebuild_every > 0 && step_ % rep.options.rebuild_every == 0);
  if (triggered || scheduled) {
    std::vector<int> plan(reps_.size(), 0);
    if (triggered && batch()) {
      read_back(m.space, m.plan_host, m.plan);
      const auto& marked = m.plan_host;
      for (int r = 0; r < replicas(); ++r) plan[r] = marked(r);
    } else if (triggered) {
      plan[0] =
          kernels::kRebuild | kernels::kRemoveLost | (status.below_outlet > 0 ? kernels::kRemoveOutlet : 0);
    }
    for (int r = 0; r < replicas(); ++r)
      if (reps_[r].options.rebuild_every > 0 && step_ % reps_[r].options.rebuild_every == 0)
        plan[r] |= kernels::kRebuild;
    rebuild(plan);
  }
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
  if (setup_done_) update_wall_reach(impl_->rebuild_set(impl_->all_plan, 0, impl_->p.count));
}

void Engine::set_outlet(int r, bool enabled, double below_y) {
  Replica& rep = reps_.at(r);
  rep.options.outlet = enabled;
  rep.options.outlet_below_y = below_y;
  upload_params();
}

void Engine::set_lost_box(int r, int axes, const std::array<double, 3>& lo, const std::array<double, 3>& hi) {
  Replica& rep = reps_.at(r);
  rep.options.lost_axes = axes;
  rep.options.lost_box_of_particles = false;
  for (int d = 0; d < 3; ++d) {
    rep.options.lost_lo[d] = lo[d];
    rep.options.lost_hi[d] = hi[d];
  }
  upload_params();
}

void Engine::set_gravity(int r, const std::array<double, 3>& g) {
  Replica& rep = reps_.at(r);
  for (int d = 0; d < 3; ++d) rep.options.gravity[d] = g[d];
  upload_params();
}

void Engine::retire(int r) {
  Replica& rep = reps_.at(r);
  if (rep.retired) return;
  rep.retired = true;
  upload_params();
  // Its own list build between steps removes them (the others are not touched);
  // before set-up, set-up's own build does.
  if (setup_done_) {
    std::vector<int> plan(reps_.size(), 0);
    plan[r] = kernels::kRebuild;
    rebuild(plan);
  }
}

bool Engine::retired(int r) const { return reps_.at(r).retired; }

int Engine::particle_count(int r) const { return reps_.at(r).end - reps_.at(r).begin; }

std::int64_t Engine::particles_removed(int r) const { return reps_.at(r).removed; }
std::int64_t Engine::particles_lost(int r) const { return reps_.at(r).lost; }

const EngineOptions& Engine::options(int r) const { return reps_.at(r).options; }

std::int64_t Engine::id_offset(int r) const { return reps_.at(r).id_offset; }
int Engine::id_slots(int r) const { return reps_.at(r).id_slots; }

std::pair<int, int> Engine::replica_range(int r) const {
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
  bytes += view_bytes(m.params) + view_bytes(m.replica_overlap);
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
