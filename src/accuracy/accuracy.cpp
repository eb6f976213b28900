// `kdem accuracy`: runs each case with the real Engine over a ladder of timesteps,
// compares with kdem::reference (or, for the hopper, with the finest timestep), times
// the engine and fits the observed order of convergence (docs/accuracy.md).
#include "kdem/accuracy.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <nlohmann/json.hpp>
#include <random>
#include <set>
#include <sstream>
#include <tuple>

#include "kdem/engine.hpp"
#include "kdem/hopper.hpp"
#include "kdem/io.hpp"
#include "kdem/reference.hpp"
#include "kdem/run.hpp"

namespace fs = std::filesystem;

namespace kdem {
namespace {

constexpr double kUnitDensity = 6.0 / kPi;  // m = 1 for d = 1
const double kNaN = std::numeric_limits<double>::quiet_NaN();

using Clock = std::chrono::steady_clock;
double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

// Time at which a gap g (overlap, > 0 in contact) that went from g0 at step n - 1
// to g1 at step n crossed zero, by linear interpolation: the motion is free flight
// (linear) before the contact and the Hertz force vanishes as delta^(3/2) at both
// ends, so this is exact to O(dt^2), unlike counting steps (error up to dt).
double crossing_time(std::int64_t n, double dt, double g0, double g1) {
  return (static_cast<double>(n - 1) + g0 / (g0 - g1)) * dt;
}

// Peak of the parabola through the largest sample and its neighbours: removes the
// O(dt^2) sampling error of reading the maximum at step positions only.
double parabolic_peak(const std::vector<double>& g) {
  const auto k = static_cast<std::size_t>(std::max_element(g.begin(), g.end()) - g.begin());
  if (k == 0 || k + 1 >= g.size()) return g[k];
  const double a = g[k - 1], b = g[k], c = g[k + 1];
  const double curvature = a - 2.0 * b + c;
  return curvature < 0.0 ? b - (c - a) * (c - a) / (8.0 * curvature) : b;
}

// Tracks the contact gap through a run: onset and end (interpolated), step count
// inside the contact, and the samples for the peak.
struct ContactTrack {
  double dt;
  double previous;  // gap at the previous step
  bool inclusive;   // the engine's contact test: wall delta >= 0, pair delta > 0
  std::vector<double> samples;
  std::int64_t inside = 0, after = 0;
  double t_on = 0, t_off = 0;

