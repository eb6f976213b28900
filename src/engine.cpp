#include "kdem/engine.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>

#include "kernels/diagnostics.hpp"
#include "kernels/forces.hpp"
#include "kernels/history.hpp"
#include "kernels/integrate.hpp"
#include "kernels/neighbors.hpp"

namespace kdem {

struct Engine::Impl {
  ParticleViews<MemSpace> p;
  ParticleViews<MemSpace> scratch;  // target of sorting / compaction gathers
  PairList<MemSpace> list;
  kernels::BinStorage<MemSpace> bins;
  kernels::HistoryMap<ExecSpace, MemSpace> history;
  Kokkos::View<double, MemSpace> pair_overlap{"kdem::pair_overlap"};
  Kokkos::View<double, MemSpace> wall_overlap{"kdem::wall_overlap"};
  Kokkos::View<double*, MemSpace> sum_blocks;
  Kokkos::View<double*, MemSpace> ke_by_id;  // scratch: per-id energies
  int id_slots = 0;                          // max id + 1
  double cell_width = 1.0;
  // Bounds for the resolution guard (Engine::resolution): omega^2 <= stiffness *
  // sqrt(q) and damping rate <= damping * sqrt(q) for any contact at overlap q.
  double stiffness = 0.0, damping = 0.0;
};

namespace {

// Scene -> kernel variants. Without specialisation every feature is on (the
// general kernels), which must give the same results: tests compare the two.
EngineFeatures derive_features(const EngineOptions& o, bool any_frozen) {
  EngineFeatures f;
  f.specialized = o.specialize_kernels;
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
  return o;
}

Engine::Engine(const EngineOptions& options, const HostParticles& hp, const std::vector<int>& frozen_types)
    : impl_(new Impl), options_(options) {
  const int n = static_cast<int>(hp.size());
  template_.box_lo = hp.box_lo;
  template_.box_hi = hp.box_hi;
  auto& p = impl_->p;
  bool any_frozen = false;
  for (int i = 0; i < n; ++i)
    any_frozen =
        any_frozen || std::find(frozen_types.begin(), frozen_types.end(), hp.type[i]) != frozen_types.end();
  features_ = derive_features(options_, any_frozen);
  int wall_columns = 0;
  for (int w = 0; w < options_.walls.count; ++w) {
    options_.walls.wall[w].history_column = features_.wall_friction[w] ? wall_columns : -1;
    wall_columns += features_.wall_friction[w] ? 3 : 0;
  }
  p.allocate(n, wall_columns, features_.rotation, "kdem::particles::");
  impl_->scratch.allocate(n, wall_columns, features_.rotation, "kdem::particles_scratch::");
  p.count = n;
  auto x = Kokkos::create_mirror_view(p.x);
  auto v = Kokkos::create_mirror_view(p.v);
  auto w = Kokkos::create_mirror_view(p.omega);
  auto radius = Kokkos::create_mirror_view(p.radius);
  auto mass = Kokkos::create_mirror_view(p.mass);
  auto id = Kokkos::create_mirror_view(p.id);
  auto type = Kokkos::create_mirror_view(p.type);
  auto flags = Kokkos::create_mirror_view(p.flags);
  double rmax = 0.0, r_over_m = 0.0, rmax_mobile = 0.0;
  for (int i = 0; i < n; ++i) {
    for (int c = 0; c < 3; ++c) {
      x(i, c) = hp.x[i][c];
      v(i, c) = hp.v[i][c];
      w(i, c) = hp.omega[i][c];
    }
    radius(i) = hp.radius[i];
    mass(i) = hp.mass[i];
    id(i) = static_cast<int>(hp.id[i]);
    type(i) = hp.type[i];
    const bool frozen = std::find(frozen_types.begin(), frozen_types.end(), hp.type[i]) != frozen_types.end();
    flags(i) = frozen ? kFrozen : 0u;
    rmax = std::max(rmax, hp.radius[i]);
    if (!frozen) {
      r_over_m = std::max(r_over_m, hp.radius[i] / hp.mass[i]);
      rmax_mobile = std::max(rmax_mobile, hp.radius[i]);
    }
  }
  // A contact at overlap delta = q Rs (Rs the smaller radius; the wall: R) has
  // omega^2 = 1.5 kn sqrt(R* delta) / meff and damping rate gamma_n sqrt(R* delta),
  // with R* <= Rs, 1/meff = 1/mi + 1/mj over its mobile spheres, and Rs no larger
  // than a mobile sphere's radius: omega^2 <= 3 kn sqrt(q) max(R/m) and rate <=
  // gamma_n sqrt(q) max(R), maxima over mobile spheres, kn and gamma_n over the laws.
  double kn = options.contact.kn, gamma_n = options.contact.gamma_n;
  for (int k = 0; k < options.walls.count; ++k) {
    kn = std::max(kn, options.walls.wall[k].contact.kn);
    gamma_n = std::max(gamma_n, options.walls.wall[k].contact.gamma_n);
  }
  impl_->stiffness = 3.0 * kn * r_over_m;
  impl_->damping = gamma_n * rmax_mobile;
  Kokkos::deep_copy(p.x, x);
  Kokkos::deep_copy(p.v, v);
  Kokkos::deep_copy(p.omega, w);
  Kokkos::deep_copy(p.radius, radius);
  Kokkos::deep_copy(p.mass, mass);
  Kokkos::deep_copy(p.id, id);
  Kokkos::deep_copy(p.type, type);
  Kokkos::deep_copy(p.flags, flags);
  Kokkos::deep_copy(p.force, 0.0);
  Kokkos::deep_copy(p.torque, 0.0);
  Kokkos::deep_copy(p.wall_shear, 0.0);
  impl_->cell_width = 2.0 * rmax + options.skin;
  std::int64_t max_id = 0;
  for (std::int64_t pid : hp.id) max_id = std::max(max_id, pid);
  impl_->id_slots = static_cast<int>(max_id + 1);
  if (features_.pair_friction)
    impl_->history = kernels::HistoryMap<ExecSpace, MemSpace>(static_cast<std::uint32_t>(4 * n + 1024));
  Kokkos::deep_copy(impl_->pair_overlap, 0.0);
  Kokkos::deep_copy(impl_->wall_overlap, 0.0);
}

Engine::~Engine() = default;

int Engine::particle_count() const { return impl_->p.count; }

void Engine::rebuild(bool remove_outlet, bool history_in_map) {
  auto& m = *impl_;
  const bool friction = features_.pair_friction;
  if (!history_in_map && friction) {
    if (m.list.pairs > 0)
      kernels::save_history<ExecSpace>(m.p, m.list, m.history);
    else
      m.history.clear();
  }
  if (remove_outlet) {
    m.bins.reserve(1, m.p.count);
    const int before = m.p.count;
    const int kept = kernels::outlet_keep_order<ExecSpace>(m.p, options_.outlet_below_y, m.bins.order);
    kernels::gather_particles<ExecSpace>(m.p, m.scratch, m.bins.order, kept);
    std::swap(m.p, m.scratch);
    stats_.particles_removed += before - kept;
  }
  const kernels::Box box = kernels::particle_bounds<ExecSpace>(m.p);
  const long max_bins = std::max<long>(8L * m.p.count, 1L << 16);
  const kernels::BinGrid grid = kernels::make_grid(box, m.cell_width, max_bins);
  kernels::bin_sort_order<ExecSpace>(m.p, grid, m.bins);
  kernels::gather_particles<ExecSpace>(m.p, m.scratch, m.bins.order, m.p.count);
  std::swap(m.p, m.scratch);
  auto x = m.p.x, x_at_build = m.p.x_at_build;
  Kokkos::parallel_for(
      "kdem::mark_build_position", Kokkos::RangePolicy<ExecSpace>(0, m.p.count), KOKKOS_LAMBDA(const int i) {
        for (int c = 0; c < 3; ++c) x_at_build(i, c) = x(i, c);
      });
  kernels::build_pair_list<ExecSpace>(m.p, grid, m.bins, options_.skin, friction, m.list);
  if (friction) kernels::restore_history<ExecSpace>(m.p, m.list, m.history);
  stats_.list_builds += 1;
  stats_.pairs = m.list.pairs;
}

void Engine::compute_forces(bool update_history, bool integrate) {
  auto& m = *impl_;
  kernels::StepParams sp;
  sp.dt = options_.dt;
  sp.update_history = update_history;
  sp.integrate = integrate;
  for (int d = 0; d < 3; ++d) sp.gravity[d] = options_.gravity[d];
  // The one place where the scene's features pick the kernel variants.
  auto run = [&](auto variant) {
    using Variant = decltype(variant);
    kernels::pair_forces<ExecSpace, Variant>(m.p, m.list, options_.contact, sp, m.pair_overlap);
    kernels::finish_forces<ExecSpace, Variant>(m.p, m.list, options_.walls, sp, m.wall_overlap);
  };
  if (features_.pair_friction)
    run(kernels::AllFeatures{});
  else if (features_.rotation)
    run(kernels::FrictionlessPairs{});
  else
    run(kernels::NoFriction{});
}

void Engine::setup() {
  rebuild(false);
  compute_forces(/*update_history=*/false, /*integrate=*/false);
  setup_done_ = true;
  check();
}

void Engine::check() {
  auto& m = *impl_;
  double po = 0, wo = 0;
  Kokkos::deep_copy(po, m.pair_overlap);
  Kokkos::deep_copy(wo, m.wall_overlap);
  const double o = std::max(po, wo);
  if (o > options_.max_overlap_fraction) fail_overlap(step_, o, false);
  if (resolution(o) > 1.0) fail_overlap(step_, o, false, resolution(o));
  const HostParticles s = snapshot();
  for (std::size_t i = 0; i < s.size(); ++i)
    for (int c = 0; c < 3; ++c)
      if (!std::isfinite(s.x[i][c]) || !std::isfinite(s.v[i][c]) || !std::isfinite(s.omega[i][c]))
        fail_non_finite(step_);
}

void Engine::step() {
  if (!setup_done_) setup();
  auto& m = *impl_;
  const kernels::StepStatus status =
      features_.rotation
          ? kernels::initial_integrate<ExecSpace, true>(
                m.p, options_.dt, options_.outlet, options_.outlet_below_y, m.pair_overlap, m.wall_overlap)
          : kernels::initial_integrate<ExecSpace, false>(
                m.p, options_.dt, options_.outlet, options_.outlet_below_y, m.pair_overlap, m.wall_overlap);
  if (status.max_overlap > options_.max_overlap_fraction) fail_overlap(step_, status.max_overlap, true);
  if (resolution(status.max_overlap) > 1.0)
    fail_overlap(step_, status.max_overlap, true, resolution(status.max_overlap));
  ++step_;
  if (status.non_finite > 0) fail_non_finite(step_);
  const double trigger = 0.5 * options_.skin;
  if (status.below_outlet > 0)
    rebuild(true);
  else if (status.max_disp2 > trigger * trigger ||
           (options_.rebuild_every > 0 && step_ % options_.rebuild_every == 0))
    rebuild(false);
  compute_forces(/*update_history=*/true, /*integrate=*/true);
}

const ParticleViews<MemSpace>& Engine::device_particles() const { return impl_->p; }

const PairList<MemSpace>& Engine::device_pairs() const { return impl_->list; }

void Engine::set_walls(const WallSet& walls) {
  if (walls.count > options_.walls.count)
    throw std::logic_error("Engine::set_walls: the wall count may not grow during a run");
  WallSet next = walls;
  for (int w = 0; w < next.count; ++w) {
    // A wall keeps its history column; one without history cannot gain friction.
    next.wall[w].history_column = options_.walls.wall[w].history_column;
    if (next.wall[w].history_column < 0 && features_.specialized && wall_is_frictional(next.wall[w]))
      throw std::logic_error("Engine::set_walls: wall " + std::to_string(w) + " was frictionless at set-up");
  }
  options_.walls = next;
}

void Engine::set_outlet(bool enabled, double below_y) {
  options_.outlet = enabled;
  options_.outlet_below_y = below_y;
}

EngineState Engine::save_state() const {
  const auto& p = impl_->p;
  const auto& list = impl_->list;
  EngineState st;
  st.step = step_;
  st.list_builds = stats_.list_builds;
  st.particles_removed = stats_.particles_removed;
  st.particles = snapshot();
  const int n = p.count;
  auto force = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), p.force);
  auto torque = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), p.torque);
  auto flags = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), p.flags);
  auto wall_shear = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), p.wall_shear);
  st.force.resize(n);
  st.torque.resize(n);
  st.flags.resize(n);
  st.wall_columns = static_cast<int>(p.wall_shear.extent(1));
  st.wall_shear.resize(static_cast<std::size_t>(n) * st.wall_columns);
  for (int i = 0; i < n; ++i) {
    for (int c = 0; c < 3; ++c) {
      st.force[i][c] = force(i, c);
      st.torque[i][c] = features_.rotation ? torque(i, c) : 0.0;
    }
    st.flags[i] = flags(i);
    for (int c = 0; c < st.wall_columns; ++c)
      st.wall_shear[static_cast<std::size_t>(i) * st.wall_columns + c] = wall_shear(i, c);
  }
  if (list.pairs > 0 && features_.pair_friction) {
    auto owner = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), list.owner);
    auto partner = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), list.partner);
    auto shear = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), list.shear);
    auto touch = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), list.touch);
    for (int k = 0; k < list.pairs; ++k) {
      if (!touch(k) || (shear(k, 0) == 0.0 && shear(k, 1) == 0.0 && shear(k, 2) == 0.0)) continue;
      std::int64_t a = st.particles.id[owner(k)], b = st.particles.id[partner(k)];
      double sign = 1.0;
      if (a > b) {
        std::swap(a, b);
        sign = -1.0;
      }
      st.pair_a.push_back(a);
      st.pair_b.push_back(b);
      st.pair_shear.push_back({sign * shear(k, 0), sign * shear(k, 1), sign * shear(k, 2)});
    }
  }
  return st;
}

