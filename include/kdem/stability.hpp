// Contact-time and timestep-stability estimates for the Hertz and Hooke laws, used
// for run.dt = "auto" and to refuse a dt that cannot resolve the contacts.
#pragma once

#include <string>

#include "kdem/io.hpp"
#include "kdem/scene.hpp"

namespace kdem {

struct TimestepEstimate {
  double impact_speed = 0;                    // the speed the estimate assumes
  double meff = 0, reff = 0;                  // effective mass and radius of the lightest, smallest pair
  ContactLaw law = ContactLaw::HertzHistory;  // the normal law estimated
  double peak_overlap = 0;                    // undamped peak overlap at that speed
  double contact_time = 0;                    // undamped contact time t_c
  double stable_dt = 0;                       // explicit-integration limit (stiffness and damping)
  double advised_dt = 0;                      // dt_fraction * t_c
};

// Hertz law F = K delta^(3/2), K = kn sqrt(R*): delta_max = (5 meff v^2 / 4K)^(2/5),
// t_c = 2.94328 delta_max / v. Stability of velocity Verlet needs dt < 2/omega with
// omega^2 = (3/2) K sqrt(delta_max) / meff (the stiffest linearised contact), and
// dt < 2 / (gamma_n sqrt(delta_max R*)) for the explicit damping term.
// Hooke law F = kn delta - meff gamma_n v: omega = sqrt(kn / meff), t_c = pi / omega,
// delta_max = v / omega; dt < 2 / omega and dt < 2 / gamma_n.
TimestepEstimate estimate_timestep(const ContactParams& c, double meff, double reff, double speed,
                                   double dt_fraction);

// The estimate for a scene: the lightest, smallest spheres, and an impact speed of
// run.max_speed, or else the larger of twice the fastest initial speed and the
// free-fall speed over the particles' extent along gravity (at least 0.1).
TimestepEstimate scene_timestep(const Scene& scene, const HostParticles& particles);

// Resolves run.dt = "auto" and run.time, and refuses (InputError naming run.dt and
// the limit) a dt above the stable limit unless run.force_dt.
void apply_timestep_policy(Scene& scene, const TimestepEstimate& estimate);

}  // namespace kdem
