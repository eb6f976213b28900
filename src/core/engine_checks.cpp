// The Engine's guards: the overlap limit (with the timestep resolution of the
// stiffest contact such an overlap can be in) and non-finite values, each an
// error that names the step, the particles and the likely cause.
#include <algorithm>
#include <cmath>
#include <sstream>

#include "core/engine_impl.hpp"
#include "core/kernels/contact_law.hpp"
#include "core/kernels/neighbors.hpp"

namespace kdem {

void Engine::check_overlap(double batch_max, bool positions_advanced) {
  if (!batch()) {
    const double o = batch_max;
    if (o > reps_[0].options.max_overlap_fraction) fail_overlap(0, step_, o, positions_advanced);
    if (resolution(0, o) > 1.0) fail_overlap(0, step_, o, positions_advanced, resolution(0, o));
    return;
  }
  // Nothing to look at unless the batch's largest overlap would fail some
  // replica's limits (the usual case: no copy of the per-replica values).
  bool suspect = false;
  for (int r = 0; r < replicas(); ++r)
    suspect = suspect || (!reps_[r].retired && (batch_max > reps_[r].options.max_overlap_fraction ||
                                                resolution(r, batch_max) > 1.0));
  if (!suspect) return;
  auto host = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), impl_->replica_overlap);
  for (int r = 0; r < replicas(); ++r) {
    if (reps_[r].retired) continue;
    const double o = host(r);
    if (o > reps_[r].options.max_overlap_fraction) fail_overlap(r, step_, o, positions_advanced);
    if (resolution(r, o) > 1.0) fail_overlap(r, step_, o, positions_advanced, resolution(r, o));
  }
}

void Engine::check() {
  auto& m = *impl_;
  double po = 0, wo = 0;
  Kokkos::deep_copy(po, m.pair_overlap);
  Kokkos::deep_copy(wo, m.wall_overlap);
  check_overlap(std::max(po, wo), false);
  for (const Replica& rep : reps_) {
    const HostParticles s = snapshot_range(rep.begin, rep.end, 0, rep);
    for (std::size_t i = 0; i < s.size(); ++i)
      for (int c = 0; c < 3; ++c)
        if (!std::isfinite(s.x[i][c]) || !std::isfinite(s.v[i][c]) || !std::isfinite(s.omega[i][c]))
          fail_non_finite(step_);
  }
}

namespace {
// Undamped contact duration at impact speed v. Hertz, F = K delta^(3/2) with K =
// kn sqrt(Reff): t_c = 2.9432 delta_max / v, delta_max = (5 meff v^2 / 4K)^(2/5).
// Hooke, F = kn delta: t_c = pi sqrt(meff / kn) at any speed.
double contact_time(const ContactParams& c, double reff, double meff, double speed) {
  if (c.law != ContactLaw::HertzHistory) return kPi * std::sqrt(meff / c.kn);
  const double k = c.kn * std::sqrt(reff);
  const double dmax = std::pow(5.0 * meff * speed * speed / (4.0 * k), 0.4);
  return 2.9432 * dmax / speed;
}
}  // namespace

void Engine::fail_non_finite(std::int64_t step) const {
  std::ostringstream os;
  os << "step " << step << ": ";
  int culprit_replica = 0;
  for (int r = 0; r < replicas(); ++r) {
    const HostParticles s = snapshot(r);
    bool found = false;
    for (std::size_t i = 0; i < s.size() && !found; ++i) {
      bool bad = false;
      for (int c = 0; c < 3; ++c)
        bad = bad || !std::isfinite(s.x[i][c]) || !std::isfinite(s.v[i][c]) || !std::isfinite(s.omega[i][c]);
      if (bad) {
        if (batch()) os << "replica " << r << ": ";
        os << "particle id " << s.id[i] << " has a non-finite position, velocity or spin. ";
        found = true;
      }
    }
    if (found) {
      culprit_replica = r;
      break;
    }
  }
  const EngineOptions& o = reps_[culprit_replica].options;
  os << "Likely cause: dt = " << o.dt << " is too large for kn = " << o.contact.kn
     << " (the contact is under-resolved); reduce run.dt.";
  throw SimulationError(os.str());
}

