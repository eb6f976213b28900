// `kdem accuracy`: a work-precision study of kdem's integrator on single contacts
// (against kdem::reference), an elastic dense scene (energy) and a small hopper (flow
// rate), over a ladder of timesteps, with the wall time of each run (docs/accuracy.md).
#pragma once

#include <string>
#include <vector>

#include "kdem/io.hpp"
#include "kdem/scene.hpp"
#include "kdem/types.hpp"

namespace kdem {

// ---------------------------------------------------------------------------
// Single contacts run with the real Engine (d = 1, m = 1 spheres).
// ---------------------------------------------------------------------------
struct EngineCollision {
  double restitution = 0;     // relative separation speed after / impact speed
  double duration = 0;        // contact time, onset and end located by linear interpolation of the gap
  double duration_steps = 0;  // (number of steps after which the pair overlaps) * dt
  double peak = 0;            // largest overlap, parabola through the three largest step samples
  double peak_sampled = 0;    // largest overlap seen at the step positions
  double mass1 = 0, mass2 = 0;
  double wall_seconds = 0;  // setup and steps only (not the host-side observation)
};

// Head-on collision of two spheres at relative speed v; the contact starts 0.37 of
// a step after t = 0, so its onset is not aligned with a step.
EngineCollision engine_collision(const ContactParams& contact, double v, double dt,
                                 Precision precision = Precision::Double);

struct EngineWallImpact {
  double vn = 0, vx = 0, wz = 0;  // rebound normal speed, tangential velocity, spin
  double duration = 0;            // as EngineCollision::duration
  double duration_steps = 0;
  double mass = 0, radius = 0;
  double out_of_plane = 0;  // largest |v_z|, |w_x|, |w_y| seen (0 for a correct engine)
  double wall_seconds = 0;
};

// Sphere hitting the plane y = 0 with velocity (vx, -vn, 0) and spin (0, 0, wz).
EngineWallImpact engine_wall_impact(const ContactParams& contact, double vn, double vx, double wz, double dt,
                                    Precision precision = Precision::Double);

// Sum (m v^2 + I w^2) / 2 + Hertz potentials (2/5) kn sqrt(R*) delta^(5/2) of every
// pair and of each particle with the nearer plane of the box bounds along each axis
// (the elastic, frictionless energy of a gas in a closed box of walls).
double elastic_energy(const HostParticles& p, double kn, const double box_lo[3], const double box_hi[3]);

// ---------------------------------------------------------------------------
// The study
// ---------------------------------------------------------------------------
struct AccuracyConfig {
  std::vector<std::string> cases{"collision", "wall_impact", "energy", "hopper"};
  std::vector<Precision> precisions{Precision::Double, Precision::Mixed};      // every case runs at each
  std::vector<double> dt_fractions{0.2, 0.1, 0.05, 0.02, 0.01, 0.005, 0.002};  // of each case's Hertz t_c
  std::vector<double> dts;                // absolute; replace dt_fractions
  std::vector<double> speeds{1.0, 10.0};  // impact speeds (d/tau)
  double wall_mu = 0.3;
  double wall_tangential_ratio = 1.0;  // v_t / v_n of the oblique impact
  int reference_steps = 200000;        // RK4 steps per Hertz contact time
  int energy_particles = 300;
  double energy_spacing = 1.02;  // lattice spacing (diameters) of the dense elastic scene
  double energy_speed = 1.0;     // rms speed of its random velocities
  double energy_time = 1.0;      // simulated duration (tau)
  int energy_samples = 200;      // energy evaluations over the run
  std::vector<double> hopper_dts{4e-4, 2e-4, 1e-4};
  double target_error = 1e-2;  // for the recommended dt
  double fit_floor = 1e-12;    // errors at or below this are round-off: left out of the order fits
  Scene scene;                 // [contact], [run].seed, [output].dir and the hopper case's base scene
};

// The accuracy file: the embedded default (scenes/accuracy-default.toml), then the
// keys of `path` (if not empty), then the overrides. Throws InputError naming the key.
AccuracyConfig load_accuracy(const std::string& path, const std::vector<std::string>& overrides);

struct AccuracyRow {
  std::string case_name, precision, metric;
  double dt = 0, error = 0, wall_seconds = 0;
  double dt_over_tc = 0;  // dt / Hertz contact time of the case (0 for the hopper)
};

struct AccuracyOrder {
  std::string case_name, precision, metric;
  double order = 0;       // least-squares slope of log(error) vs log(dt); NaN if < 2 points
  int points = 0;         // ladder points above fit_floor
  double order_fine = 0;  // the same over the (up to) three finest of them: the asymptotic order
};

struct AccuracyReport {
  std::vector<AccuracyRow> rows;
  std::vector<AccuracyOrder> orders;
  struct ContactTime {
    std::string case_name;
    double speed, tc;  // impact speed and its undamped Hertz contact time
  };
  std::vector<ContactTime> contact_times;
  // Per precision: the largest ladder dt meeting target_error and what a run
  // there costs; and, with the hopper case, the largest hopper dt whose flow rate
  // is within its own statistical error of the reference, and that run's cost.
  struct Choice {
    std::string precision;
    double fraction = 0;  // of t_c; 0: no ladder point meets target_error
    double dt = 0;        // fraction * t_c at the largest speed
    double speed = 0;
    std::string reason;       // which case/metric limits it
    double cost_seconds = 0;  // wall seconds of the energy case at that fraction (else the contact cases')
    std::string cost_of;      // "energy" or "contact cases"
    double hopper_dt = 0;     // 0: no hopper, or no dt within the noise
    double hopper_error = 0, hopper_stat_err = 0;
    double hopper_cost = 0;  // microseconds of run time per sphere and tau at hopper_dt
  };
  std::vector<Choice> choices;
  // The throughput of each hopper run (its summary.json), for hopper_cost.
  struct HopperRun {
    std::string precision;
    double dt, particle_steps_per_second;
  };
  std::vector<HopperRun> hopper_runs;
  // The recommendation: double, unless another precision meets the target and
  // costs at least 10% less (hopper_cost when the hopper ran: the study's own
  // scene; else cost_seconds). 10% is about the timing noise of one run.
  std::string recommended_precision = "double";
  double recommended_fraction = 0;
  double recommended_dt = 0;
  double recommended_speed = 0;
  std::string recommended_reason;
};

// Runs every case (progress on stderr) and fits the orders.
AccuracyReport compute_accuracy(const AccuracyConfig& config);

// Writes accuracy.csv, accuracy.md and summary.json into config.scene.output.dir
// (atomically, each through a temporary file and a rename).
void write_accuracy_report(const AccuracyConfig& config, const AccuracyReport& report);

// The embedded default accuracy file.
extern const char* const kDefaultAccuracyToml;

}  // namespace kdem
