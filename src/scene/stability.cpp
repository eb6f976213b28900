#include "kdem/stability.hpp"

#include <algorithm>
#include <cmath>
#include <optional>
#include <sstream>

namespace kdem {

TimestepEstimate estimate_timestep(const ContactParams& c, double meff, double reff, double speed,
                                   double dt_fraction) {
  TimestepEstimate e;
  e.impact_speed = speed;
  e.meff = meff;
  e.reff = reff;
  e.law = c.law;
  if (c.law != ContactLaw::HertzHistory) {  // linear spring: omega independent of the speed
    const double omega = std::sqrt(c.kn / meff);
    e.peak_overlap = speed / omega;
    e.contact_time = kPi / omega;
    e.stable_dt = c.gamma_n > 0 ? std::min(2.0 / omega, 2.0 / c.gamma_n) : 2.0 / omega;
    e.advised_dt = dt_fraction * e.contact_time;
    return e;
  }
  const double k = c.kn * std::sqrt(reff);
  e.peak_overlap = std::pow(5.0 * meff * speed * speed / (4.0 * k), 0.4);
  e.contact_time = 2.9432752 * e.peak_overlap / speed;
  const double omega = std::sqrt(1.5 * k * std::sqrt(e.peak_overlap) / meff);
  double limit = 2.0 / omega;
  const double damping_rate = c.gamma_n * std::sqrt(e.peak_overlap * reff);
  if (damping_rate > 0) limit = std::min(limit, 2.0 / damping_rate);
  e.stable_dt = limit;
  e.advised_dt = dt_fraction * e.contact_time;
  return e;
}

TimestepEstimate scene_timestep(const Scene& scene, const HostParticles& p) {
  double mmin = 1e300, rmin = 1e300, vmax = 0.0;
  double lo = 1e300, hi = -1e300;
  const double g = std::sqrt(scene.gravity[0] * scene.gravity[0] + scene.gravity[1] * scene.gravity[1] +
                             scene.gravity[2] * scene.gravity[2]);
  for (std::size_t i = 0; i < p.size(); ++i) {
    mmin = std::min(mmin, p.mass[i]);
    rmin = std::min(rmin, p.radius[i]);
    vmax = std::max(vmax, std::sqrt(p.v[i][0] * p.v[i][0] + p.v[i][1] * p.v[i][1] + p.v[i][2] * p.v[i][2]));
    if (g > 0) {
      const double h =
          -(p.x[i][0] * scene.gravity[0] + p.x[i][1] * scene.gravity[1] + p.x[i][2] * scene.gravity[2]) / g;
      lo = std::min(lo, h);
      hi = std::max(hi, h);
    }
  }
  if (p.size() == 0) {
    mmin = 1.0;
    rmin = 0.5;
  }
  const double fall = (g > 0 && hi > lo) ? std::sqrt(2.0 * g * (hi - lo)) : 0.0;
  double speed = scene.run.max_speed > 0 ? scene.run.max_speed : std::max({2.0 * vmax, fall, 0.1});
  // Against each normal law (Hertz, Hooke) with the stiffest parameters of any wall
  // or pair that has it; the estimate with the shorter contact time (and the
  // smaller stable limit of the two).
  std::optional<ContactParams> law[2];
  auto include = [&](const ContactParams& c) {
    auto& l = law[c.law == ContactLaw::HertzHistory ? 0 : 1];
    if (!l) l = c;
    l->kn = std::max(l->kn, c.kn);
    l->gamma_n = std::max(l->gamma_n, c.gamma_n);
  };
  include(scene.contact);
  for (const auto& w : scene.walls) include(w.contact);
  std::optional<TimestepEstimate> best;
  double stable = HUGE_VAL;
  for (const auto& l : law) {
    if (!l) continue;
    const TimestepEstimate e = estimate_timestep(*l, 0.5 * mmin, 0.5 * rmin, speed, scene.run.dt_fraction);
    stable = std::min(stable, e.stable_dt);
    if (!best || e.contact_time < best->contact_time) best = e;
  }
  best->stable_dt = stable;
  return *best;
}

void apply_timestep_policy(Scene& scene, const TimestepEstimate& e) {
  if (scene.run.dt_auto) scene.run.dt = e.advised_dt;
  if (scene.run.time > 0)
    scene.run.steps = static_cast<std::int64_t>(std::ceil(scene.run.time / scene.run.dt - 1e-9));
  if (scene.run.dt > e.stable_dt && !scene.run.force_dt) {
    std::ostringstream os;
    os.precision(4);
    os << scene.source << ": run.dt = " << scene.run.dt << " is above the stable limit " << e.stable_dt
       << " for kn = " << scene.contact.kn << ", gamma_n = " << scene.contact.gamma_n
       << " at impact speeds up to " << e.impact_speed << " (" << normal_law_name(e.law) << " contact time "
       << e.contact_time << "); use run.dt <= " << e.stable_dt << " (advised " << e.advised_dt
       << ", or run.dt = \"auto\"), set run.max_speed if the speeds are lower, "
       << "or run.force_dt = true to run it anyway";
    throw InputError(os.str());
  }
}

}  // namespace kdem