// Velocity Verlet is stable for a contact only while omega dt < 2 (its linearised
// stiffness) and rate dt < 2 (its explicit damping), the limits estimate_timestep
// applies at the expected speed; here they are checked at the overlap reached.
// An under-resolved contact overshoots without ever overlapping much (it kicks
// the spheres apart far faster than they came), so the overlap limit alone misses it.
double Engine::resolution(int r, double ratio) const {
  if (!(ratio > 0.0)) return 0.0;
  const Replica& rep = reps_[r];
  const double q = std::sqrt(ratio);
  const double omega = std::max(std::sqrt(rep.stiffness * q), std::sqrt(rep.linear_stiffness));
  const double rate = std::max(rep.damping * q, rep.linear_damping);
  return 0.5 * rep.options.dt * std::max(omega, rate);
}

// Spheres spread so far that the neighbour grid (cells of at least 2 r_max +
// skin, within the bin budget) must be stretched until one cell holds thousands of
// them: every list build would test millions of pairs, a hang for any real run.
// Host-side, at set-up only; a scene whose grid is not stretched is not binned.
void Engine::check_initial_spread(const std::vector<SceneRef>& specs, double cell_width) {
  kernels::Box box{{HUGE_VAL, HUGE_VAL, HUGE_VAL}, {-HUGE_VAL, -HUGE_VAL, -HUGE_VAL}};
  int n = 0;
  for (const auto& spec : specs)
    for (const auto& x : spec.particles->x) {
      ++n;
      for (int d = 0; d < 3; ++d)
        box.lo[d] = std::min(box.lo[d], x[d]), box.hi[d] = std::max(box.hi[d], x[d]);
    }
  if (n == 0) return;
  const int replicas = static_cast<int>(specs.size());
  const kernels::BinGrid grid = kernels::make_grid(box, cell_width, kernels::bin_budget(n), replicas);
  double width = 0;
  for (int d = 0; d < 3; ++d)
    if (grid.inv_width[d] > 0) width = std::max(width, 1.0 / grid.inv_width[d]);
  constexpr int kMaxPerCell = 4096;
  if (width <= 4 * cell_width || n < kMaxPerCell) return;
  std::vector<int> keys;
  keys.reserve(static_cast<std::size_t>(n));
  for (int r = 0; r < replicas; ++r)
    for (const auto& x : specs[static_cast<std::size_t>(r)].particles->x)
      keys.push_back(grid.key_of(r, x[0], x[1], x[2]));
  std::sort(keys.begin(), keys.end());
  int fullest = 0;
  for (std::size_t i = 0, j = 0; i < keys.size(); i = j) {
    while (j < keys.size() && keys[j] == keys[i]) ++j;
    fullest = std::max(fullest, static_cast<int>(j - i));
  }
  if (fullest < kMaxPerCell) return;
  std::ostringstream os;
  os << "the initial spheres span x " << box.lo[0] << " .. " << box.hi[0] << ", y " << box.lo[1] << " .. "
     << box.hi[1] << ", z " << box.lo[2] << " .. " << box.hi[2] << ": to cover that within its budget the "
     << "neighbour grid needs cells " << width << " wide (2 r_max + skin = " << cell_width << "), and one of "
     << "them holds " << fullest << " spheres, so every neighbour-list build would test ~"
     << 0.5 * fullest * fullest
     << " pairs. Likely cause: spheres placed far from the rest (an extreme coordinate in the data file or "
        "the "
        "scene); move them, or leave them out";
  throw InputError(os.str());
}