void Engine::restore_state(const EngineState& st) {
  auto& m = *impl_;
  auto& p = m.p;
  const int n = static_cast<int>(st.particles.size());
  if (n != p.count || st.wall_columns != static_cast<int>(p.wall_shear.extent(1)))
    throw std::runtime_error("checkpoint does not match the engine (particle count or walls differ)");
  auto force = Kokkos::create_mirror_view(p.force);
  auto torque = Kokkos::create_mirror_view(p.torque);
  auto flags = Kokkos::create_mirror_view(p.flags);
  auto wall_shear = Kokkos::create_mirror_view(p.wall_shear);
  for (int i = 0; i < n; ++i) {
    for (int c = 0; c < 3; ++c) {
      force(i, c) = st.force[i][c];
      if (features_.rotation) torque(i, c) = st.torque[i][c];
    }
    flags(i) = st.flags[i];
    for (int c = 0; c < st.wall_columns; ++c)
      wall_shear(i, c) = st.wall_shear[static_cast<std::size_t>(i) * st.wall_columns + c];
  }
  Kokkos::deep_copy(p.force, force);
  Kokkos::deep_copy(p.torque, torque);
  Kokkos::deep_copy(p.flags, flags);
  Kokkos::deep_copy(p.wall_shear, wall_shear);
  // Pair history into the map, then a list build that reads it back.
  const int np = static_cast<int>(st.pair_a.size());
  if (!features_.pair_friction && np > 0)
    throw std::runtime_error("checkpoint has pair shear history but the scene's pairs are frictionless");
  if (features_.pair_friction) load_history_map(st);
  step_ = st.step;
  rebuild(false, /*history_in_map=*/true);
  // The rebuild above is the restore's own; the statistics continue the run's.
  stats_.list_builds = st.list_builds;
  stats_.particles_removed = st.particles_removed;
  setup_done_ = true;
}