  ContactTrack(double dt_, double initial, bool inclusive_)
      : dt(dt_), previous(initial), inclusive(inclusive_) {
    samples.push_back(initial);
  }
  void observe(std::int64_t n, double g) {
    const bool touching = inclusive ? g >= 0.0 : g > 0.0;
    if (touching) {
      if (inside == 0) t_on = crossing_time(n, dt, previous, g);
      ++inside;
    } else if (inside > 0) {
      if (after == 0) t_off = crossing_time(n, dt, previous, g);
      ++after;  // two steps after separation the velocities no longer change
    }
    samples.push_back(g);
    previous = g;
  }
  bool done() const { return after >= 3; }
};

// Builds the engine and steps it until the tracked contact has ended; `gap` reads
// a snapshot (and records what else it needs) and returns the contact gap. Only the
// engine is timed, not the host-side observation. Returns the wall seconds.
template <class Gap>
double run_contact(const EngineOptions& o, const HostParticles& p, ContactTrack& track, Gap gap) {
  auto t0 = Clock::now();
  Engine e(o, p, {});
  e.setup();
  double wall = seconds_since(t0);
  for (std::int64_t n = 1; n < 10000000 && !track.done(); ++n) {
    t0 = Clock::now();
    e.step();
    wall += seconds_since(t0);
    track.observe(n, gap(e.snapshot(0)));
  }
  return wall;
}

}  // namespace

EngineCollision engine_collision(const ContactParams& contact, double v, double dt, Precision precision) {
  const double gap = 0.37 * v * dt;
  HostParticles p;
  p.push(1, 1, 1.0, kUnitDensity, {-0.5 - 0.5 * gap, 0.0, 0.0});
  p.push(2, 1, 1.0, kUnitDensity, {0.5 + 0.5 * gap, 0.0, 0.0});
  p.v[0] = {0.5 * v, 0.0, 0.0};
  p.v[1] = {-0.5 * v, 0.0, 0.0};
  p.box_lo = {-5, -5, -5};
  p.box_hi = {5, 5, 5};
  EngineOptions o;
  o.dt = dt;
  o.skin = 0.2;
  o.contact = contact;
  o.precision = precision;
  EngineCollision out;
  out.mass1 = p.mass[0];
  out.mass2 = p.mass[1];
  ContactTrack track(dt, -gap, false);
  out.wall_seconds = run_contact(o, p, track, [&](const HostParticles& s) {
    const int a = s.id[0] == 1 ? 0 : 1, b = 1 - a;
    double r2 = 0.0;
    for (int c = 0; c < 3; ++c) r2 += (s.x[a][c] - s.x[b][c]) * (s.x[a][c] - s.x[b][c]);
    out.restitution = (s.v[b][0] - s.v[a][0]) / v;
    return s.radius[a] + s.radius[b] - std::sqrt(r2);
  });
  out.duration = track.t_off - track.t_on;
  out.duration_steps = static_cast<double>(track.inside) * dt;
  out.peak_sampled = *std::max_element(track.samples.begin(), track.samples.end());
  out.peak = parabolic_peak(track.samples);
  return out;
}

EngineWallImpact engine_wall_impact(const ContactParams& contact, double vn, double vx, double wz, double dt,
                                    Precision precision) {
  HostParticles p;
  const double gap = 0.37 * vn * dt;  // contact starts inside the first step
  p.push(1, 1, 1.0, kUnitDensity, {0.0, 0.5 + gap, 0.0});
  p.v[0] = {vx, -vn, 0.0};
  p.omega[0] = {0.0, 0.0, wz};
  p.box_lo = {-5, -5, -5};
  p.box_hi = {5, 5, 5};
  EngineOptions o;
  o.dt = dt;
  o.contact = contact;
  o.precision = precision;
  o.walls.count = 1;
  o.walls.wall[0].axis = 1;
  o.walls.wall[0].has_lo = true;
  o.walls.wall[0].lo = 0.0;
  o.walls.wall[0].contact = contact;
  EngineWallImpact out;
  out.mass = p.mass[0];
  out.radius = p.radius[0];
  ContactTrack track(dt, -gap, true);
  out.wall_seconds = run_contact(o, p, track, [&](const HostParticles& s) {
    out.vn = s.v[0][1];
    out.vx = s.v[0][0];
    out.wz = s.omega[0][2];
    out.out_of_plane =
        std::max({out.out_of_plane, std::abs(s.v[0][2]), std::abs(s.omega[0][0]), std::abs(s.omega[0][1])});
    return s.radius[0] - s.x[0][1];
  });
  out.duration = track.t_off - track.t_on;
  out.duration_steps = static_cast<double>(track.inside) * dt;
  return out;
}

double elastic_energy(const HostParticles& s, double kn, const double box_lo[3], const double box_hi[3]) {
  double e = 0.0;
  const int n = static_cast<int>(s.size());
  for (int i = 0; i < n; ++i) {
    const double m = s.mass[i], R = s.radius[i], inertia = 0.4 * m * R * R;
    for (int c = 0; c < 3; ++c)
      e += 0.5 * m * s.v[i][c] * s.v[i][c] + 0.5 * inertia * s.omega[i][c] * s.omega[i][c];
    for (int c = 0; c < 3; ++c) {
      // Only the nearer plane of each pair acts (as the engine's wall_offset).
      const double dist = std::min(s.x[i][c] - box_lo[c], box_hi[c] - s.x[i][c]);
      if (dist < R) e += 0.4 * kn * std::sqrt(R) * std::pow(R - dist, 2.5);
    }
    for (int j = i + 1; j < n; ++j) {
      double r2 = 0.0;
      for (int c = 0; c < 3; ++c) r2 += (s.x[i][c] - s.x[j][c]) * (s.x[i][c] - s.x[j][c]);
      const double radsum = R + s.radius[j];
      if (r2 >= radsum * radsum) continue;
      const double delta = radsum - std::sqrt(r2);
      e += 0.4 * kn * std::sqrt(R * s.radius[j] / radsum) * std::pow(delta, 2.5);
    }
  }
  return e;
}

// ---------------------------------------------------------------------------
// The cases
// ---------------------------------------------------------------------------
namespace {

double relative_error(double value, double reference) {
  return std::abs(value - reference) / std::abs(reference);
}

struct Study {
  const AccuracyConfig& config;
  AccuracyReport& report;

  std::vector<double> ladder(double tc) const {
    if (!config.dts.empty()) return config.dts;
    std::vector<double> out;
    for (double f : config.dt_fractions) out.push_back(f * tc);
    return out;
  }
  Precision precision = Precision::Double;  // of the case being run
  bool first_precision = true;              // contact times are listed once, not per precision

  void note_contact_time(const AccuracyReport::ContactTime& t) {
    if (first_precision) report.contact_times.push_back(t);
  }

