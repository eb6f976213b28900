// The study's analysis (host only): each replica's outputs read back, averaged
// per sweep point over the seeds, fitted per series (power law, Beverloo,
// packing, exit-profile collapse) and written as exponents.csv, fits.md,
// study.h5 and study.json, then plotted (docs/study.md, docs/study-fits.md).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "kdem/analysis.hpp"
#include "kdem/errors.hpp"
#include "kdem/fits.hpp"
#include "kdem/h5.hpp"
#include "kdem/io.hpp"
#include "kdem/scripts.hpp"
#include "kdem/seed_errors.hpp"
#include "kdem/study.hpp"
#include "study/run_h5.hpp"
#include "study/study_names.hpp"

namespace fs = std::filesystem;

namespace kdem {

using namespace detail;  // src/study/study_names.hpp

namespace {

struct ReplicaResult {
  const StudyReplica* rep = nullptr;
  bool ok = false;
  std::string status;
  double w = 0, w_err = 0, phi = NAN, phi_std = NAN, wall_seconds = 0, particle_steps_per_second = 0;
  double phi_above = NAN, phi_above_std = NAN, exit_speed = NAN,
         exit_speed_centre = NAN;  // kdem 2026-12-24 on
  double particle_steps = 0;
  std::string end_reason;
  bool clogged = false;
  std::vector<double> exit_x, exit_h, exit_n;
  std::vector<double> field_speed, field_count;
  std::int64_t field_nx = 0, field_ny = 0;
  double field_cell = 0;
  std::vector<double> centre_y, centre_ay, centre_n;
  std::vector<double> centre_ay_lag, centre_n_lag;  // tracked spheres (empty: a kdem before them)
  // Slab stress (when the run measured it): y and sigma_yy contact + kinetic.
  std::vector<double> stress_y, stress_yy;
  double janssen_S = NAN, janssen_lambda = NAN;
};

// A replica's run.h5 (src/hopper/results.cpp writes it), as the analysis reads it.
// A file that is not sound, lacks a dataset or an attribute, or holds arrays whose
// lengths do not match is an InputError naming the file and the dataset.
void read_run_h5(const std::string& path, const std::string& replica, ReplicaResult& r) {
  auto bad = [&](const std::string& what) {  // h5::File's messages name the file
    throw InputError(what + ": replica " + replica +
                     " is recorded done but its run.h5 cannot be used; `kdem study` runs it again");
  };
  try {
    const h5::File f(path, h5::File::Mode::ReadSealed);
    h5::check_schema(f, path, "run.h5", h5::kRunSchema);  // a newer kdem's: stop, never run it again
    r.exit_x = f.read_double("/exit/x");
    r.exit_h = f.read_double("/exit/h");
    r.exit_n = f.read_double("/exit/count");
    r.field_speed = f.read_double("/field/speed");
    r.field_count = f.read_double("/field/count");
    r.field_nx = f.attr_int("/field", "nx");
    r.field_ny = f.attr_int("/field", "ny");
    r.field_cell = f.attr_double("/field", "cell");
    r.centre_y = f.read_double("/centreline/y");
    r.centre_ay = f.read_double("/centreline/ay");
    r.centre_n = f.read_double("/centreline/count");
    if (f.exists("/centreline/ay_lagrangian")) {
      r.centre_ay_lag = f.read_double("/centreline/ay_lagrangian");
      r.centre_n_lag = f.read_double("/centreline/count_lagrangian");
    }
    if (f.exists("/stress/y") && f.attr_int("/stress", "samples") > 0) {
      r.stress_y = f.read_double("/stress/y");
      const auto contact = f.read_double("/stress/contact"), kinetic = f.read_double("/stress/kinetic");
      if (kinetic.size() != contact.size())
        throw std::runtime_error(path + ": /stress/kinetic must have as many values as /stress/contact");
      const std::size_t cols = contact.size() / std::max<std::size_t>(1, r.stress_y.size());
      for (std::size_t k = 0; k < r.stress_y.size() && cols == 9; ++k)
        r.stress_yy.push_back(contact[k * cols + 4] + kinetic[k * cols + 4]);  // yy of xx,xy,xz,yx,yy,...
      if (f.attr_int("/stress", "janssen_converged")) {
        r.janssen_S = f.attr_double("/stress", "janssen_S");
        r.janssen_lambda = f.attr_double("/stress", "janssen_lambda");
      }
    }
  } catch (const InputError&) {
    throw;
  } catch (const std::runtime_error& e) {
    bad(e.what());
  }
  if (r.exit_h.size() != r.exit_x.size() || r.exit_n.size() != r.exit_x.size())
    bad(path + ": /exit/h and /exit/count must have as many values as /exit/x");
  if (r.field_count.size() != r.field_speed.size())
    bad(path + ": /field/count must have as many values as /field/speed");
  if (r.field_nx < 0 || r.field_ny < 0 ||
      (r.field_nx > 0 && r.field_ny > 0 &&
       (r.field_nx > static_cast<std::int64_t>(r.field_speed.size()) ||
        r.field_nx * r.field_ny != static_cast<std::int64_t>(r.field_speed.size()))))
    bad(path + ": /field/speed must hold nx * ny values (attributes nx, ny of /field)");
  if (r.centre_ay.size() != r.centre_y.size() || r.centre_n.size() != r.centre_y.size())
    bad(path + ": /centreline/ay and /centreline/count must have as many values as /centreline/y");
  if (!r.centre_ay_lag.empty() &&
      (r.centre_ay_lag.size() != r.centre_y.size() || r.centre_n_lag.size() != r.centre_y.size()))
    bad(path + ": /centreline/ay_lagrangian and count_lagrangian must have as many values as /centreline/y");
}

ReplicaResult read_replica(const StudyReplica& rep) {
  ReplicaResult r;
  r.rep = &rep;
  const fs::path dir = rep.scene.output.dir;
  try {
    const std::string record = read_text_file((dir / "replica.json").string());
    r.status = record.empty() ? "missing" : nlohmann::json::parse(record).value("status", "missing");
  } catch (const std::exception&) {
    r.status = "unreadable";
  }
  if (r.status != "done") return r;
  const nlohmann::json j = nlohmann::json::parse(read_text_file((dir / "summary.json").string()));
  auto num = [&](const char* key) {
    return j.contains(key) && j[key].is_number() ? j[key].get<double>()
                                                 : std::numeric_limits<double>::quiet_NaN();
  };
  r.w = num("flow_rate");
  r.w_err = num("flow_rate_err");
  r.phi = num("packing_fraction_outlet");
  r.phi_std = num("packing_fraction_outlet_std");
  r.phi_above = num("packing_fraction_above");
  r.phi_above_std = num("packing_fraction_above_std");
  r.exit_speed = num("exit_speed");
  r.exit_speed_centre = num("exit_speed_centre");
  r.wall_seconds = num("wall_seconds");
  r.particle_steps_per_second = num("particle_steps_per_second");
  r.particle_steps = r.wall_seconds * r.particle_steps_per_second;
  r.end_reason = j.value("end_reason", "");
  r.clogged = j.value("clogged", false);
  read_run_h5((dir / "run.h5").string(), rep.name, r);
  r.ok = std::isfinite(r.w);
  return r;
}

// A sweep point: all axes but the seed. A series: all axes but the seed and the opening.
std::string key_without(const StudyReplica& rep, const std::set<std::string>& drop) {
  std::string k;
  for (const auto& [a, v] : rep.settings)
    if (!drop.count(a)) k += a + "=" + v + ";";
  return k;
}

struct Point {
  std::vector<const ReplicaResult*> runs;  // finished replicas of this point
  double opening = 0, mu_wall = 0;
  MeanSem w, phi;
  double w_err = 0, phi_err = 0;                   // the pooled model's errors (Series' w_errors, phi_errors)
  std::vector<double> exit_x, exit_h, exit_h_err;  // count-weighted mean over seeds
  std::vector<double> exit_h_sd;                   // seed-to-seed standard deviation per bin
  std::vector<double> field_speed, field_count;    // count-weighted mean speed, summed counts
  SpeedCurves field_curves;                        // bulk speed and 10% / 50% curves of the mean field
  std::int64_t field_nx = 0, field_ny = 0;
  double field_cell = 0;
  std::vector<double> centre_y, centre_ay;
  std::vector<double> centre_ay_lag;        // count-weighted over the seeds' tracked spheres (empty: none)
  std::vector<double> stress_y, stress_yy;  // seed mean of sigma_yy per slab
  MeanSem janssen_S, janssen_lambda;        // over the seeds whose fit converged
};

void average_flow(Point& p) {
  std::vector<double> ws, phis;
  for (const auto* r : p.runs) {
    ws.push_back(r->w);
    if (std::isfinite(r->phi)) phis.push_back(r->phi);
  }
  p.w = mean_sem(ws);
  if (!phis.empty()) p.phi = mean_sem(phis);
}

// Exit profile: per bin, the count-weighted mean of h and the standard error of
// the per-seed bin means (0 with one seed).
void average_exit_profile(Point& p) {
  p.exit_x = p.runs.front()->exit_x;
  p.exit_h.assign(p.exit_x.size(), 0.0);
  p.exit_h_err.assign(p.exit_x.size(), 0.0);
  p.exit_h_sd.assign(p.exit_x.size(), 0.0);
  for (std::size_t b = 0; b < p.exit_x.size(); ++b) {
    double sum = 0, n = 0;
    std::vector<double> per_seed;
    for (const auto* r : p.runs) {
      if (r->exit_h.size() != p.exit_x.size() || !(r->exit_n[b] > 0)) continue;  // empty bins hold NaN
      sum += r->exit_h[b] * r->exit_n[b];
      n += r->exit_n[b];
      if (r->exit_n[b] > 0) per_seed.push_back(r->exit_h[b]);
    }
    p.exit_h[b] = n > 0 ? sum / n : NAN;
    p.exit_h_err[b] = per_seed.size() > 1 ? mean_sem(per_seed).sem : 0.0;
    p.exit_h_sd[b] = p.exit_h_err[b] * std::sqrt(static_cast<double>(per_seed.size()));
  }
}

// Velocity field: the count-weighted mean speed per cell, the counts summed, and
// the bulk band's 10% / 50% curves of the mean field.
void average_field(Point& p) {
  const ReplicaResult& first = *p.runs.front();
  p.field_nx = first.field_nx;
  p.field_ny = first.field_ny;
  p.field_cell = first.field_cell;
  p.field_speed.assign(first.field_speed.size(), 0.0);
  p.field_count.assign(first.field_speed.size(), 0.0);
  for (std::size_t c = 0; c < p.field_speed.size(); ++c) {
    double sum = 0, n = 0;
    for (const auto* r : p.runs)
      if (r->field_speed.size() == p.field_speed.size() && r->field_count[c] > 0) {
        sum += r->field_speed[c] * r->field_count[c];
        n += r->field_count[c];
      }
    p.field_speed[c] = n > 0 ? sum / n : NAN;
    p.field_count[c] = n;
  }
  if (p.field_nx > 0 && p.field_ny > 0)
    p.field_curves = speed_curves(p.field_speed, p.field_count, static_cast<int>(p.field_nx),
                                  static_cast<int>(p.field_ny), p.field_cell, p.opening);
}

// The count-weighted mean over seeds per bin of a per-run centre-line profile
// (runs whose profile does not match the first's are left out).
std::vector<double> centre_mean(const Point& p, std::vector<double> ReplicaResult::*ay,
                                std::vector<double> ReplicaResult::*count) {
  std::vector<double> out(p.centre_y.size(), 0.0);
  for (std::size_t c = 0; c < out.size(); ++c) {
    double sum = 0, n = 0;
    for (const auto* r : p.runs)
      if ((r->*ay).size() == out.size() && (r->*count)[c] > 0 && std::isfinite((r->*ay)[c])) {
        sum += (r->*ay)[c] * (r->*count)[c];
        n += (r->*count)[c];
      }
    out[c] = n > 0 ? sum / n : NAN;
  }
  return out;
}

// Centre-line acceleration, Eulerian and Lagrangian: the count-weighted mean per bin.
void average_centreline(Point& p) {
  p.centre_y = p.runs.front()->centre_y;
  p.centre_ay = centre_mean(p, &ReplicaResult::centre_ay, &ReplicaResult::centre_n);
  bool tracked = false;
  for (const auto* r : p.runs) tracked = tracked || !r->centre_ay_lag.empty();
  if (tracked) p.centre_ay_lag = centre_mean(p, &ReplicaResult::centre_ay_lag, &ReplicaResult::centre_n_lag);
}

// Slab stress: the seed mean of sigma_yy per slab, and the Janssen parameters
// over the seeds whose fit converged.
void average_stress(Point& p) {
  p.stress_y = p.runs.front()->stress_y;
  if (!p.stress_y.empty()) {
    p.stress_yy.assign(p.stress_y.size(), 0.0);
    int used = 0;
    for (const auto* r : p.runs) {
      if (r->stress_yy.size() != p.stress_y.size()) continue;
      for (std::size_t k = 0; k < p.stress_y.size(); ++k) p.stress_yy[k] += r->stress_yy[k];
      ++used;
    }
    for (double& v : p.stress_yy) v = used > 0 ? v / used : NAN;
  }
  std::vector<double> js, jl;
  for (const auto* r : p.runs)
    if (std::isfinite(r->janssen_S)) {
      js.push_back(r->janssen_S);
      jl.push_back(r->janssen_lambda);
    }
  if (!js.empty()) {
    p.janssen_S = mean_sem(js);
    p.janssen_lambda = mean_sem(jl);
  }
}

void average_point(Point& p) {
  average_flow(p);
  average_exit_profile(p);
  average_field(p);
  average_centreline(p);
  average_stress(p);
}

struct Series {
  std::string label;                                          // e.g. "mu_wall=0.3"
  std::vector<std::pair<std::string, std::string>> settings;  // the series' axes
  std::vector<Point*> points;                                 // sorted by opening
  double mu_wall = 0, diameter = 1;
  int n_seeds = 0;
  // The pooled error model per point (seed_errors.hpp): W, the two packing boxes,
  // the exit speed over the opening and on its centre line.
  PointErrors w_errors, phi_errors, phi_above_errors, speed_errors, speed_centre_errors;
  std::string w_scale, phi_scale;  // what the pooled scatter is measured in
  FitResult power, beverloo, packing, power_unweighted, packing_unweighted, packing_above,
      packing_above_unweighted;
  ProfileCollapse collapse_x, collapse_xh;
  double collapse_x_unweighted = NAN, collapse_xh_unweighted = NAN;  // the residual variances
  std::string bin_errors;                                            // how the collapse's bins were weighted
  std::string power_note, beverloo_note, packing_note, collapse_note, power_unweighted_note,
      packing_unweighted_note, packing_above_note, packing_above_unweighted_note;
  std::vector<CoverageCheck> coverage;  // the resampling check (3 or more seeds at every opening)
};

template <class Fit>
void try_fit(Fit fit, FitResult& out, std::string& note) {
  try {
    out = fit();
    if (!out.converged)
      note = "not converged: " + out.message;
    else if (!out.message.empty())
      note = out.message;
  } catch (const std::exception& e) {
    note = std::string("not fitted: ") + e.what();
  }
}

// A table cell: "-" where a fit gave no number.
std::string fmt(double v, int digits = 4) { return std::isfinite(v) ? format_g(v, digits) : "-"; }

std::string fit_cell(const FitResult& f, const std::string& name) {
  for (std::size_t i = 0; i < f.names.size(); ++i)
    if (f.names[i] == name) return fmt(f.params[i]) + " ± " + fmt(f.errors[i], 2);
  return "-";
}

void write_fit_attrs(h5::File& f, const std::string& group, const FitResult& fit, const std::string& note) {
  f.group(group);
  for (std::size_t i = 0; i < fit.names.size(); ++i) {
    f.attr(group, fit.names[i], fit.params[i]);
    f.attr(group, fit.names[i] + "_err", fit.errors[i]);
  }
  f.attr(group, "chi2", fit.chi2);
  f.attr(group, "dof", static_cast<std::int64_t>(fit.dof));
  f.attr(group, "points", static_cast<std::int64_t>(fit.points));
  f.attr(group, "converged", static_cast<std::int64_t>(fit.converged));
  f.attr(group, "note", note);
}

// The replicas' results grouped: points (all axes but the seed) and series (all
// axes but the seed and the opening), each in replica order. Points point into
// `results` and series into `points`; neither moves once grouped.
struct StudyAnalysis {
  std::vector<ReplicaResult> results;
  std::map<std::string, Point> points;
  std::vector<std::string> point_order;
  std::map<std::string, Series> series;
  std::vector<std::string> series_order;
};

void group_points(StudyAnalysis& a) {
  for (const auto& r : a.results) {
    if (!r.ok) continue;
    const std::string key = key_without(*r.rep, {kSeedKey});
    if (!a.points.count(key)) a.point_order.push_back(key);
    Point& p = a.points[key];
    p.runs.push_back(&r);
    p.opening = r.rep->scene.hopper->opening;
    p.mu_wall = r.rep->scene.hopper->mu_wall;
  }
  for (auto& [k, p] : a.points) average_point(p);
}

void group_series(StudyAnalysis& a) {
  for (const std::string& pk : a.point_order) {
    Point& p = a.points[pk];
    const StudyReplica& rep = *p.runs.front()->rep;
    const std::string key = key_without(rep, {kSeedKey, kOpeningKey});
    if (!a.series.count(key)) {
      a.series_order.push_back(key);
      Series& s = a.series[key];
      for (const auto& kv : rep.settings)
        if (kv.first != kSeedKey && kv.first != kOpeningKey) s.settings.push_back(kv);
      for (const auto& [axis, v] : s.settings)
        s.label += (s.label.empty() ? "" : ", ") + short_name(axis) + "=" + unquote(v);
      if (s.label.empty()) s.label = "all";
      s.mu_wall = rep.scene.hopper->mu_wall;
      s.diameter = rep.scene.hopper->diameter;
    }
    a.series[key].points.push_back(&p);
  }
}

// A per-run measurement: its value and its scale (the run's own error, a number
// proportional to its scatter, or NaN for none).
struct Measure {
  double (*value)(const ReplicaResult&);
  double (*scale)(const ReplicaResult&);
  bool own_errors;  // the scales are the runs' own errors: a floor (seed_errors.hpp)
};
const Measure kFlowRate{[](const ReplicaResult& r) { return r.w; },
                        [](const ReplicaResult& r) { return r.w_err; }, true};
const Measure kPacking{[](const ReplicaResult& r) { return r.phi; },
                       [](const ReplicaResult& r) { return r.phi_std; }, false};
const Measure kPackingAbove{[](const ReplicaResult& r) { return r.phi_above; },
                            [](const ReplicaResult& r) { return r.phi_above_std; }, false};
double no_scale(const ReplicaResult&) { return NAN; }  // the relative scatter is pooled
const Measure kExitSpeed{[](const ReplicaResult& r) { return r.exit_speed; }, no_scale, false};
const Measure kExitSpeedCentre{[](const ReplicaResult& r) { return r.exit_speed_centre; }, no_scale, false};

using RunTable = std::vector<std::vector<const ReplicaResult*>>;  // runs per point

// The runs of each point whose measurement is finite; empty unless every point has one.
RunTable runs_with(const RunTable& runs, const Measure& m) {
  RunTable out;
  for (const auto& point : runs) {
    out.emplace_back();
    for (const auto* r : point)
      if (std::isfinite(m.value(*r))) out.back().push_back(r);
    if (out.back().empty()) return {};
  }
  return out;
}

// The measurement's values and scales per point; no scales (the relative scatter
// is pooled) when some run has no usable one.
struct RunValues {
  std::vector<std::vector<double>> values, scales;
};
RunValues run_values(const RunTable& runs, const Measure& m) {
  RunValues v;
  bool usable = true;
  for (const auto& point : runs) {
    std::vector<double> x, u;
    for (const ReplicaResult* r : point) {
      x.push_back(m.value(*r));
      u.push_back(m.scale(*r));
      usable = usable && u.back() > 0 && std::isfinite(u.back());
    }
    v.values.push_back(x);
    v.scales.push_back(u);
  }
  if (!usable) v.scales.clear();
  return v;
}

RunTable point_runs(const Series& s) {
  RunTable runs;
  for (const Point* p : s.points) runs.push_back(p->runs);
  return runs;
}

// The pooled point errors of a measurement over the series (empty when some point
// has no run with it, or it cannot be pooled), and what its scatter was measured in.
PointErrors series_errors(const Series& s, const Measure& m, std::string* scale_name = nullptr) {
  const RunTable runs = runs_with(point_runs(s), m);
  if (runs.empty()) return {};
  const RunValues v = run_values(runs, m);
  if (scale_name)
    *scale_name = !v.scales.empty() ? (m.own_errors ? "runs' own errors, floored at 1" : "runs' own scatter")
                                    : "relative";
  try {
    return pooled_point_errors(v.values, v.scales, m.own_errors);
  } catch (const std::invalid_argument&) {  // a zero mean: no relative scatter
    return {};
  }
}

// The runs of the seeds that every point of the series has with measurement m,
// per point in seed order (empty when fewer than 3 are common: nothing to resample).
RunTable common_seed_runs(const Series& s, const Measure& m) {
  const RunTable runs = runs_with(point_runs(s), m);
  std::map<std::uint64_t, std::size_t> seen;
  for (const auto& point : runs)
    for (const auto* r : point) ++seen[r->rep->scene.run.seed];
  RunTable out(runs.size());
  for (std::size_t j = 0; j < runs.size(); ++j)
    for (const auto* r : runs[j])
      if (seen[r->rep->scene.run.seed] == runs.size()) out[j].push_back(r);  // runs are in seed order
  if (out.empty() || out.front().size() < 3) return {};
  return out;
}

// The resampling check of docs/study-fits.md "Errors with few seeds": the series'
// fit over every pair of its seeds against the fit over all of them.
void check_seed_coverage(Series& s, const Measure& m, const SeriesFit& fit, const std::string& param) {
  const RunTable runs = common_seed_runs(s, m);
  if (runs.empty()) return;
  const RunValues v = run_values(runs, m);
  try {
    s.coverage.push_back(seed_coverage(v.values, v.scales, m.own_errors, fit, param, 2));
  } catch (const std::invalid_argument&) {  // a zero mean: no relative scatter, no check
  }
}

// The packing fit of one box, weighted by the pooled errors and unweighted.
void fit_packing_box(const std::vector<double>& a, const PointErrors& pe, FitResult& pooled,
                     std::string& pooled_note, FitResult& unweighted, std::string& unweighted_note) {
  if (pe.mean.size() != a.size()) {
    pooled_note = unweighted_note = "not fitted: packing fraction missing for some openings";
    return;
  }
  try_fit([&] { return fit_packing(a, pe.mean, weights_or_none(pe.err)); }, pooled, pooled_note);
  try_fit([&] { return fit_packing(a, pe.mean, {}); }, unweighted, unweighted_note);
}

// The series' flow laws: power law (weighted with the pooled point errors, and
// unweighted) and Beverloo on W(a), the packing fits of both boxes on phi(a),
// the exit speeds' errors; then the resampling check of gamma and L.
void fit_flow_laws(Series& s) {
  std::sort(s.points.begin(), s.points.end(),
            [](const Point* a, const Point* b) { return a->opening < b->opening; });
  s.n_seeds = 0;
  std::vector<double> a, amd;
  for (const Point* p : s.points) {
    s.n_seeds = s.n_seeds == 0 ? p->w.n : std::min(s.n_seeds, p->w.n);
    a.push_back(p->opening);
    amd.push_back(p->opening - s.diameter);
  }
  s.w_errors = series_errors(s, kFlowRate, &s.w_scale);
  s.phi_errors = series_errors(s, kPacking, &s.phi_scale);
  s.phi_above_errors = series_errors(s, kPackingAbove);
  s.speed_errors = series_errors(s, kExitSpeed);
  s.speed_centre_errors = series_errors(s, kExitSpeedCentre);
  for (std::size_t j = 0; j < s.points.size(); ++j) {
    Point& p = *s.points[j];
    p.w_err = s.w_errors.err.empty() ? NAN : s.w_errors.err[j];
    p.phi_err = s.phi_errors.err.empty() ? NAN : s.phi_errors.err[j];
  }
  const std::vector<double> werr = weights_or_none(s.w_errors.err);
  const std::vector<double>& wm = s.w_errors.mean;
  try_fit([&] { return fit_power_law(amd, wm, werr); }, s.power, s.power_note);
  try_fit([&] { return fit_power_law(amd, wm, {}); }, s.power_unweighted, s.power_unweighted_note);
  try_fit([&] { return fit_beverloo(a, wm, werr, s.diameter); }, s.beverloo, s.beverloo_note);
  fit_packing_box(a, s.phi_errors, s.packing, s.packing_note, s.packing_unweighted,
                  s.packing_unweighted_note);
  fit_packing_box(a, s.phi_above_errors, s.packing_above, s.packing_above_note, s.packing_above_unweighted,
                  s.packing_above_unweighted_note);
  check_seed_coverage(
      s, kFlowRate, [&](const auto& y, const auto& e) { return fit_power_law(amd, y, e); }, "gamma");
  check_seed_coverage(
      s, kPacking, [&](const auto& y, const auto& e) { return fit_packing(a, y, e); }, "L");
}

// The series' exit profiles collapsed against x/a, and against x/a with h/a.
// The exit bins' errors for the collapse: the pooled model over every bin of
// every opening of the series, each run's bin scaled by h / sqrt(count) (the shape
// of a bin mean's error), so that two seeds agreeing in one bin do not weigh it
// infinitely. Empty (an unweighted collapse) with one seed or an unusable scale.
std::vector<std::vector<double>> exit_bin_errors(const Series& s, std::string& how) {
  std::vector<std::vector<double>> values, scales;
  for (const Point* p : s.points)
    for (std::size_t b = 0; b < p->exit_x.size(); ++b) {
      if (!std::isfinite(p->exit_h[b])) continue;
      values.emplace_back();
      scales.emplace_back();
      for (const auto* r : p->runs)
        if (r->exit_h.size() == p->exit_x.size() && r->exit_n[b] > 0) {
          values.back().push_back(r->exit_h[b]);
          scales.back().push_back(std::abs(r->exit_h[b]) / std::sqrt(r->exit_n[b]));
        }
    }
  how = "unweighted: one seed";
  PointErrors pe;
  try {
    pe = pooled_point_errors(values, scales, false);
  } catch (const std::invalid_argument& e) {
    how = std::string("unweighted: ") + e.what();
    return {};
  }
  if (pe.dof == 0 || weights_or_none(pe.err).empty()) return {};
  how = "pooled bin errors (ratio " + fmt(pe.ratio, 3) + ", dof " + std::to_string(pe.dof) + ")";
  std::vector<std::vector<double>> out;
  std::size_t k = 0;
  for (const Point* p : s.points) {
    std::vector<double> he;
    for (std::size_t b = 0; b < p->exit_x.size(); ++b)
      if (std::isfinite(p->exit_h[b])) he.push_back(pe.err[k++]);
    if (!he.empty()) out.push_back(he);
  }
  return out;
}

// The series' exit profiles collapsed against x/a, and against x/a with h/a:
// weighted by the pooled bin errors, and the unweighted residual variance beside.
void collapse_profiles(Series& s) {
  std::vector<double> openings;
  std::vector<std::vector<double>> xs, hs;
  for (const Point* p : s.points) {
    std::vector<double> x, h;
    for (std::size_t b = 0; b < p->exit_x.size(); ++b)
      if (std::isfinite(p->exit_h[b])) {
        x.push_back(p->exit_x[b]);
        h.push_back(p->exit_h[b]);
      }
    if (x.empty()) continue;
    openings.push_back(p->opening);
    xs.push_back(x);
    hs.push_back(h);
  }
  const std::vector<std::vector<double>> herrs = exit_bin_errors(s, s.bin_errors);
  // Named by scale_h in the outputs even when not fitted (no exit profiles).
  s.collapse_xh.scale_h = true;
  try {
    if (openings.size() < 1) throw std::invalid_argument("no exit profiles");
    s.collapse_x = collapse_exit_profiles(openings, xs, hs, herrs, false);
    s.collapse_xh = collapse_exit_profiles(openings, xs, hs, herrs, true);
    s.collapse_x_unweighted = collapse_exit_profiles(openings, xs, hs, {}, false).quality;
    s.collapse_xh_unweighted = collapse_exit_profiles(openings, xs, hs, {}, true).quality;
  } catch (const std::exception& e) {
    s.collapse_note = std::string("not fitted: ") + e.what();
  }
}

// exponents.csv: gamma per series, with the series' other axes as columns.
void write_exponents_csv(const fs::path& out, const StudyAnalysis& a) {
  std::ostringstream csv;
  csv << "mu_wall,gamma,gamma_err,n_openings,n_seeds,gamma_unweighted,gamma_unweighted_err";
  std::vector<std::string> extra;
  if (!a.series_order.empty())
    for (const auto& [axis, v] : a.series.at(a.series_order.front()).settings)
      if (axis != "hopper.mu_wall") extra.push_back(axis);
  for (const auto& e : extra) csv << "," << e;
  csv << "\n";
  for (const std::string& sk : a.series_order) {
    const Series& s = a.series.at(sk);
    const bool ok = !s.power.params.empty(), uok = !s.power_unweighted.params.empty();
    char buf[256];
    std::snprintf(buf, sizeof buf, ",%.17g,%.17g,%d,%d,%.17g,%.17g", ok ? s.power.param("gamma") : NAN,
                  ok ? s.power.error("gamma") : NAN, ok ? s.power.points : 0, s.n_seeds,
                  uok ? s.power_unweighted.param("gamma") : NAN,
                  uok ? s.power_unweighted.error("gamma") : NAN);
    csv << shortest_double(s.mu_wall) << buf;
    for (const auto& e : extra)
      for (const auto& [axis, v] : s.settings)
        if (axis == e) csv << "," << unquote(v);
    csv << "\n";
  }
  write_file_atomic((out / "exponents.csv").string(), csv.str());
}

// A point's label in the tables: its axes but the seed.
std::string point_label(const Point& p) {
  std::string label;
  for (const auto& [axis, v] : p.runs.front()->rep->settings)
    if (axis != kSeedKey) label += (label.empty() ? "" : ", ") + short_name(axis) + "=" + unquote(v);
  return label;
}

// "mean ± error", or the mean alone where no error is known (one seed: 0).
std::string value_cell(double mean, double err) {
  return err > 0 ? fmt(mean) + " ± " + fmt(err, 2) : fmt(mean);
}

// The row name of a fit weighted by the pooled errors: unweighted where the
// series had no seed scatter to pool.
std::string pooled_fit_name(const FitResult& f) {
  return f.weighted || f.params.empty() ? "pooled" : "pooled: unweighted (one seed)";
}

std::string mean_cell(const MeanSem& m) { return m.n ? fmt(m.mean) + " ± " + fmt(m.sem, 2) : "-"; }

void md_points_table(std::ostringstream& md, const StudyAnalysis& a) {
  md << "## Flow rate per sweep point (mean over seeds ± the pooled error; the plain standard error "
        "beside)\n\n";
  md << "| point | a | seeds | W (spheres/tau) | W: sem over seeds | packing fraction | phi: sem over seeds "
        "|\n|---|---|---|---|---|---|---|\n";
  for (const std::string& pk : a.point_order) {
    const Point& p = a.points.at(pk);
    md << "| " << point_label(p) << " | " << fmt(p.opening) << " | " << p.w.n << " | "
       << value_cell(p.w.mean, p.w_err) << " | " << fmt(p.w.sem, 2) << " | "
       << (p.phi.n ? value_cell(p.phi.mean, p.phi_err) : "-") << " | " << (p.phi.n ? fmt(p.phi.sem, 2) : "-")
       << " |\n";
  }
  md << "\n## Point errors: the seed scatter pooled over each series (docs/study-fits.md)\n\n"
        "| series | W measured in | W ratio r | dof | phi measured in | phi ratio r | dof |\n"
        "|---|---|---|---|---|---|---|\n";
  for (const std::string& sk : a.series_order) {
    const Series& s = a.series.at(sk);
    md << "| " << s.label << " | " << s.w_scale << " | " << fmt(s.w_errors.ratio, 3) << " | "
       << s.w_errors.dof << " | " << (s.phi_scale.empty() ? "-" : s.phi_scale) << " | "
       << fmt(s.phi_errors.ratio, 3) << " | " << s.phi_errors.dof << " |\n";
  }
}

// The Janda fit of one packing box per series, weighted by the pooled errors and
// unweighted, with phi's change from the smallest opening to the largest.
void md_packing_table(std::ostringstream& md, const StudyAnalysis& a, bool above) {
  md << (above ? "\n## Packing fraction in the box on the base's top (d/2 <= y < 3d/2), phi = B (1 - C "
                 "exp(-a/L))\n\n"
               : "\n## Packing fraction phi = B (1 - C exp(-a/L)) (the opening box, -d/2 <= y < d/2)\n\n")
     << "| series | fit | B | C | L | reduced chi2 | phi at the smallest -> largest opening | note "
        "|\n|---|---|---|---|---|---|---|---|\n";
  for (const std::string& sk : a.series_order) {
    const Series& s = a.series.at(sk);
    const PointErrors& pe = above ? s.phi_above_errors : s.phi_errors;
    std::string change = "-";
    if (pe.mean.size() >= 2)
      change = fmt(pe.mean.front()) + " -> " + fmt(pe.mean.back()) + " (" +
               (pe.mean.back() >= pe.mean.front() ? "+" : "") + fmt(pe.mean.back() - pe.mean.front(), 3) +
               ")";
    const FitResult* fits[2] = {above ? &s.packing_above : &s.packing,
                                above ? &s.packing_above_unweighted : &s.packing_unweighted};
    const std::string* notes[2] = {above ? &s.packing_above_note : &s.packing_note,
                                   above ? &s.packing_above_unweighted_note : &s.packing_unweighted_note};
    for (int k = 0; k < 2; ++k)
      md << "| " << s.label << " | " << (k == 0 ? pooled_fit_name(*fits[k]) : "unweighted") << " | "
         << fit_cell(*fits[k], "B") << " | " << fit_cell(*fits[k], "C") << " | " << fit_cell(*fits[k], "L")
         << " | " << (k == 0 ? fmt(fits[k]->reduced_chi2(), 3) : "-") << " | " << (k == 0 ? change : "")
         << " | " << *notes[k] << " |\n";
  }
}

// The exit speed against the opening: mean |v| of the spheres in the opening box,
// over the whole opening and within d/2 of its centre line (mean over seeds ±
// the pooled relative error).
void md_exit_speed_table(std::ostringstream& md, const StudyAnalysis& a) {
  md << "\n## Exit speed against opening (mean |v| in the opening box; mean over seeds ± pooled error)\n\n"
        "| series | a | seeds | exit speed | centre-line exit speed (|x| < d/2) |\n|---|---|---|---|---|\n";
  for (const std::string& sk : a.series_order) {
    const Series& s = a.series.at(sk);
    auto cell = [](const PointErrors& pe, std::size_t j) {
      return j < pe.mean.size() ? value_cell(pe.mean[j], pe.err[j]) : std::string("-");
    };
    for (std::size_t j = 0; j < s.points.size(); ++j)
      md << "| " << s.label << " | " << fmt(s.points[j]->opening) << " | " << s.points[j]->w.n << " | "
         << cell(s.speed_errors, j) << " | " << cell(s.speed_centre_errors, j) << " |\n";
  }
}

// The centre-line acceleration at the exit, both ways: the lowest cell (0 <= y < 1)
// and the mean of the three lowest, per point (only when the runs tracked).
void md_centreline_table(std::ostringstream& md, const StudyAnalysis& a) {
  bool any = false;
  for (const std::string& pk : a.point_order) any = any || !a.points.at(pk).centre_ay_lag.empty();
  if (!any) return;
  md << "\n## Centre-line acceleration at the exit (g): Eulerian v_y dv_y/dy against the tracked spheres' "
        "finite differences (docs/hopper.md)\n\n"
        "| point | a | Eulerian, 0 <= y < 1 | Lagrangian, 0 <= y < 1 | Eulerian, 0 <= y < 3 | Lagrangian, 0 "
        "<= y "
        "< 3 |\n|---|---|---|---|---|---|\n";
  auto low = [](const std::vector<double>& v, std::size_t cells) {
    double s = 0;
    std::size_t n = 0;
    for (std::size_t c = 0; c < std::min(cells, v.size()); ++c)
      if (std::isfinite(v[c])) {
        s += v[c];
        ++n;
      }
    return n == std::min(cells, v.size()) && n > 0 ? s / n : NAN;
  };
  for (const std::string& pk : a.point_order) {
    const Point& p = a.points.at(pk);
    if (p.centre_ay_lag.empty()) continue;
    md << "| " << point_label(p) << " | " << fmt(p.opening) << " | " << fmt(low(p.centre_ay, 1), 3) << " | "
       << fmt(low(p.centre_ay_lag, 1), 3) << " | " << fmt(low(p.centre_ay, 3), 3) << " | "
       << fmt(low(p.centre_ay_lag, 3), 3) << " |\n";
  }
}

void md_fit_tables(std::ostringstream& md, const StudyAnalysis& a) {
  md << "\n## Power law W = C (a - d)^gamma\n\n"
        "pooled: weighted by the pooled point errors (the headline); unweighted: least squares of log W "
        "on log(a - d), errors from the residuals.\n\n"
        "| series | fit | gamma | C | openings | seeds | reduced chi2 | note |\n"
        "|---|---|---|---|---|---|---|---|\n";
  for (const std::string& sk : a.series_order) {
    const Series& s = a.series.at(sk);
    for (const auto* f : {&s.power, &s.power_unweighted}) {
      const bool pooled = f == &s.power;
      md << "| " << s.label << " | " << (pooled ? pooled_fit_name(*f) : "unweighted") << " | "
         << fit_cell(*f, "gamma") << " | " << fit_cell(*f, "C") << " | " << f->points << " | " << s.n_seeds
         << " | " << (pooled ? fmt(f->reduced_chi2(), 3) : "-") << " | "
         << (pooled ? s.power_note : s.power_unweighted_note) << " |\n";
    }
  }
  md << "\n## Beverloo W = W0 (a - k d)^(3/2)\n\n| series | W0 | k | reduced chi2 | note "
        "|\n|---|---|---|---|---|\n";
  for (const std::string& sk : a.series_order) {
    const Series& s = a.series.at(sk);
    md << "| " << s.label << " | " << fit_cell(s.beverloo, "W0") << " | " << fit_cell(s.beverloo, "k")
       << " | " << fmt(s.beverloo.reduced_chi2(), 3) << " | " << s.beverloo_note << " |\n";
  }
  md_packing_table(md, a, false);
  md_packing_table(md, a, true);
}

void md_stress_table(std::ostringstream& md, const StudyAnalysis& a) {
  md << "\n## Stress during flow: Janssen fit sigma_yy = S (1 - exp(-depth/lambda)) per run, mean over "
        "seeds\n\n"
        "| point | a | S | lambda (d) | seeds fitted |\n|---|---|---|---|---|\n";
  for (const std::string& pk : a.point_order) {
    const Point& p = a.points.at(pk);
    if (p.stress_y.empty()) continue;
    md << "| " << point_label(p) << " | " << fmt(p.opening) << " | " << mean_cell(p.janssen_S) << " | "
       << mean_cell(p.janssen_lambda) << " | " << p.janssen_S.n << " |\n";
  }
}

void md_collapse_table(std::ostringstream& md, const StudyAnalysis& a) {
  md << "\n## Exit profiles collapsed (X = x/a; H = h or h/a)\n\n"
        "| series | scaling | parabola p0, p1, p2 | A (1 - B exp(-C (|X| - 1))): A, B, C | collapse "
        "quality | unweighted residual variance | bins weighted | note |\n"
        "|---|---|---|---|---|---|---|---|\n";
  for (const std::string& sk : a.series_order) {
    const Series& s = a.series.at(sk);
    for (const ProfileCollapse* c : {&s.collapse_x, &s.collapse_xh}) {
      md << "| " << s.label << " | " << (c->scale_h ? "x/a, h/a" : "x/a") << " | ";
      for (std::size_t i = 0; i < c->parabola.params.size(); ++i)
        md << (i ? ", " : "") << fmt(c->parabola.params[i]);
      md << " | ";
      for (std::size_t i = 0; i < c->exponential.params.size(); ++i)
        md << (i ? ", " : "") << fmt(c->exponential.params[i]);
      md << " | " << fmt(c->quality, 3) << " | "
         << fmt(c->scale_h ? s.collapse_xh_unweighted : s.collapse_x_unweighted, 3) << " | " << s.bin_errors
         << " | " << s.collapse_note << " |\n";
    }
  }
}

void md_coverage_table(std::ostringstream& md, const StudyAnalysis& a) {
  bool any = false;
  for (const std::string& sk : a.series_order) any = any || !a.series.at(sk).coverage.empty();
  if (!any) return;
  md << "\n## Error models against the seeds: fits over every pair of seeds (docs/study-fits.md)\n\n"
        "Held: |p_2 - p_all| within 1 (2) of the pair fit's errors; p_all is the fit over all seeds with "
        "pooled errors. Right errors hold about 1/sqrt(1 - 2/S) sigma's share (74% at S = 10).\n\n"
        "| series | parameter | seeds | p_all | model | pairs | held within 1 error | within 2 | median "
        "error |\n|---|---|---|---|---|---|---|---|---|\n";
  for (const std::string& sk : a.series_order)
    for (const CoverageCheck& c : a.series.at(sk).coverage)
      for (const Coverage& m : c.models)
        md << "| " << a.series.at(sk).label << " | " << c.param << " | " << c.seeds << " | "
           << fmt(c.reference) << " ± " << fmt(c.reference_error, 2) << " | " << error_model_name(m.model)
           << " | " << m.subsets << " | " << fmt(100.0 * m.held_1 / std::max(1, m.subsets), 3) << "% | "
           << fmt(100.0 * m.held_2 / std::max(1, m.subsets), 3) << "% | " << fmt(m.median_error, 3) << " |\n";
}

// fits.md: the tables of docs/study-fits.md.
void write_fits_md(const Study& st, const fs::path& out, const StudyAnalysis& a) {
  std::ostringstream md;
  md << "# Study " << st.name << "\n\n";
  int ok = 0, bad = 0;
  for (const auto& r : a.results) (r.ok ? ok : bad) += 1;
  md << st.replicas.size() << " replicas (" << ok << " analysed";
  if (bad) md << ", " << bad << " not finished or failed";
  md << "); axes:";
  for (const auto& axis : st.axes) md << " " << axis.key << " (" << axis.values.size() << ")";
  md << ".\n\n";
  md_points_table(md, a);
  md_fit_tables(md, a);
  md_exit_speed_table(md, a);
  md_centreline_table(md, a);
  md_stress_table(md, a);
  md_collapse_table(md, a);
  md_coverage_table(md, a);
  write_file_atomic((out / "fits.md").string(), md.str());
}

// study.h5 /replicas: one row per replica (NaN where not analysed), and each
// numeric sweep axis.
void write_replicas_h5(h5::File& f, const Study& st, const StudyAnalysis& a) {
  f.group("/replicas");
  std::vector<double> ropen, rmu, rseed, rw, rwerr, rphi, rok;
  for (const auto& r : a.results) {
    ropen.push_back(r.rep->scene.hopper->opening);
    rmu.push_back(r.rep->scene.hopper->mu_wall);
    rseed.push_back(static_cast<double>(r.rep->scene.run.seed));
    rw.push_back(r.ok ? r.w : NAN);
    rwerr.push_back(r.ok ? r.w_err : NAN);
    rphi.push_back(r.ok ? r.phi : NAN);
    rok.push_back(r.ok ? 1.0 : 0.0);
  }
  f.write("/replicas/opening", ropen);
  f.write("/replicas/mu_wall", rmu);
  f.write("/replicas/seed", rseed);
  f.write("/replicas/flow_rate", rw);
  f.write("/replicas/flow_rate_err", rwerr);
  f.write("/replicas/packing_fraction", rphi);
  f.write("/replicas/analysed", rok);
  for (std::size_t k = 0; k < st.axes.size(); ++k) {
    std::vector<double> v;
    bool numeric = true;
    for (const auto& rep : st.replicas) {
      const std::string& lit = rep.settings[k].second;
      char* end = nullptr;
      const double d = std::strtod(lit.c_str(), &end);
      numeric = numeric && end && *end == '\0';
      v.push_back(d);
    }
    if (numeric) f.write("/replicas/axis_" + folder_safe(st.axes[k].key), v);
  }
}

// study.h5 <series>/points/<pi>: a point's seed-averaged profiles and fields.
void write_point_h5(h5::File& f, const std::string& pg, const Point& p) {
  f.group(pg);
  f.attr(pg, "opening", p.opening);
  f.write(pg + "/exit_x", p.exit_x);
  f.write(pg + "/exit_h", p.exit_h);
  f.write(pg + "/exit_h_sem", p.exit_h_err);
  f.write(pg + "/exit_h_sd", p.exit_h_sd);
  if (p.field_nx > 0) {
    f.write(pg + "/field_speed", p.field_speed, static_cast<std::size_t>(p.field_nx));
    f.write(pg + "/field_count", p.field_count, static_cast<std::size_t>(p.field_nx));
    f.write(pg + "/field_curve_x", p.field_curves.curve_x);
    f.write(pg + "/field_curve10_y", p.field_curves.curve10);
    f.write(pg + "/field_curve50_y", p.field_curves.curve50);
    f.attr(pg, "field_bulk_speed", p.field_curves.bulk_speed);
    f.attr(pg, "field_band_in_pile", static_cast<std::int64_t>(p.field_curves.band_in_pile));
    f.attr(pg, "field_band_occupancy", p.field_curves.band_occupancy);
  }
  f.attr(pg, "field_cell", p.field_cell);
  f.write(pg + "/centre_y", p.centre_y);
  f.write(pg + "/centre_ay", p.centre_ay);
  if (!p.centre_ay_lag.empty()) f.write(pg + "/centre_ay_lagrangian", p.centre_ay_lag);
  if (!p.stress_y.empty()) {
    f.write(pg + "/stress_y", p.stress_y);
    f.write(pg + "/stress_yy", p.stress_yy);
    f.attr(pg, "janssen_S", p.janssen_S.n ? p.janssen_S.mean : NAN);
    f.attr(pg, "janssen_S_sem", p.janssen_S.n ? p.janssen_S.sem : NAN);
    f.attr(pg, "janssen_lambda", p.janssen_lambda.n ? p.janssen_lambda.mean : NAN);
    f.attr(pg, "janssen_lambda_sem", p.janssen_lambda.n ? p.janssen_lambda.sem : NAN);
  }
}

// study.h5 <series>/<name> and <name>_err: a measurement's seed means and pooled
// errors per opening (NaN where the series has none).
void write_point_errors_h5(h5::File& f, const std::string& g, const std::string& name, const PointErrors& pe,
                           std::size_t points) {
  const bool have = pe.mean.size() == points;
  f.write(g + "/" + name, have ? pe.mean : std::vector<double>(points, NAN));
  f.write(g + "/" + name + "_err", have ? pe.err : std::vector<double>(points, NAN));
}

// study.h5 <series>/coverage/<param>/<model>: the resampling check's counts.
void write_coverage_h5(h5::File& f, const std::string& g, const Series& s) {
  for (const CoverageCheck& c : s.coverage) {
    const std::string cg = g + "/coverage/" + c.param;
    f.group(cg);
    f.attr(cg, "seeds", static_cast<std::int64_t>(c.seeds));
    f.attr(cg, "k", static_cast<std::int64_t>(c.k));
    f.attr(cg, "reference", c.reference);
    f.attr(cg, "reference_err", c.reference_error);
    for (const Coverage& m : c.models) {
      const std::string mg = cg + "/" + error_model_name(m.model);
      f.group(mg);
      f.attr(mg, "subsets", static_cast<std::int64_t>(m.subsets));
      f.attr(mg, "held_1", static_cast<std::int64_t>(m.held_1));
      f.attr(mg, "held_2", static_cast<std::int64_t>(m.held_2));
      f.attr(mg, "median_error", m.median_error);
    }
  }
}

// study.h5 /series/<si>: the series' W(a), phi(a), fits, collapses and points.
void write_series_h5(h5::File& f, const std::string& g, const Series& s) {
  f.group(g);
  f.attr(g, "label", s.label);
  f.attr(g, "mu_wall", s.mu_wall);
  f.attr(g, "diameter", s.diameter);
  f.attr(g, "n_seeds", static_cast<std::int64_t>(s.n_seeds));
  std::vector<double> a, w, werr, wpooled, phi, phierr, phipooled, n;
  for (const Point* p : s.points) {
    a.push_back(p->opening);
    w.push_back(p->w.mean);
    werr.push_back(p->w.sem);
    wpooled.push_back(p->w_err);
    phi.push_back(p->phi.n ? p->phi.mean : NAN);
    phierr.push_back(p->phi.n ? p->phi.sem : NAN);
    phipooled.push_back(p->phi.n ? p->phi_err : NAN);
    n.push_back(p->w.n);
  }
  f.write(g + "/opening", a);
  f.write(g + "/flow_rate", w);
  f.write(g + "/flow_rate_sem", werr);
  f.write(g + "/flow_rate_err", wpooled);
  f.attr(g, "flow_rate_ratio", s.w_errors.ratio);
  f.attr(g, "flow_rate_dof", static_cast<std::int64_t>(s.w_errors.dof));
  f.write(g + "/packing_fraction", phi);
  f.write(g + "/packing_fraction_sem", phierr);
  f.write(g + "/packing_fraction_err", phipooled);
  f.attr(g, "packing_fraction_ratio", s.phi_errors.ratio);
  f.attr(g, "packing_fraction_dof", static_cast<std::int64_t>(s.phi_errors.dof));
  f.write(g + "/seeds", n);
  write_fit_attrs(f, g + "/power_law", s.power, s.power_note);
  write_fit_attrs(f, g + "/power_law_unweighted", s.power_unweighted, s.power_unweighted_note);
  write_fit_attrs(f, g + "/beverloo", s.beverloo, s.beverloo_note);
  write_fit_attrs(f, g + "/packing_fit", s.packing, s.packing_note);
  write_fit_attrs(f, g + "/packing_fit_unweighted", s.packing_unweighted, s.packing_unweighted_note);
  write_fit_attrs(f, g + "/packing_above_fit", s.packing_above, s.packing_above_note);
  write_fit_attrs(f, g + "/packing_above_fit_unweighted", s.packing_above_unweighted,
                  s.packing_above_unweighted_note);
  write_point_errors_h5(f, g, "packing_fraction_above", s.phi_above_errors, s.points.size());
  write_point_errors_h5(f, g, "exit_speed", s.speed_errors, s.points.size());
  write_point_errors_h5(f, g, "exit_speed_centre", s.speed_centre_errors, s.points.size());
  write_coverage_h5(f, g, s);
  for (const ProfileCollapse* c : {&s.collapse_x, &s.collapse_xh}) {
    const std::string cg = g + (c->scale_h ? "/collapse_xh" : "/collapse_x");
    f.group(cg);
    f.write(cg + "/X", c->X);
    f.write(cg + "/H", c->H);
    std::vector<double> oi(c->opening_index.begin(), c->opening_index.end());
    f.write(cg + "/opening_index", oi);
    f.attr(cg, "quality", c->quality);
    f.attr(cg, "quality_unweighted", c->scale_h ? s.collapse_xh_unweighted : s.collapse_x_unweighted);
    f.attr(cg, "bin_errors", s.bin_errors);
    write_fit_attrs(f, cg + "/parabola", c->parabola, s.collapse_note);
    write_fit_attrs(f, cg + "/exponential", c->exponential, s.collapse_note);
  }
  for (std::size_t pi = 0; pi < s.points.size(); ++pi)
    write_point_h5(f, g + "/points/" + std::to_string(pi), *s.points[pi]);
}

// study.h5 (a sealed file).
void write_study_h5(const Study& st, const fs::path& out, const StudyAnalysis& a) {
  h5::write_sealed((out / "study.h5").string(), [&](h5::File& f) {
    f.attr("/", "name", st.name);
    f.attr("/", "source", st.source);
    std::string axes;
    for (const auto& axis : st.axes) axes += (axes.empty() ? "" : ",") + axis.key;
    f.attr("/", "axes", axes);
    write_replicas_h5(f, st, a);
    f.group("/series");
    f.attr("/series", "count", static_cast<std::int64_t>(a.series_order.size()));
    for (std::size_t si = 0; si < a.series_order.size(); ++si)
      write_series_h5(f, "/series/" + std::to_string(si), a.series.at(a.series_order[si]));
  });
}

nlohmann::json fit_json(const FitResult& f, const std::string& note) {
  nlohmann::json o;
  for (std::size_t i = 0; i < f.names.size(); ++i) {
    o[f.names[i]] = f.params[i];
    o[f.names[i] + "_err"] = f.errors[i];
  }
  o["points"] = f.points;
  o["converged"] = f.converged;
  o["note"] = note;
  return o;
}

// study.json: the same numbers for scripts, with how the replicas of the last
// `kdem study` run ran (execution.json).
void write_study_json(const Study& st, const fs::path& out, const StudyAnalysis& a, const RuntimeInfo& info) {
  nlohmann::json j;
  j["name"] = st.name;
  j["replicas"] = st.replicas.size();
  double wall = 0, steps = 0;
  int ok = 0;
  nlohmann::json failed = nlohmann::json::array();
  for (const auto& r : a.results) {
    if (r.ok) {
      ++ok;
      wall += r.wall_seconds;
      steps += r.particle_steps;
    } else {
      failed.push_back({{"name", r.rep->name}, {"status", r.status}});
    }
  }
  j["replicas_analysed"] = ok;
  j["replicas_not_analysed"] = failed;
  j["replica_wall_seconds"] = wall;
  j["particle_steps_per_second"] = wall > 0 ? steps / wall : 0.0;
  try {
    const std::string execution = read_text_file((out / "execution.json").string());
    j["execution"] =
        execution.empty() ? nlohmann::json("not recorded (analysis only)") : nlohmann::json::parse(execution);
  } catch (const std::exception&) {
    j["execution"] = "unreadable execution.json";
  }
  j["backend"] = info.backend;
  j["threads"] = info.threads;
  j["device"] = info.device;
  j["architecture"] = info.architecture;
  nlohmann::json ser = nlohmann::json::array();
  for (const std::string& sk : a.series_order) {
    const Series& s = a.series.at(sk);
    nlohmann::json e;
    e["label"] = s.label;
    e["mu_wall"] = s.mu_wall;
    e["n_seeds"] = s.n_seeds;
    e["power_law"] = fit_json(s.power, s.power_note);
    e["power_law_unweighted"] = fit_json(s.power_unweighted, s.power_unweighted_note);
    e["packing_unweighted"] = fit_json(s.packing_unweighted, s.packing_unweighted_note);
    e["packing_above"] = fit_json(s.packing_above, s.packing_above_note);
    e["packing_above_unweighted"] = fit_json(s.packing_above_unweighted, s.packing_above_unweighted_note);
    e["flow_rate_error_ratio"] = s.w_errors.ratio;
    e["beverloo"] = fit_json(s.beverloo, s.beverloo_note);
    e["packing"] = fit_json(s.packing, s.packing_note);
    ser.push_back(e);
  }
  j["series"] = ser;
  write_file_atomic((out / "study.json").string(), j.dump(2) + "\n");
}

}  // namespace

void detail::read_replica_run_h5(const std::string& path) {
  ReplicaResult r;
  read_run_h5(path, "(fuzz)", r);
}

void analyse_study(const Study& st, const RuntimeInfo& info) {
  const fs::path out = st.out_dir;
  StudyAnalysis a;
  a.results.reserve(st.replicas.size());
  for (const auto& rep : st.replicas) a.results.push_back(read_replica(rep));
  group_points(a);
  group_series(a);
  for (auto& [k, s] : a.series) {
    fit_flow_laws(s);
    collapse_profiles(s);
  }
  write_exponents_csv(out, a);
  write_fits_md(st, out, a);
  write_study_h5(st, out, a);
  write_study_json(st, out, a, info);
  // Figures (python3 + matplotlib + h5py); the tables stay if they are missing.
  if (!plot_script("kdem_study_plot.py").empty() && run_plot_script("kdem_study_plot.py", out.string()) != 0)
    std::fprintf(stderr,
                 "[study] figures not written (%s tools/kdem_study_plot.py failed); the tables are in %s\n",
                 python_interpreter().c_str(), out.c_str());
  std::fprintf(stderr, "[study] wrote %s/{exponents.csv, fits.md, study.h5, study.json}\n", out.c_str());
}

}  // namespace kdem