void Engine::load_history_map(const EngineState& st) {
  auto& m = *impl_;
  const int np = static_cast<int>(st.pair_a.size());
  Kokkos::View<std::uint64_t*, MemSpace> keys("kdem::restore_keys", np);
  Kokkos::View<double* [3], Kokkos::LayoutLeft, MemSpace> values("kdem::restore_values", np);
  auto hk = Kokkos::create_mirror_view(keys);
  auto hv = Kokkos::create_mirror_view(values);
  for (int k = 0; k < np; ++k) {
    hk(k) = kernels::pair_key(static_cast<int>(st.pair_a[k]), static_cast<int>(st.pair_b[k]));
    for (int c = 0; c < 3; ++c) hv(k, c) = st.pair_shear[k][c];
  }
  Kokkos::deep_copy(keys, hk);
  Kokkos::deep_copy(values, hv);
  if (m.history.capacity() < static_cast<std::uint32_t>(2 * np + 1024)) m.history.rehash(2 * np + 1024);
  for (;;) {
    m.history.clear();
    auto map = m.history;
    Kokkos::parallel_for(
        "kdem::history_load", Kokkos::RangePolicy<ExecSpace>(0, np), KOKKOS_LAMBDA(const int k) {
          kernels::Shear3 s;
          for (int c = 0; c < 3; ++c) s.s[c] = values(k, c);
          map.insert(keys(k), s);
        });
    if (!m.history.failed_insert()) break;
    m.history.rehash(2 * m.history.capacity() + 1024);
  }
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
         view_bytes(p.id) + view_bytes(p.type) + view_bytes(p.flags) + view_bytes(p.wall_shear);
}
}  // namespace

