// Engine::save_state / restore_state: the whole state of a single run on the
// host (particles, forces, wall shear, the touching pairs' shear by id), and
// back, with the history map reloaded (rehash and retry when it is full);
// restore_replicas: one such state per replica of a batch.
#include <algorithm>
#include <map>
#include <numeric>

#include "core/engine_impl.hpp"
#include "core/kernels/history.hpp"

namespace kdem {

namespace {
// Particles in id order and pairs in (a, b) order: a saved state (checkpoint,
// pile) does not depend on the engine's memory order, which a restart changes.
void sort_by_id(EngineState& st) {
  HostParticles& p = st.particles;
  const std::size_t n = p.size(), cols = static_cast<std::size_t>(st.wall_columns);
  std::vector<std::size_t> order(n);
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return p.id[a] < p.id[b]; });
  const auto permute = [&](auto& v) {
    auto sorted = v;
    for (std::size_t k = 0; k < n; ++k) sorted[k] = v[order[k]];
    v.swap(sorted);
  };
  permute(p.id), permute(p.type), permute(p.radius), permute(p.mass);
  permute(p.x), permute(p.v), permute(p.omega), permute(st.force), permute(st.torque), permute(st.flags);
  std::vector<double> shear(st.wall_shear.size());
  for (std::size_t k = 0; k < n; ++k)
    std::copy_n(st.wall_shear.begin() + static_cast<std::ptrdiff_t>(order[k] * cols), cols,
                shear.begin() + static_cast<std::ptrdiff_t>(k * cols));
  st.wall_shear.swap(shear);
  std::vector<std::size_t> pairs(st.pair_a.size());
  std::iota(pairs.begin(), pairs.end(), 0);
  std::sort(pairs.begin(), pairs.end(), [&](std::size_t a, std::size_t b) {
    return std::make_pair(st.pair_a[a], st.pair_b[a]) < std::make_pair(st.pair_a[b], st.pair_b[b]);
  });
  EngineState sorted_pairs;
  for (std::size_t k : pairs) {
    sorted_pairs.pair_a.push_back(st.pair_a[k]);
    sorted_pairs.pair_b.push_back(st.pair_b[k]);
    sorted_pairs.pair_shear.push_back(st.pair_shear[k]);
  }
  st.pair_a.swap(sorted_pairs.pair_a);
  st.pair_b.swap(sorted_pairs.pair_b);
  st.pair_shear.swap(sorted_pairs.pair_shear);
}
}  // namespace

EngineState Engine::save_state() const {
  if (batch()) throw std::logic_error("Engine::save_state: checkpoints of a batch are not supported");
  const auto& p = impl_->p;
  const auto& list = impl_->list;
  EngineState st;
  st.step = step_;
  st.list_builds = stats_.list_builds;
  st.particles_removed = stats_.particles_removed;
  st.particles_lost = reps_[0].lost;
  st.particles = snapshot_range(reps_[0].begin, reps_[0].end, 0, reps_[0]);
  const int n = reps_[0].end - reps_[0].begin;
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
  sort_by_id(st);
  return st;
}

namespace {
// Host mirrors of the per-particle state that a restore sets.
template <class Particles>
struct StateMirrors {
  explicit StateMirrors(const Particles& p)
      : force(Kokkos::create_mirror_view(p.force)),
        torque(Kokkos::create_mirror_view(p.torque)),
        flags(Kokkos::create_mirror_view(p.flags)),
        wall_shear(Kokkos::create_mirror_view(p.wall_shear)) {
    Kokkos::deep_copy(wall_shear, 0.0);  // columns a replica does not use stay zero
    Kokkos::deep_copy(flags, p.flags);   // dead rows keep theirs
  }
  // The state's particles into rows [begin, begin + its count).
  void fill(const EngineState& st, int begin, bool rotation) {
    for (std::size_t k = 0; k < st.particles.size(); ++k) {
      const int i = begin + static_cast<int>(k);
      for (int c = 0; c < 3; ++c) {
        force(i, c) = st.force[k][c];
        if (rotation) torque(i, c) = st.torque[k][c];
      }
      flags(i) = st.flags[k];
      for (int c = 0; c < st.wall_columns; ++c) wall_shear(i, c) = st.wall_shear[k * st.wall_columns + c];
    }
  }
  void upload(const Particles& p) const {
    Kokkos::deep_copy(p.force, force);
    Kokkos::deep_copy(p.torque, torque);
    Kokkos::deep_copy(p.flags, flags);
    Kokkos::deep_copy(p.wall_shear, wall_shear);
  }
  typename decltype(Particles::force)::HostMirror force;
  typename decltype(Particles::torque)::HostMirror torque;
  typename decltype(Particles::flags)::HostMirror flags;
  typename decltype(Particles::wall_shear)::HostMirror wall_shear;
};
}  // namespace

