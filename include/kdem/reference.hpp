// High-accuracy solutions of kdem's own contact law for single contacts, used as
// references by the tests and by `kdem accuracy`: they integrate the same force law
// (docs/physics.md) as an ODE with RK4 at a tiny step and locate the events (peak,
// stick/slip switches, separation) by bisection, independently of the engine.
#pragma once

namespace kdem::reference {

// 2 sqrt(pi) Gamma(7/5) / Gamma(9/10): Hertz contact time t_c = this * delta_max / v.
constexpr double kHertzTimeConstant = 2.9432752;

// Undamped Hertz peak overlap (5 meff v^2 / (4 kn sqrt(R*)))^(2/5) and contact time.
double hertz_peak_overlap(double kn, double meff, double reff, double v);
double hertz_contact_time(double kn, double meff, double reff, double v);

// Head-on binary collision: delta'' = -sqrt(delta R*) (kn delta / meff + gamma_n delta'),
// delta(0) = 0, delta'(0) = v (the impact speed), contact until delta returns to 0.
struct NormalLaw {
  double kn, gamma_n, meff, reff;
  // delta'' for a state; delta <= 0 is free flight (no force), which is exactly
  // the motion after separation, so a step that crosses delta = 0 stays valid.
  double accel(double delta, double rate) const;
};

struct Collision {
  double restitution;  // -delta'(end) / v
  double duration;     // time from delta = 0 to delta = 0
  double peak;         // largest overlap
};

// RK4 with steps_per_hertz_time steps per undamped Hertz contact time; 200000
// converges e, t_c and the peak to < 1e-9 relative (tests/test_collision.cpp).
// Throws std::runtime_error if the contact does not end within 100 Hertz times.
Collision binary_collision(const NormalLaw& law, double v, int steps_per_hertz_time);

// Oblique impact of a sphere on a plane at rest (fix wall/gran hertz/history, gamma_t
// = 0): normal coordinate delta = R - y, tangential velocity v_x, spin w_z, and the
// tangential spring s in stick (s' = u, u = v_x + R w_z the contact-point slip
// velocity) or slip (|s| held at the Coulomb limit mu |Fn| / (P kt)) mode, the
// continuous limit of LAMMPS' "s += u dt, rescale to the Coulomb limit".
struct WallLaw {
  double m, R;  // sphere mass and radius (R* = R, meff = m against a wall)
  double kn, kt, gamma_n, mu;
};

struct WallImpact {
  double vn;  // normal rebound speed (away from the wall)
  double vx;  // tangential velocity after the impact
  double wz;  // spin after the impact
  double duration;
  // Int max(-Fn, 0) dt / m (attractive part of the damped normal force) and
  // Int_{stick} |Fn| dt / m (normal impulse while |F_t| < mu |Fn|): the terms by
  // which the compliant model differs from rigid-body impact theory.
  double attractive = 0.0, stick = 0.0;
};

// Impact with normal speed vn (towards the wall), tangential velocity vx, spin wz.
// Throws std::runtime_error if the contact does not end within 100 Hertz times.
WallImpact wall_impact(const WallLaw& law, double vn, double vx, double wz, int steps_per_hertz_time);

}  // namespace kdem::reference