EngineFeatures Engine::features() const {
  EngineFeatures f = features_;
  f.outlet = options_.outlet;
  f.walls = options_.walls.count;
  f.wall_friction.clear();
  f.frictional_walls = 0;
  for (int w = 0; w < options_.walls.count; ++w) {
    const bool frictional = options_.walls.wall[w].history_column >= 0;
    f.wall_friction.push_back(frictional);
    f.frictional_walls += frictional ? 1 : 0;
  }
  return f;
}

std::size_t Engine::memory_bytes() const {
  const auto& m = *impl_;
  const auto& l = m.list;
  std::size_t bytes = particle_bytes(m.p) + particle_bytes(m.scratch);
  bytes += view_bytes(l.offsets) + view_bytes(l.owner) + view_bytes(l.partner) + view_bytes(l.shear) +
           view_bytes(l.force_terms) + view_bytes(l.torque_terms) + view_bytes(l.touch) +
           view_bytes(l.gather_offsets) + view_bytes(l.gather) + view_bytes(l.gather_code) +
           view_bytes(l.gather_cursor);
  bytes += view_bytes(m.bins.count) + view_bytes(m.bins.offset) + view_bytes(m.bins.cursor) +
           view_bytes(m.bins.order);
  bytes += view_bytes(m.sum_blocks) + view_bytes(m.ke_by_id);
  // UnorderedMap: keys, values, a next index and the hash head per slot, plus
  // its occupancy bitset (about one bit per slot).
  if (features_.pair_friction)
    bytes += static_cast<std::size_t>(m.history.capacity()) *
             (sizeof(std::uint64_t) + sizeof(kernels::Shear3) + 2 * sizeof(std::uint32_t));
  return bytes;
}