void Engine::restore_state(const EngineState& st) {
  if (batch()) throw std::logic_error("Engine::restore_state: a batch restores with restore_replicas");
  auto& p = impl_->p;
  const int n = static_cast<int>(st.particles.size());
  if (n != reps_[0].initial_count || st.wall_columns != static_cast<int>(p.wall_shear.extent(1)))
    throw std::runtime_error("checkpoint does not match the engine (particle count or walls differ)");
  StateMirrors<ParticleViews<MemSpace>> rows(p);
  rows.fill(st, 0, features_.rotation);
  rows.upload(p);
  // Pair history into the map, then a list build that reads it back.
  if (!features_.pair_friction && !st.pair_a.empty())
    throw std::runtime_error("checkpoint has pair shear history but the scene's pairs are frictionless");
  if (features_.pair_friction) load_history_map(st);
  step_ = st.step;
  rebuild(whole_plan(), /*history_in_map=*/true);
  // The rebuild above is the restore's own; the statistics continue the run's.
  stats_.list_builds = st.list_builds;
  stats_.particles_removed = st.particles_removed;
  reps_[0].removed = st.particles_removed;
  reps_[0].lost = st.particles_lost;
  reps_[0].list_builds = st.list_builds;
  setup_done_ = true;
}

void Engine::restore_replicas(const std::vector<EngineState>& states) {
  if (states.size() != reps_.size())
    throw std::invalid_argument("Engine::restore_replicas: " + std::to_string(states.size()) +
                                " states for " + std::to_string(reps_.size()) + " replicas");
  if (setup_done_) throw std::logic_error("Engine::restore_replicas: only before the first step");
  auto& p = impl_->p;
  StateMirrors<ParticleViews<MemSpace>> rows(p);
  EngineState pairs;  // every replica's touching pairs, by device id
  stats_.particles_removed = 0;
  for (std::size_t r = 0; r < states.size(); ++r) {
    const EngineState& st = states[r];
    Replica& rep = reps_[r];
    // The replica's own wall history columns (make_replica), as its single run has them.
    if (static_cast<int>(st.particles.size()) != rep.initial_count || st.wall_columns != rep.wall_columns)
      throw std::runtime_error("Engine::restore_replicas: the state of replica " + std::to_string(r) +
                               " does not match it (particle count or walls differ)");
    if (!features_.pair_friction && !st.pair_a.empty())
      throw std::runtime_error("Engine::restore_replicas: replica " + std::to_string(r) +
                               " has pair shear history but the batch's pairs are frictionless");
    rows.fill(st, rep.begin, features_.rotation);
    for (std::size_t k = 0; k < st.pair_a.size(); ++k) {
      pairs.pair_a.push_back(st.pair_a[k] + rep.id_offset);
      pairs.pair_b.push_back(st.pair_b[k] + rep.id_offset);
      pairs.pair_shear.push_back(st.pair_shear[k]);
    }
    rep.removed = st.particles_removed;
    rep.lost = st.particles_lost;
    stats_.particles_removed += st.particles_removed;
  }
  rows.upload(p);
  if (features_.pair_friction) load_history_map(pairs);
  step_ = 0;
  rebuild(whole_plan(), /*history_in_map=*/true);
  stats_.list_builds = 0;  // the batch's own list builds from here
  // Each replica's own continue its state's, as they would alone.
  for (std::size_t r = 0; r < states.size(); ++r) reps_[r].list_builds = states[r].list_builds;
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
  while (!kernels::load_history<ExecSpace>(m.space, m.history, keys, values, np))
    m.history.rehash(2 * m.history.capacity() + 1024);
}

}  // namespace kdem