// An overlap beyond the limit in the state given to the engine, before any step:
// no dt causes that, the positions (or walls) do. Bad input.
void Engine::fail_initial_overlap(int r, double ratio, const std::string& culprit, double resolution) const {
  const EngineOptions& options = reps_[r].options;
  std::ostringstream os;
  os << "the initial state";
  if (batch()) os << " of replica " << r;
  os << " has an overlap of " << ratio << " of the radius";
  if (!culprit.empty()) os << " (" << culprit << ")";
  if (resolution > 1.0)
    os << ", so deep that its stiffness needs dt < " << options.dt / resolution
       << ". The cause is the input, not dt: move these spheres apart (or the wall)";
  else
    os << ", beyond safety.max_overlap_fraction = " << options.max_overlap_fraction
       << ". The cause is the input, not dt: move these spheres apart (or the wall), or raise "
          "safety.max_overlap_fraction if the overlap is meant";
  throw InputError(os.str());
}

void Engine::fail_overlap(int r, std::int64_t step, double ratio, bool positions_advanced,
                          double resolution) const {
  const Replica& rep = reps_[r];
  const EngineOptions& options = rep.options;
  // Replica r's particles (local index k is engine index begin + k; its pairs
  // and walls are all its own).
  HostParticles s = snapshot(r);
  const int begin = rep.begin;
  // The overlap was measured by the last force pass; when the first half-step has
  // already moved the particles, step them back (x - dt v) to find the culprits.
  const auto flags = host_rows(impl_->p.flags, rep.begin, rep.end);
  if (positions_advanced)
    for (std::size_t i = 0; i < s.size(); ++i)
      if (!(flags(i) & kFrozen))
        for (int c = 0; c < 3; ++c) s.x[i][c] -= options.dt * s.v[i][c];
  double worst = -1.0;
  std::string culprit;
  const auto list_offsets = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), impl_->list.offsets);
  const auto list_partner = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), impl_->list.partner);
  for (int i = 0; i < static_cast<int>(s.size()); ++i) {
    for (int k = list_offsets(begin + i); k < list_offsets(begin + i + 1); ++k) {
      const int j = list_partner(k) - begin;
      double d2 = 0;
      for (int c = 0; c < 3; ++c) d2 += (s.x[i][c] - s.x[j][c]) * (s.x[i][c] - s.x[j][c]);
      const double q = (s.radius[i] + s.radius[j] - std::sqrt(d2)) / std::min(s.radius[i], s.radius[j]);
      if (q > worst) {
        worst = q;
        culprit = "particles id " + std::to_string(s.id[i]) + " and " + std::to_string(s.id[j]);
      }
    }
    for (int w = 0; w < options.walls.count; ++w) {
      const WallParams& wall = options.walls.wall[w];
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
  if (step == 0 && !positions_advanced) {  // the state as given, before any step: the input's fault
    fail_initial_overlap(r, ratio, culprit, resolution);
  }
  os << "step " << step << ": ";
  if (batch()) os << "replica " << r << ": ";
  if (resolution > 1.0)
    os << "contact under-resolved: at an overlap of " << ratio
       << " of the radius its contact stiffness needs dt < " << options.dt / resolution
       << " (explicit-integration limit), dt = " << options.dt;
  else
    os << "overlap of " << ratio
       << " of the radius exceeds safety.max_overlap_fraction = " << options.max_overlap_fraction;
  if (!culprit.empty()) os << " (" << culprit << ")";
  const double speed = std::max(2 * vmax, 1e-3);
  const double tc = contact_time(options.contact, 0.5 * rmin, 0.5 * mmin, speed);
  os << ". Likely cause: dt = " << options.dt << " is too large for kn = " << options.contact.kn
     << " at impact speeds up to " << speed << " (" << normal_law_name(options.contact.law)
     << " contact time ~" << tc << "; dt <= " << tc / 50 << " resolves it), or kn is too soft for the load.";
  throw SimulationError(os.str());
}

}  // namespace kdem