HostParticles Engine::snapshot() const {
  const auto& p = impl_->p;
  auto x = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), p.x);
  auto v = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), p.v);
  auto w = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), p.omega);
  auto radius = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), p.radius);
  auto mass = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), p.mass);
  auto id = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), p.id);
  auto type = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), p.type);
  HostParticles out;
  out.box_lo = template_.box_lo;
  out.box_hi = template_.box_hi;
  const int n = p.count;
  out.id.resize(n);
  out.type.resize(n);
  out.radius.resize(n);
  out.mass.resize(n);
  out.x.resize(n);
  out.v.resize(n);
  out.omega.resize(n);
  for (int i = 0; i < n; ++i) {
    out.id[i] = id(i);
    out.type[i] = type(i);
    out.radius[i] = radius(i);
    out.mass[i] = mass(i);
    for (int c = 0; c < 3; ++c) {
      out.x[i][c] = x(i, c);
      out.v[i][c] = v(i, c);
      out.omega[i][c] = w(i, c);
    }
  }
  return out;
}

double Engine::kinetic_energy() const {
  const auto& p = impl_->p;
  auto v = p.v, w = p.omega;
  auto mass = p.mass, radius = p.radius;
  auto flags = p.flags;
  auto id = p.id;
  // Settling stops on this value, so it must not depend on the thread count nor
  // on the particles' memory order (which follows list rebuilds, and so differs
  // after a resume): the energies are placed by global id and summed in id order.
  const int slots = impl_->id_slots;
  if (static_cast<long>(slots) > 16L * p.capacity() + (1L << 20)) {
    // Very sparse ids: sum in memory order (still independent of the thread count).
    return kernels::deterministic_sum<ExecSpace>(
        "kdem::kinetic_energy", p.count,
        KOKKOS_LAMBDA(const int i) {
          if (flags(i) & kFrozen) return 0.0;
          const double m = mass(i), inertia = 0.4 * m * radius(i) * radius(i);
          double e = 0.0;
          for (int c = 0; c < 3; ++c) e += m * v(i, c) * v(i, c) + inertia * w(i, c) * w(i, c);
          return 0.5 * e;
        },
        impl_->sum_blocks);
  }
  if (static_cast<int>(impl_->ke_by_id.extent(0)) < slots)
    impl_->ke_by_id = Kokkos::View<double*, MemSpace>("kdem::ke_by_id", slots);
  auto by_id = impl_->ke_by_id;
  Kokkos::deep_copy(Kokkos::subview(by_id, Kokkos::make_pair(0, slots)), 0.0);
  Kokkos::parallel_for(
      "kdem::kinetic_energy_by_id", Kokkos::RangePolicy<ExecSpace>(0, p.count), KOKKOS_LAMBDA(const int i) {
        if (flags(i) & kFrozen) return;
        const double m = mass(i), inertia = 0.4 * m * radius(i) * radius(i);
        double e = 0.0;
        for (int c = 0; c < 3; ++c) e += m * v(i, c) * v(i, c) + inertia * w(i, c) * w(i, c);
        by_id(id(i)) = 0.5 * e;
      });
  return kernels::deterministic_sum<ExecSpace>(
      "kdem::kinetic_energy", slots, KOKKOS_LAMBDA(const int k) { return by_id(k); }, impl_->sum_blocks);
}