  void add(const std::string& case_name, double dt, double tc, const std::string& metric, double error,
           double wall) {
    report.rows.push_back(
        AccuracyRow{case_name, precision_name(precision), metric, dt, error, wall, tc > 0 ? dt / tc : 0.0});
  }
  void progress(const std::string& case_name, double dt, double wall) const {
    std::fprintf(stderr, "[accuracy] %-22s %-6s dt %-10.4g %.3f s\n", case_name.c_str(),
                 precision_name(precision), dt, wall);
  }

  void collision(double v) {
    const std::string name = "collision_v" + format_g(v);
    const ContactParams& c = config.scene.contact;
    const double tc = reference::hertz_contact_time(c.kn, 0.5, 0.25, v);
    note_contact_time({name, v, tc});
    bool have_reference = false;
    reference::Collision ref{};
    for (double dt : ladder(tc)) {
      EngineCollision k;
      try {
        k = engine_collision(c, v, dt, precision);
      } catch (const SimulationError& e) {
        std::fprintf(stderr, "[accuracy] %s dt %g failed: %s\n", name.c_str(), dt, e.what());
        for (const char* m : {"restitution", "contact_duration", "peak_overlap"})
          add(name, dt, tc, m, kNaN, kNaN);
        continue;
      }
      if (!have_reference) {  // against the engine's own masses (1 to rounding)
        ref = reference::binary_collision({c.kn, c.gamma_n, k.mass1 * k.mass2 / (k.mass1 + k.mass2), 0.25}, v,
                                          config.reference_steps);
        have_reference = true;
      }
      add(name, dt, tc, "restitution", relative_error(k.restitution, ref.restitution), k.wall_seconds);
      add(name, dt, tc, "contact_duration", relative_error(k.duration, ref.duration), k.wall_seconds);
      add(name, dt, tc, "peak_overlap", relative_error(k.peak, ref.peak), k.wall_seconds);
      progress(name, dt, k.wall_seconds);
    }
  }

  void wall_impact(double v) {
    const std::string name = "wall_impact_v" + format_g(v);
    ContactParams c = config.scene.contact;
    c.mu = config.wall_mu;
    const double tc = reference::hertz_contact_time(c.kn, 1.0, 0.5, v);
    note_contact_time({name, v, tc});
    const double vx = config.wall_tangential_ratio * v;
    bool have_reference = false;
    reference::WallImpact ref{};
    for (double dt : ladder(tc)) {
      EngineWallImpact k;
      try {
        k = engine_wall_impact(c, v, vx, 0.0, dt, precision);
      } catch (const SimulationError& e) {
        std::fprintf(stderr, "[accuracy] %s dt %g failed: %s\n", name.c_str(), dt, e.what());
        for (const char* m : {"rebound_tangential_velocity", "rebound_normal_velocity", "rebound_spin"})
          add(name, dt, tc, m, kNaN, kNaN);
        continue;
      }
      if (!have_reference) {
        ref = reference::wall_impact({k.mass, k.radius, c.kn, c.kt, c.gamma_n, c.mu}, v, vx, 0.0,
                                     config.reference_steps);
        have_reference = true;
      }
      // With no tangential velocity there is no tangential motion: report 0, not 0/0.
      auto rel_or_abs = [](double value, double r) {
        return r != 0.0 ? relative_error(value, r) : std::abs(value);
      };
      add(name, dt, tc, "rebound_tangential_velocity", rel_or_abs(k.vx, ref.vx), k.wall_seconds);
      add(name, dt, tc, "rebound_normal_velocity", relative_error(k.vn, ref.vn), k.wall_seconds);
      add(name, dt, tc, "rebound_spin", rel_or_abs(k.wz, ref.wz), k.wall_seconds);
      progress(name, dt, k.wall_seconds);
    }
  }

  // A few hundred polydisperse spheres (d in [0.9, 1]) on a cubic lattice filling a
  // closed box of walls, with Gaussian velocities: many simultaneous contacts, and
  // every contact elastic and frictionless, so E = kinetic + Hertz potential is
  // conserved by the exact dynamics. No gravity: with it, E would need the potential
  // energy of the height too, and a constant force is integrated exactly by velocity
  // Verlet anyway, so it would only dilute the relative error.
  HostParticles dense_scene() const {
    const int side =
        static_cast<int>(std::ceil(std::cbrt(static_cast<double>(config.energy_particles)) - 1e-9));
    const double a = config.energy_spacing, box = side * a;
    std::mt19937_64 rng(config.scene.run.seed);
    std::uniform_real_distribution<double> u(0.0, 1.0);
    std::normal_distribution<double> g(0.0, config.energy_speed / std::sqrt(3.0));
    HostParticles p;
    for (int i = 0, id = 1; i < side; ++i)
      for (int j = 0; j < side; ++j)
        for (int k = 0; k < side && id <= config.energy_particles; ++k, ++id) {
          p.push(id, 1, 0.9 + 0.1 * u(rng), kUnitDensity, {(i + 0.5) * a, (j + 0.5) * a, (k + 0.5) * a});
          p.v.back() = {g(rng), g(rng), g(rng)};
        }
    p.box_lo = {0, 0, 0};
    p.box_hi = {box, box, box};
    return p;
  }

