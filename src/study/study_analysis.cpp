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
  double particle_steps = 0;
  std::string end_reason;
  bool clogged = false;
  std::vector<double> exit_x, exit_h, exit_n;
  std::vector<double> field_speed, field_count;
  std::int64_t field_nx = 0, field_ny = 0;
  double field_cell = 0;
  std::vector<double> centre_y, centre_ay, centre_n;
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
  std::vector<double> exit_x, exit_h, exit_h_err;  // count-weighted mean over seeds
  std::vector<double> exit_h_sd;                   // seed-to-seed standard deviation per bin
  std::vector<double> field_speed, field_count;    // count-weighted mean speed, summed counts
  SpeedCurves field_curves;                        // bulk speed and 10% / 50% curves of the mean field
  std::int64_t field_nx = 0, field_ny = 0;
  double field_cell = 0;
  std::vector<double> centre_y, centre_ay;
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

// Centre-line acceleration: the count-weighted mean per bin.
void average_centreline(Point& p) {
  p.centre_y = p.runs.front()->centre_y;
  p.centre_ay.assign(p.centre_y.size(), 0.0);
  for (std::size_t c = 0; c < p.centre_y.size(); ++c) {
    double sum = 0, n = 0;
    for (const auto* r : p.runs)
      if (r->centre_ay.size() == p.centre_y.size() && r->centre_n[c] > 0 && std::isfinite(r->centre_ay[c])) {
        sum += r->centre_ay[c] * r->centre_n[c];
        n += r->centre_n[c];
      }
    p.centre_ay[c] = n > 0 ? sum / n : NAN;
  }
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
  FitResult power, beverloo, packing;
  ProfileCollapse collapse_x, collapse_xh;
  std::string power_note, beverloo_note, packing_note, collapse_note;
};