namespace {
// Hertz contact duration for F = K delta^(3/2) with K = kn sqrt(Reff), meff and
// impact speed v (undamped): t_c = 2.9432 delta_max / v, delta_max = (5 meff v^2 / 4K)^(2/5).
double hertz_contact_time(double kn, double reff, double meff, double speed) {
  const double k = kn * std::sqrt(reff);
  const double dmax = std::pow(5.0 * meff * speed * speed / (4.0 * k), 0.4);
  return 2.9432 * dmax / speed;
}
}  // namespace

void Engine::fail_non_finite(std::int64_t step) const {
  const HostParticles s = snapshot();
  std::ostringstream os;
  os << "step " << step << ": ";
  for (std::size_t i = 0; i < s.size(); ++i) {
    bool bad = false;
    for (int c = 0; c < 3; ++c)
      bad = bad || !std::isfinite(s.x[i][c]) || !std::isfinite(s.v[i][c]) || !std::isfinite(s.omega[i][c]);
    if (bad) {
      os << "particle id " << s.id[i] << " has a non-finite position, velocity or spin. ";
      break;
    }
  }
  os << "Likely cause: dt = " << options_.dt << " is too large for kn = " << options_.contact.kn
     << " (the contact is under-resolved); reduce run.dt.";
  throw SimulationError(os.str());
}