  void energy() {
    const std::string name = "energy";
    ContactParams c = config.scene.contact;
    c.gamma_n = 0.0;
    c.gamma_t = 0.0;
    c.mu = 0.0;
    // Pairs meet at about the rms speed: its Hertz time sets the ladder.
    const double tc = reference::hertz_contact_time(c.kn, 0.5, 0.25, config.energy_speed);
    note_contact_time({name, config.energy_speed, tc});
    const HostParticles p0 = dense_scene();
    const double lo[3] = {p0.box_lo[0], p0.box_lo[1], p0.box_lo[2]};
    const double hi[3] = {p0.box_hi[0], p0.box_hi[1], p0.box_hi[2]};
    const double e0 = elastic_energy(p0, c.kn, lo, hi);
    for (double dt : ladder(tc)) {
      EngineOptions o;
      o.dt = dt;
      o.contact = c;
      o.precision = precision;
      o.walls.count = 3;
      for (int a = 0; a < 3; ++a) {
        WallParams& w = o.walls.wall[a];
        w.axis = a;
        w.has_lo = w.has_hi = true;
        w.lo = lo[a];
        w.hi = hi[a];
        w.contact = c;
      }
      const auto steps = static_cast<std::int64_t>(std::ceil(config.energy_time / dt - 1e-9));
      const std::int64_t every = std::max<std::int64_t>(1, steps / config.energy_samples);
      double wall = 0.0, worst = 0.0;
      try {
        auto t0 = Clock::now();
        Engine e(o, p0, {});
        e.setup();
        wall += seconds_since(t0);
        for (std::int64_t n = 1; n <= steps; ++n) {
          t0 = Clock::now();
          e.step();
          wall += seconds_since(t0);
          if (n % every == 0 || n == steps)
            worst = std::max(worst, std::abs(elastic_energy(e.snapshot(0), c.kn, lo, hi) - e0) / e0);
        }
      } catch (const SimulationError& err) {
        std::fprintf(stderr, "[accuracy] %s dt %g failed: %s\n", name.c_str(), dt, err.what());
        worst = wall = kNaN;
      }
      add(name, dt, tc, "energy_drift", worst, wall);
      progress(name, dt, wall);
    }
  }

  // The hopper's flow rate at each dt against the finest one in double (a mixed
  // run's difference then includes its precision's error); the fit's own standard
  // error beside it shows how much of the difference is noise (the runs at
  // different dt start from the same fill but follow different trajectories).
  double hopper_reference = kNaN;  // W at the finest dt in double, once run

