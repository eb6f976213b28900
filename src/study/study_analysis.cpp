// The study's analysis (host only): each replica's outputs read back, averaged
// per sweep point over the seeds, fitted per series (power law, Beverloo,
// packing, exit-profile collapse) and written as exponents.csv, fits.md,
// study.h5 and study.json, then plotted (docs/study.md, docs/study-fits.md).
#include "study/study_analysis.hpp"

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

using namespace detail;          // src/study/study_names.hpp
using namespace study_analysis;  // src/study/study_analysis.hpp

namespace {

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
  r.bulk_phi = num("bulk_packing");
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
      s.orifice = rep.scene.hopper->orifice;
      s.g = std::sqrt(rep.scene.gravity[0] * rep.scene.gravity[0] +
                      rep.scene.gravity[1] * rep.scene.gravity[1] +
                      rep.scene.gravity[2] * rep.scene.gravity[2]);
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
      if (seen[r->rep->scene.run.seed] == runs.size()) out[j].push_back(r);
  for (auto& point : out)  // column s is one seed at every opening (the pile it drained)
    std::sort(point.begin(), point.end(), [](const ReplicaResult* a, const ReplicaResult* b) {
      return a->rep->scene.run.seed < b->rep->scene.run.seed;
    });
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
    CoverageCheck c = seed_coverage(v.values, v.scales, m.own_errors, fit, param, 2);
    if (std::isfinite(c.reference)) s.coverage.push_back(std::move(c));  // no all-seed fit: nothing to hold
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

// The orifice's Beverloo constant from W0 and the runs' bulk packing, its error
// from both relative errors in quadrature. The packing is one value per seed
// (the mean over that seed's runs: the drains of a shared pile all measure the
// pile, so runs are not independent samples of it), its error the seeds' sem.
void beverloo_constant(Series& s) {
  std::map<std::uint64_t, std::vector<double>> by_seed;
  for (const Point* p : s.points)
    for (const ReplicaResult* r : p->runs)
      if (std::isfinite(r->bulk_phi)) by_seed[r->rep->scene.run.seed].push_back(r->bulk_phi);
  std::vector<double> phis;
  for (const auto& [seed, values] : by_seed) phis.push_back(mean_sem(values).mean);
  if (phis.empty() || s.beverloo.params.empty() || !(s.g > 0)) return;
  s.bulk_phi = mean_sem(phis);
  const double w0 = s.beverloo.param("W0"), w0_err = s.beverloo.error("W0"), d = s.diameter;
  s.beverloo_C = w0 * kPi * d * d * d / (6.0 * s.bulk_phi.mean * std::sqrt(s.g));
  s.beverloo_C_err = std::abs(s.beverloo_C) * std::hypot(w0_err / w0, s.bulk_phi.sem / s.bulk_phi.mean);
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
  const bool circle = s.orifice == Orifice::Circle;
  try_fit([&] { return fit_beverloo(a, wm, werr, s.diameter, circle ? 2.5 : 1.5); }, s.beverloo,
          s.beverloo_note);
  if (circle) beverloo_constant(s);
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