// Errors usable as weights: all positive, else none (an unweighted fit).
std::vector<double> weights_or_none(const std::vector<double>& err) {
  for (double e : err)
    if (!(e > 0) || !std::isfinite(e)) return {};
  return err;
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

// The series' flow laws: power law and Beverloo on W(a), the packing fit on
// phi(a) when every opening has a packing fraction.
void fit_flow_laws(Series& s) {
  std::sort(s.points.begin(), s.points.end(),
            [](const Point* a, const Point* b) { return a->opening < b->opening; });
  s.n_seeds = 0;
  std::vector<double> a, amd, w, werr, phi, phierr;
  for (const Point* p : s.points) {
    s.n_seeds = s.n_seeds == 0 ? p->w.n : std::min(s.n_seeds, p->w.n);
    a.push_back(p->opening);
    amd.push_back(p->opening - s.diameter);
    w.push_back(p->w.mean);
    werr.push_back(p->w.sem);
    if (p->phi.n > 0) {
      phi.push_back(p->phi.mean);
      phierr.push_back(p->phi.sem);
    }
  }
  try_fit([&] { return fit_power_law(amd, w, weights_or_none(werr)); }, s.power, s.power_note);
  try_fit([&] { return fit_beverloo(a, w, weights_or_none(werr), s.diameter); }, s.beverloo, s.beverloo_note);
  if (phi.size() == a.size())
    try_fit([&] { return fit_packing(a, phi, weights_or_none(phierr)); }, s.packing, s.packing_note);
  else
    s.packing_note = "not fitted: packing fraction missing for some openings";
}

// The series' exit profiles collapsed against x/a, and against x/a with h/a.
void collapse_profiles(Series& s) {
  std::vector<double> openings;
  std::vector<std::vector<double>> xs, hs, herrs;
  for (const Point* p : s.points) {
    std::vector<double> x, h, he;
    for (std::size_t b = 0; b < p->exit_x.size(); ++b)
      if (std::isfinite(p->exit_h[b])) {
        x.push_back(p->exit_x[b]);
        h.push_back(p->exit_h[b]);
        he.push_back(p->exit_h_err[b]);
      }
    if (x.empty()) continue;
    openings.push_back(p->opening);
    xs.push_back(x);
    hs.push_back(h);
    herrs.push_back(he);
  }
  // Per-bin errors from a handful of seeds are themselves so uncertain that a
  // near-zero one takes over a weighted fit: weight only with at least
  // kMinSeedsForBinWeights seeds at every opening and an error in every bin;
  // otherwise fit unweighted (the quality is then the residual variance).
  constexpr int kMinSeedsForBinWeights = 5;
  bool all_err = s.n_seeds >= kMinSeedsForBinWeights;
  for (const auto& he : herrs)
    for (double e : he) all_err = all_err && e > 0;
  if (!all_err)
    for (auto& he : herrs) he.clear();
  // Named by scale_h in the outputs even when not fitted (no exit profiles).
  s.collapse_xh.scale_h = true;
  try {
    if (openings.size() < 1) throw std::invalid_argument("no exit profiles");
    s.collapse_x = collapse_exit_profiles(openings, xs, hs, herrs, false);
    s.collapse_xh = collapse_exit_profiles(openings, xs, hs, herrs, true);
  } catch (const std::exception& e) {
    s.collapse_note = std::string("not fitted: ") + e.what();
  }
}

// exponents.csv: gamma per series, with the series' other axes as columns.
void write_exponents_csv(const fs::path& out, const StudyAnalysis& a) {
  std::ostringstream csv;
  csv << "mu_wall,gamma,gamma_err,n_openings,n_seeds";
  std::vector<std::string> extra;
  if (!a.series_order.empty())
    for (const auto& [axis, v] : a.series.at(a.series_order.front()).settings)
      if (axis != "hopper.mu_wall") extra.push_back(axis);
  for (const auto& e : extra) csv << "," << e;
  csv << "\n";
  for (const std::string& sk : a.series_order) {
    const Series& s = a.series.at(sk);
    const bool ok = !s.power.params.empty();
    char buf[256];
    std::snprintf(buf, sizeof buf, ",%.17g,%.17g,%d,%d", ok ? s.power.param("gamma") : NAN,
                  ok ? s.power.error("gamma") : NAN, ok ? s.power.points : 0, s.n_seeds);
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

std::string mean_cell(const MeanSem& m) { return m.n ? fmt(m.mean) + " ± " + fmt(m.sem, 2) : "-"; }

void md_points_table(std::ostringstream& md, const StudyAnalysis& a) {
  md << "## Flow rate per sweep point (mean ± standard error over seeds)\n\n";
  md << "| point | a | seeds | W (spheres/tau) | packing fraction |\n|---|---|---|---|---|\n";
  for (const std::string& pk : a.point_order) {
    const Point& p = a.points.at(pk);
    md << "| " << point_label(p) << " | " << fmt(p.opening) << " | " << p.w.n << " | " << fmt(p.w.mean)
       << " ± " << fmt(p.w.sem, 2) << " | " << mean_cell(p.phi) << " |\n";
  }
}

void md_fit_tables(std::ostringstream& md, const StudyAnalysis& a) {
  md << "\n## Power law W = C (a - d)^gamma\n\n| series | gamma | C | openings | seeds | reduced chi2 | "
        "note |\n"
        "|---|---|---|---|---|---|---|\n";
  for (const std::string& sk : a.series_order) {
    const Series& s = a.series.at(sk);
    md << "| " << s.label << " | " << fit_cell(s.power, "gamma") << " | " << fit_cell(s.power, "C") << " | "
       << s.power.points << " | " << s.n_seeds << " | " << fmt(s.power.reduced_chi2(), 3) << " | "
       << s.power_note << " |\n";
  }
  md << "\n## Beverloo W = W0 (a - k d)^(3/2)\n\n| series | W0 | k | reduced chi2 | note "
        "|\n|---|---|---|---|---|\n";
  for (const std::string& sk : a.series_order) {
    const Series& s = a.series.at(sk);
    md << "| " << s.label << " | " << fit_cell(s.beverloo, "W0") << " | " << fit_cell(s.beverloo, "k")
       << " | " << fmt(s.beverloo.reduced_chi2(), 3) << " | " << s.beverloo_note << " |\n";
  }
  md << "\n## Packing fraction phi = B (1 - C exp(-a/L))\n\n| series | B | C | L | reduced chi2 | note |\n"
        "|---|---|---|---|---|---|\n";
  for (const std::string& sk : a.series_order) {
    const Series& s = a.series.at(sk);
    md << "| " << s.label << " | " << fit_cell(s.packing, "B") << " | " << fit_cell(s.packing, "C") << " | "
       << fit_cell(s.packing, "L") << " | " << fmt(s.packing.reduced_chi2(), 3) << " | " << s.packing_note
       << " |\n";
  }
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
        "quality | note |\n"
        "|---|---|---|---|---|---|\n";
  for (const std::string& sk : a.series_order) {
    const Series& s = a.series.at(sk);
    for (const ProfileCollapse* c : {&s.collapse_x, &s.collapse_xh}) {
      md << "| " << s.label << " | " << (c->scale_h ? "x/a, h/a" : "x/a") << " | ";
      for (std::size_t i = 0; i < c->parabola.params.size(); ++i)
        md << (i ? ", " : "") << fmt(c->parabola.params[i]);
      md << " | ";
      for (std::size_t i = 0; i < c->exponential.params.size(); ++i)
        md << (i ? ", " : "") << fmt(c->exponential.params[i]);
      md << " | " << fmt(c->quality, 3) << " | " << s.collapse_note << " |\n";
    }
  }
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
  md_stress_table(md, a);
  md_collapse_table(md, a);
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
  if (!p.stress_y.empty()) {
    f.write(pg + "/stress_y", p.stress_y);
    f.write(pg + "/stress_yy", p.stress_yy);
    f.attr(pg, "janssen_S", p.janssen_S.n ? p.janssen_S.mean : NAN);
    f.attr(pg, "janssen_S_sem", p.janssen_S.n ? p.janssen_S.sem : NAN);
    f.attr(pg, "janssen_lambda", p.janssen_lambda.n ? p.janssen_lambda.mean : NAN);
    f.attr(pg, "janssen_lambda_sem", p.janssen_lambda.n ? p.janssen_lambda.sem : NAN);
  }
}

// study.h5 /series/<si>: the series' W(a), phi(a), fits, collapses and points.
void write_series_h5(h5::File& f, const std::string& g, const Series& s) {
  f.group(g);
  f.attr(g, "label", s.label);
  f.attr(g, "mu_wall", s.mu_wall);
  f.attr(g, "diameter", s.diameter);
  f.attr(g, "n_seeds", static_cast<std::int64_t>(s.n_seeds));
  std::vector<double> a, w, werr, phi, phierr, n;
  for (const Point* p : s.points) {
    a.push_back(p->opening);
    w.push_back(p->w.mean);
    werr.push_back(p->w.sem);
    phi.push_back(p->phi.n ? p->phi.mean : NAN);
    phierr.push_back(p->phi.n ? p->phi.sem : NAN);
    n.push_back(p->w.n);
  }
  f.write(g + "/opening", a);
  f.write(g + "/flow_rate", w);
  f.write(g + "/flow_rate_sem", werr);
  f.write(g + "/packing_fraction", phi);
  f.write(g + "/packing_fraction_sem", phierr);
  f.write(g + "/seeds", n);
  write_fit_attrs(f, g + "/power_law", s.power, s.power_note);
  write_fit_attrs(f, g + "/beverloo", s.beverloo, s.beverloo_note);
  write_fit_attrs(f, g + "/packing_fit", s.packing, s.packing_note);
  for (const ProfileCollapse* c : {&s.collapse_x, &s.collapse_xh}) {
    const std::string cg = g + (c->scale_h ? "/collapse_xh" : "/collapse_x");
    f.group(cg);
    f.write(cg + "/X", c->X);
    f.write(cg + "/H", c->H);
    std::vector<double> oi(c->opening_index.begin(), c->opening_index.end());
    f.write(cg + "/opening_index", oi);
    f.attr(cg, "quality", c->quality);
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
