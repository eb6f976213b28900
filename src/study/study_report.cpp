// The study analysis' outputs (host only): exponents.csv, fits.md, study.h5 and
// study.json from the grouped, averaged and fitted records of study_analysis.cpp
// (docs/study.md "Analysis and outputs", docs/study-fits.md).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <sstream>

#include "kdem/h5.hpp"
#include "kdem/io.hpp"
#include "study/study_analysis.hpp"
#include "study/study_names.hpp"

namespace fs = std::filesystem;

namespace kdem::study_analysis {

using namespace detail;  // src/study/study_names.hpp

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

// Beverloo's law per series: the slot's (3/2) and, for circular orifices, the
// 5/2 law with the bulk packing and Beverloo's constant C.
void md_beverloo_tables(std::ostringstream& md, const StudyAnalysis& a) {
  for (const Orifice kind : {Orifice::Slot, Orifice::Circle}) {
    std::vector<const Series*> of_kind;
    for (const std::string& sk : a.series_order)
      if (a.series.at(sk).orifice == kind) of_kind.push_back(&a.series.at(sk));
    if (of_kind.empty()) continue;
    if (kind == Orifice::Slot) {
      md << "\n## Beverloo W = W0 (a - k d)^(3/2)\n\n| series | W0 | k | reduced chi2 | note "
            "|\n|---|---|---|---|---|\n";
      for (const Series* s : of_kind)
        md << "| " << s->label << " | " << fit_cell(s->beverloo, "W0") << " | " << fit_cell(s->beverloo, "k")
           << " | " << fmt(s->beverloo.reduced_chi2(), 3) << " | " << s->beverloo_note << " |\n";
      continue;
    }
    md << "\n## Beverloo W = W0 (D - k d)^(5/2), circular orifice: C = W0 pi d^3 / (6 phi_b sqrt(g)), "
          "i.e. W = C rho_b sqrt(g) (D - k d)^(5/2) in mass\n\n| series | W0 | k | phi_b (bulk, seeds) | C | "
          "reduced chi2 | note |\n|---|---|---|---|---|---|---|\n";
    for (const Series* s : of_kind)
      md << "| " << s->label << " | " << fit_cell(s->beverloo, "W0") << " | " << fit_cell(s->beverloo, "k")
         << " | " << mean_cell(s->bulk_phi) << " (" << s->bulk_phi.n << ") | "
         << (std::isfinite(s->beverloo_C) ? fmt(s->beverloo_C) + " ± " + fmt(s->beverloo_C_err, 2) : "-")
         << " | " << fmt(s->beverloo.reduced_chi2(), 3) << " | " << s->beverloo_note << " |\n";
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
  md_beverloo_tables(md, a);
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
        "pooled errors. Right errors hold it in P(|Z| < 1/sqrt(1 - 2/S)) of the pairs (74% at S = 10, 92% at "
        "S = 3).\n\n"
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
  if (s.orifice == Orifice::Circle) {
    f.attr(g, "orifice", std::string(orifice_name(s.orifice)));
    f.attr(g + "/beverloo", "exponent", 2.5);
    f.attr(g, "bulk_packing", s.bulk_phi.n ? s.bulk_phi.mean : NAN);
    f.attr(g, "bulk_packing_sem", s.bulk_phi.n ? s.bulk_phi.sem : NAN);
    f.attr(g + "/beverloo", "C", s.beverloo_C);
    f.attr(g + "/beverloo", "C_err", s.beverloo_C_err);
  }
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
    if (s.orifice == Orifice::Circle) {
      e["orifice"] = orifice_name(s.orifice);
      e["beverloo"]["exponent"] = 2.5;
      e["beverloo"]["C"] = std::isfinite(s.beverloo_C) ? nlohmann::json(s.beverloo_C) : nlohmann::json();
      e["beverloo"]["C_err"] =
          std::isfinite(s.beverloo_C_err) ? nlohmann::json(s.beverloo_C_err) : nlohmann::json();
      e["bulk_packing"] = s.bulk_phi.n ? nlohmann::json(s.bulk_phi.mean) : nlohmann::json();
    }
    e["packing"] = fit_json(s.packing, s.packing_note);
    ser.push_back(e);
  }
  j["series"] = ser;
  write_file_atomic((out / "study.json").string(), j.dump(2) + "\n");
}

}  // namespace kdem::study_analysis
