// The study analysis' records shared by its two halves (host only): reading,
// averaging and fitting (study_analysis.cpp), and writing exponents.csv, fits.md,
// study.h5 and study.json (study_report.cpp). Private to kdem_study_spec.
#pragma once

#include <cmath>
#include <cstdint>
#include <filesystem>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "kdem/analysis.hpp"
#include "kdem/fits.hpp"
#include "kdem/io.hpp"
#include "kdem/runtime_info.hpp"
#include "kdem/seed_errors.hpp"
#include "kdem/study.hpp"

namespace kdem::study_analysis {

struct ReplicaResult {
  const StudyReplica* rep = nullptr;
  bool ok = false;
  std::string status;
  double w = 0, w_err = 0, phi = NAN, phi_std = NAN, wall_seconds = 0, particle_steps_per_second = 0;
  double phi_above = NAN, phi_above_std = NAN, exit_speed = NAN,
         exit_speed_centre = NAN;  // kdem 2026-12-24 on
  double bulk_phi = NAN;           // the pile's body at the drain start (kdem 2026-12-25 on)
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

struct Series {
  std::string label;                                          // e.g. "mu_wall=0.3"
  std::vector<std::pair<std::string, std::string>> settings;  // the series' axes
  std::vector<Point*> points;                                 // sorted by opening
  double mu_wall = 0, diameter = 1, g = 1;
  Orifice orifice = Orifice::Slot;  // Beverloo's exponent: 3/2 for the slot, 5/2 for the orifice
  int n_seeds = 0;
  // The circular orifice: the bulk packing over the series' runs and Beverloo's
  // constant C = W0 pi d^3 / (6 phi_b sqrt(g)) (W = C rho_b sqrt(g) (D - k d)^(5/2)).
  MeanSem bulk_phi;
  double beverloo_C = NAN, beverloo_C_err = NAN;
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

// A table cell: "-" where a fit gave no number.
inline std::string fmt(double v, int digits = 4) { return std::isfinite(v) ? format_g(v, digits) : "-"; }

// The outputs of an analysis (study_report.cpp), each written whole, then renamed.
void write_exponents_csv(const std::filesystem::path& out, const StudyAnalysis& a);
void write_fits_md(const Study& st, const std::filesystem::path& out, const StudyAnalysis& a);
void write_study_h5(const Study& st, const std::filesystem::path& out, const StudyAnalysis& a);
void write_study_json(const Study& st, const std::filesystem::path& out, const StudyAnalysis& a,
                      const RuntimeInfo& info);

}  // namespace kdem::study_analysis