// Velocity Verlet is stable for a contact only while omega dt < 2 (its linearised
// stiffness) and rate dt < 2 (its explicit damping), the limits estimate_timestep
// applies at the expected speed; here they are checked at the overlap reached.
// An under-resolved contact overshoots without ever overlapping much (it kicks
// the spheres apart far faster than they came), so the overlap limit alone misses it.
double Engine::resolution(double ratio) const {
  if (!(ratio > 0.0)) return 0.0;
  const double q = std::sqrt(ratio);
  const double omega = std::sqrt(impl_->stiffness * q), rate = impl_->damping * q;
  return 0.5 * options_.dt * std::max(omega, rate);
}

void Engine::fail_overlap(std::int64_t step, double ratio, bool positions_advanced, double resolution) const {
  HostParticles s = snapshot();
  // The overlap was measured by the last force pass; when the first half-step has
  // already moved the particles, step them back (x - dt v) to find the culprits.
  const auto flags = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), impl_->p.flags);
  if (positions_advanced)
    for (std::size_t i = 0; i < s.size(); ++i)
      if (!(flags(i) & kFrozen))
        for (int c = 0; c < 3; ++c) s.x[i][c] -= options_.dt * s.v[i][c];
  double worst = -1.0;
  std::string culprit;
  const auto list_offsets = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), impl_->list.offsets);
  const auto list_partner = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), impl_->list.partner);
  for (int i = 0; i < impl_->p.count; ++i) {
    for (int k = list_offsets(i); k < list_offsets(i + 1); ++k) {
      const int j = list_partner(k);
      double d2 = 0;
      for (int c = 0; c < 3; ++c) d2 += (s.x[i][c] - s.x[j][c]) * (s.x[i][c] - s.x[j][c]);
      const double q = (s.radius[i] + s.radius[j] - std::sqrt(d2)) / std::min(s.radius[i], s.radius[j]);
      if (q > worst) {
        worst = q;
        culprit = "particles id " + std::to_string(s.id[i]) + " and " + std::to_string(s.id[j]);
      }
    }
    for (int w = 0; w < options_.walls.count; ++w) {
      const WallParams& wall = options_.walls.wall[w];
      const double dist = kernels::wall_offset(wall, s.x[i][wall.axis]);
      if (dist == 0.0 || std::fabs(dist) > s.radius[i]) continue;
      const double q = (s.radius[i] - std::fabs(dist)) / s.radius[i];
      if (q > worst) {
        worst = q;
        culprit = "particle id " + std::to_string(s.id[i]) + " against wall " + std::to_string(w) + " (" +
                  "xyz"[wall.axis] + " plane)";
      }
    }
  }
  double vmax = 0.0, rmin = 1e300, mmin = 1e300;
  for (std::size_t i = 0; i < s.size(); ++i) {
    vmax = std::max(vmax, std::sqrt(s.v[i][0] * s.v[i][0] + s.v[i][1] * s.v[i][1] + s.v[i][2] * s.v[i][2]));
    rmin = std::min(rmin, s.radius[i]);
    mmin = std::min(mmin, s.mass[i]);
  }
  std::ostringstream os;
  if (resolution > 1.0)
    os << "step " << step << ": contact under-resolved: at an overlap of " << ratio
       << " of the radius its Hertz stiffness needs dt < " << options_.dt / resolution
       << " (explicit-integration limit), dt = " << options_.dt;
  else
    os << "step " << step << ": overlap of " << ratio
       << " of the radius exceeds safety.max_overlap_fraction = " << options_.max_overlap_fraction;
  if (!culprit.empty()) os << " (" << culprit << ")";
  const double speed = std::max(2 * vmax, 1e-3);
  const double tc = hertz_contact_time(options_.contact.kn, 0.5 * rmin, 0.5 * mmin, speed);
  os << ". Likely cause: dt = " << options_.dt << " is too large for kn = " << options_.contact.kn
     << " at impact speeds up to " << speed << " (Hertz contact time ~" << tc << "; dt <= " << tc / 50
     << " resolves it), or kn is too soft for the load.";
  throw SimulationError(os.str());
}

}  // namespace kdem