  void hopper() {
    const fs::path out = fs::path(config.scene.output.dir) / "hopper";
    std::vector<double> dts = config.hopper_dts;
    std::sort(dts.begin(), dts.end());
    struct Point {
      double dt, w, err, wall, rate;
    };
    std::vector<Point> pts;
    for (double dt : dts) {
      Scene s = config.scene;
      s.run.dt = dt;
      s.run.dt_auto = false;
      s.run.time = 0.0;
      s.run.precision = precision;
      const std::string suffix =
          precision == Precision::Double ? "" : std::string("-") + precision_name(precision);
      s.output.dir = (out / ("dt-" + format_g(dt) + suffix)).string();
      s.output.checkpoint_every = 0;
      Point pt{dt, kNaN, kNaN, kNaN, kNaN};
      try {
        if (run_hopper(s, false) == 130)  // a stop signal: the ladder ends, it does not record a failure
          throw Interrupted("kdem accuracy stopped by a signal during the hopper run at dt " + format_g(dt) +
                            " (" + s.output.dir + "); the rungs before it are in their folders");
        std::ifstream in(fs::path(s.output.dir) / "summary.json");
        const nlohmann::json j = nlohmann::json::parse(in);
        auto num = [&](const char* key) { return j.at(key).is_number() ? j.at(key).get<double>() : kNaN; };
        pt = Point{dt, num("flow_rate"), num("flow_rate_err"), num("wall_seconds"),
                   num("particle_steps_per_second")};
      } catch (const SimulationError& e) {
        std::fprintf(stderr, "[accuracy] hopper dt %g failed: %s\n", dt, e.what());
      }
      progress("hopper", dt, pt.wall);
      pts.push_back(pt);
    }
    if (precision == Precision::Double) hopper_reference = pts.front().w;
    const double finest = std::isfinite(hopper_reference) ? hopper_reference : pts.front().w;
    for (const Point& pt : pts) {
      add("hopper", pt.dt, 0.0, "flow_rate", relative_error(pt.w, finest), pt.wall);
      add("hopper", pt.dt, 0.0, "flow_rate_stat_err", std::abs(pt.err / pt.w), pt.wall);
      report.hopper_runs.push_back({precision_name(precision), pt.dt, pt.rate});
    }
  }
};

bool has_case(const AccuracyConfig& c, const char* name) {
  return std::find(c.cases.begin(), c.cases.end(), name) != c.cases.end();
}

// Least-squares slope of log(error) against log(dt) through points (log dt, log err).
double log_log_slope(const std::vector<std::pair<double, double>>& pts) {
  if (pts.size() < 2) return kNaN;
  Eigen::MatrixXd a(pts.size(), 2);
  Eigen::VectorXd b(pts.size());
  for (std::size_t i = 0; i < pts.size(); ++i) {
    a(static_cast<Eigen::Index>(i), 0) = pts[i].first;
    a(static_cast<Eigen::Index>(i), 1) = 1.0;
    b(static_cast<Eigen::Index>(i)) = pts[i].second;
  }
  return a.colPivHouseholderQr().solve(b)(0);
}

// The order over the ladder points above the round-off floor (a converged error no
// longer falls with dt), and over the three finest of them: coarse points can be
// pre-asymptotic (the wall impact's stick/slip switch), which the first mixes in.
AccuracyOrder fit_order(const std::string& case_name, const std::string& metric,
                        std::vector<const AccuracyRow*> rows, double floor) {
  std::sort(rows.begin(), rows.end(),
            [](const AccuracyRow* x, const AccuracyRow* y) { return x->dt < y->dt; });
  std::vector<std::pair<double, double>> pts;
  for (const AccuracyRow* r : rows)
    if (std::isfinite(r->error) && r->error > floor) pts.emplace_back(std::log(r->dt), std::log(r->error));
  const std::vector<std::pair<double, double>> fine(pts.begin(),
                                                    pts.begin() + std::min<std::size_t>(3, pts.size()));
  return AccuracyOrder{case_name,          "", metric, log_log_slope(pts), static_cast<int>(pts.size()),
                       log_log_slope(fine)};
}

}  // namespace

namespace {

// The largest ladder fraction of t_c at which every contact metric (and the
// energy drift) of one precision is within target_error, at that dt and at every
// smaller one, applied to the shortest contact time of the study (the fastest
// pair impact); its cost is one run of each contact case at that fraction.
using SeriesKey = std::tuple<std::string, std::string, std::string>;  // case, precision, metric

AccuracyReport::Choice choose_dt(const AccuracyConfig& config, const AccuracyReport& report,
                                 const std::vector<SeriesKey>& series,
                                 std::map<SeriesKey, std::vector<const AccuracyRow*>>& by_series,
                                 const std::string& precision) {
  AccuracyReport::Choice choice;
  choice.precision = precision;
  double fraction = std::numeric_limits<double>::infinity();
  for (const auto& key : series) {
    if (std::get<0>(key) == "hopper" || std::get<1>(key) != precision) continue;
    std::vector<const AccuracyRow*> rows = by_series[key];
    std::sort(rows.begin(), rows.end(),
              [](const AccuracyRow* x, const AccuracyRow* y) { return x->dt < y->dt; });
    double ok = 0.0;
    for (const AccuracyRow* r : rows) {
      if (!(std::isfinite(r->error) && r->error <= config.target_error)) break;
      ok = r->dt_over_tc;
    }
    if (ok < fraction) {
      fraction = ok;
      choice.reason = std::get<0>(key) + " " + std::get<2>(key);
    }
  }
  if (!std::isfinite(fraction) || fraction <= 0) return choice;
  choice.fraction = fraction;
  double tc_min = std::numeric_limits<double>::infinity();
  for (const auto& t : report.contact_times)
    if (t.tc < tc_min) {
      tc_min = t.tc;
      choice.speed = t.speed;
    }
  choice.dt = fraction * tc_min;
  // The dense energy scene (hundreds of spheres) times throughput; the two-sphere
  // cases' seconds are mostly thread start-up, so they count only without it.
  std::set<std::string> costed;  // one run per case (its metrics share it)
  double contact_seconds = 0.0;
  for (const AccuracyRow& r : report.rows)
    if (r.precision == precision && r.case_name != "hopper" && r.dt_over_tc == fraction &&
        costed.insert(r.case_name).second) {
      contact_seconds += r.wall_seconds;
      if (r.case_name == "energy") choice.cost_seconds = r.wall_seconds;
    }
  choice.cost_of = costed.count("energy") ? "energy" : "contact cases";
  if (!costed.count("energy")) choice.cost_seconds = contact_seconds;
  return choice;
}

// The largest hopper dt of one precision at which the flow rate, and that at every
// smaller dt, is within its own statistical error of the reference.
void choose_hopper_dt(const AccuracyReport& report, AccuracyReport::Choice& choice) {
  std::map<double, std::pair<double, double>> by_dt;  // dt -> (error, stat_err)
  for (const AccuracyRow& r : report.rows)
    if (r.case_name == "hopper" && r.precision == choice.precision)
      (r.metric == "flow_rate" ? by_dt[r.dt].first : by_dt[r.dt].second) = r.error;
  // Run time per sphere and simulated tau, 1 / (dt x throughput): independent of
  // how long each drain happened to last.
  std::map<double, double> cost;
  for (const auto& h : report.hopper_runs)
    if (h.precision == choice.precision) cost[h.dt] = 1e6 / (h.dt * h.particle_steps_per_second);
  for (const auto& [dt, e] : by_dt) {  // ascending dt
    if (!(std::isfinite(e.first) && std::isfinite(e.second) && e.first <= e.second)) break;
    choice.hopper_dt = dt;
    choice.hopper_error = e.first;
    choice.hopper_stat_err = e.second;
    choice.hopper_cost = cost.count(dt) ? cost[dt] : kNaN;
  }
}

}  // namespace

AccuracyReport compute_accuracy(const AccuracyConfig& config) {
  AccuracyReport report;
  Study study{config, report};
  // The first engine of a process pays for first-touch allocations and thread
  // start-up: run one short collision before timing anything.
  engine_collision(config.scene.contact, 1.0, 1e-3);
  for (const std::string& name : config.cases) {
    for (Precision precision : config.precisions) {
      study.precision = precision;
      study.first_precision = precision == config.precisions.front();
      if (name == "collision")
        for (double v : config.speeds) study.collision(v);
      if (name == "wall_impact")
        for (double v : config.speeds) study.wall_impact(v);
      if (name == "energy") study.energy();
      if (name == "hopper") study.hopper();
    }
  }

  // Orders, per case, precision and metric, in the order the rows came.
  std::vector<SeriesKey> series;
  std::map<SeriesKey, std::vector<const AccuracyRow*>> by_series;
  for (const AccuracyRow& r : report.rows) {
    const SeriesKey key{r.case_name, r.precision, r.metric};
    if (!by_series.count(key)) series.push_back(key);
    by_series[key].push_back(&r);
  }
  for (const auto& key : series) {
    if (std::get<2>(key) == "flow_rate_stat_err") continue;  // a noise level, not an error in dt
    AccuracyOrder o = fit_order(std::get<0>(key), std::get<2>(key), by_series[key], config.fit_floor);
    o.precision = std::get<1>(key);
    report.orders.push_back(o);
  }

  // One choice per precision; the recommendation is the cheapest that meets the target.
  const bool hopper = has_case(config, "hopper");
  for (Precision precision : config.precisions) {
    report.choices.push_back(choose_dt(config, report, series, by_series, precision_name(precision)));
    if (hopper) choose_hopper_dt(report, report.choices.back());
  }
  auto cost = [&](const AccuracyReport::Choice& c) { return hopper ? c.hopper_cost : c.cost_seconds; };
  auto meets = [&](const AccuracyReport::Choice& c) {
    return c.fraction > 0 && (!hopper || (c.hopper_dt > 0 && std::isfinite(c.hopper_cost)));
  };
  const AccuracyReport::Choice* best = &report.choices.front();  // double, when it ran
  for (const auto& c : report.choices)
    if (meets(c) && (!meets(*best) || cost(c) < 0.9 * cost(*best))) best = &c;
  report.recommended_precision = best->precision;
  report.recommended_fraction = best->fraction;
  report.recommended_dt = best->dt;
  report.recommended_speed = best->speed;
  report.recommended_reason = best->reason;
  return report;
}

// ---------------------------------------------------------------------------
// Output
// ---------------------------------------------------------------------------
namespace {

std::string num(double v, const char* fmt = "%.6g") {
  if (!std::isfinite(v)) return "nan";
  char buf[64];
  std::snprintf(buf, sizeof buf, fmt, v);
  return buf;
}

nlohmann::json json_num(double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); }

// accuracy.csv: one row per case, precision, dt and metric.
void write_accuracy_csv(const fs::path& out, const AccuracyReport& report) {
  std::ostringstream csv;
  csv << "case,precision,dt,metric,error,wall_seconds\n";
  for (const AccuracyRow& r : report.rows)
    csv << r.case_name << ',' << r.precision << ',' << num(r.dt, "%.10g") << ',' << r.metric << ','
        << num(r.error, "%.10g") << ',' << num(r.wall_seconds, "%.6g") << '\n';
  write_file_atomic((out / "accuracy.csv").string(), csv.str());
}

// accuracy.md: the contact law, the table, the orders and the recommended dt.
void write_accuracy_md(const fs::path& out, const AccuracyConfig& config, const AccuracyReport& report) {
  const ContactParams& c = config.scene.contact;
  std::ostringstream md;
  md << "# kdem accuracy report\n\n"
     << "Contact law: kn = " << num(c.kn) << ", kt = " << num(c.kt) << ", gamma_n = " << num(c.gamma_n)
     << ", gamma_t = " << num(c.gamma_t) << ", pair mu = " << num(c.mu)
     << ", wall mu = " << num(config.wall_mu) << "; spheres d = 1, m = 1. Precisions (run.precision):";
  for (Precision p : config.precisions) md << " " << precision_name(p);
  md << " (mixed: float contact geometry and forces, double state and sums). "
     << "Integrator: velocity Verlet (LAMMPS nve/sphere order).\n\n"
     << "Hertz contact times t_c:";
  for (const auto& t : report.contact_times)
    md << " " << t.case_name << " " << num(t.tc, "%.5g") << (&t == &report.contact_times.back() ? "." : ";");
  md << "\n\n| case | precision | dt | dt/t_c | metric | error | wall_seconds |\n"
     << "|---|---|---|---|---|---|---|\n";
  for (const AccuracyRow& r : report.rows)
    md << "| " << r.case_name << " | " << r.precision << " | " << num(r.dt, "%.4g") << " | "
       << (r.dt_over_tc > 0 ? num(r.dt_over_tc, "%.3g") : "-") << " | " << r.metric << " | "
       << num(r.error, "%.3e") << " | " << num(r.wall_seconds, "%.4g") << " |\n";
  md << "\nObserved order of convergence (least-squares slope of log error against log dt over the "
        "points with error above "
     << num(config.fit_floor, "%.0e")
     << "; `finest 3`: over the three finest of them, the asymptotic order):\n\n"
        "| case | precision | metric | order | points | order, finest 3 |\n|---|---|---|---|---|---|\n";
  auto order_text = [](double o) { return std::isfinite(o) ? num(o, "%.2f") : std::string("-"); };
  for (const AccuracyOrder& o : report.orders)
    md << "| " << o.case_name << " | " << o.precision << " | " << o.metric << " | " << order_text(o.order)
       << " | " << o.points << " | " << order_text(o.order_fine) << " |\n";
  md << "\n";
  if (has_case(config, "hopper"))
    md << "Hopper: `flow_rate` is |W(dt) - W(dt_finest)| / W(dt_finest), against the finest dt in double "
          "for every precision; `flow_rate_stat_err` beside it is the relative standard error of W from its "
          "fit. A difference below about twice that is noise, not a timestep or precision error, and the "
          "hopper's order is not meaningful then.\n\n";
  md << "Per precision, the largest ladder dt at which every contact metric and the energy drift are within "
     << num(config.target_error, "%.3g")
     << ", and the wall seconds of the run there (the energy case's, else the contact cases'); with the "
        "hopper, the largest hopper dt whose flow-rate difference is within its statistical error (there and "
        "at every smaller dt), and that run's cost in microseconds per sphere and tau:\n\n"
        "| precision | dt/t_c | dt | limited by | cost (s) | hopper dt | hopper dW/W | stat err | hopper "
        "cost "
        "(us per sphere-tau) |\n|---|---|---|---|---|---|---|---|---|\n";
  auto or_dash = [](bool ok, double v, const char* fmt) { return ok ? num(v, fmt) : std::string("-"); };
  for (const auto& ch : report.choices) {
    const bool ok = ch.fraction > 0, hop = ch.hopper_dt > 0;
    md << "| " << ch.precision << " | " << or_dash(ok, ch.fraction, "%.3g") << " | "
       << or_dash(ok, ch.dt, "%.3g") << " | " << ch.reason << " | "
       << (ok ? num(ch.cost_seconds, "%.4g") + " (" + ch.cost_of + ")" : std::string("-")) << " | "
       << or_dash(hop, ch.hopper_dt, "%.3g") << " | " << or_dash(hop, ch.hopper_error, "%.3g") << " | "
       << or_dash(hop, ch.hopper_stat_err, "%.3g") << " | " << or_dash(hop, ch.hopper_cost, "%.4g") << " |\n";
  }
  md << "\n";
  if (report.recommended_fraction > 0)
    md << "Recommended: precision " << report.recommended_precision
       << (has_case(config, "hopper")
               ? " (double unless another precision meets the target, keeps the flow rate within its "
                 "noise and costs at least 10% less per sphere-tau)"
               : " (double unless another precision meets the target at 10% less cost)")
       << ", dt " << num(report.recommended_dt, "%.3g") << " = " << num(report.recommended_fraction, "%.3g")
       << " t_c at impact speed " << num(report.recommended_speed, "%.3g")
       << ": the largest ladder dt at which every contact metric and the energy drift are within "
       << num(config.target_error, "%.3g") << " (limited by " << report.recommended_reason << ").\n";
  else
    md << "Recommended: none; at no precision does any of the ladder's timesteps keep every contact metric "
          "within "
       << num(config.target_error, "%.3g") << " (limited by " << report.recommended_reason
       << "); extend the ladder to smaller dt.\n";
  write_file_atomic((out / "accuracy.md").string(), md.str());
}

// summary.json: the same numbers for scripts, with the build that made them.
void write_accuracy_json(const fs::path& out, const AccuracyConfig& config, const AccuracyReport& report) {
  const ContactParams& c = config.scene.contact;
  const RuntimeInfo info = runtime_info();
  nlohmann::json j = {
      {"kdem_version", info.kdem_version}, {"backend", info.backend}, {"kokkos_version", info.kokkos_version},
      {"threads", info.threads},           {"device", info.device},   {"architecture", info.architecture}};
  j["kind"] = "accuracy";
  j["source"] = config.scene.source;
  j["precision"] = nlohmann::json::array();
  for (Precision p : config.precisions) j["precision"].push_back(precision_name(p));
  j["cases"] = config.cases;
  j["contact"] = {{"kn", c.kn},           {"kt", c.kt}, {"gamma_n", c.gamma_n},
                  {"gamma_t", c.gamma_t}, {"mu", c.mu}, {"wall_mu", config.wall_mu}};
  for (const auto& t : report.contact_times) j["contact_times"][t.case_name] = t.tc;
  j["rows"] = nlohmann::json::array();
  for (const AccuracyRow& r : report.rows)
    j["rows"].push_back({{"case", r.case_name},
                         {"precision", r.precision},
                         {"dt", r.dt},
                         {"dt_over_tc", json_num(r.dt_over_tc > 0 ? r.dt_over_tc : kNaN)},
                         {"metric", r.metric},
                         {"error", json_num(r.error)},
                         {"wall_seconds", json_num(r.wall_seconds)}});
  j["orders"] = nlohmann::json::array();
  for (const AccuracyOrder& o : report.orders)
    j["orders"].push_back({{"case", o.case_name},
                           {"precision", o.precision},
                           {"metric", o.metric},
                           {"order", json_num(o.order)},
                           {"points", o.points},
                           {"order_finest3", json_num(o.order_fine)}});
  j["target_error"] = config.target_error;
  j["choices"] = nlohmann::json::array();
  for (const auto& ch : report.choices)
    j["choices"].push_back(
        {{"precision", ch.precision},
         {"dt_over_tc", json_num(ch.fraction > 0 ? ch.fraction : kNaN)},
         {"dt", json_num(ch.fraction > 0 ? ch.dt : kNaN)},
         {"limited_by", ch.reason},
         {"cost_seconds", json_num(ch.fraction > 0 ? ch.cost_seconds : kNaN)},
         {"cost_of", ch.cost_of},
         {"hopper_dt", json_num(ch.hopper_dt > 0 ? ch.hopper_dt : kNaN)},
         {"hopper_flow_rate_error", json_num(ch.hopper_dt > 0 ? ch.hopper_error : kNaN)},
         {"hopper_flow_rate_stat_err", json_num(ch.hopper_dt > 0 ? ch.hopper_stat_err : kNaN)},
         {"hopper_us_per_sphere_tau", json_num(ch.hopper_dt > 0 ? ch.hopper_cost : kNaN)}});
  j["recommended_precision"] = report.recommended_precision;
  j["recommended_dt"] = json_num(report.recommended_fraction > 0 ? report.recommended_dt : kNaN);
  j["recommended_dt_over_tc"] =
      json_num(report.recommended_fraction > 0 ? report.recommended_fraction : kNaN);
  j["recommended_speed"] = report.recommended_speed;
  j["recommended_limited_by"] = report.recommended_reason;
  write_file_atomic((out / "summary.json").string(), j.dump(2) + "\n");
}

}  // namespace

void write_accuracy_report(const AccuracyConfig& config, const AccuracyReport& report) {
  const fs::path out = config.scene.output.dir;
  std::error_code ec;
  fs::create_directories(out, ec);
  if (ec) throw InputError("output.dir '" + out.string() + "' cannot be created: " + ec.message());
  write_accuracy_csv(out, report);
  write_accuracy_md(out, config, report);
  write_accuracy_json(out, config, report);
}

}  // namespace kdem
