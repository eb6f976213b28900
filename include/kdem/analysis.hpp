// Host-side analysis of hopper measurements: fits and unit conversions.
#pragma once

#include <cstdint>
#include <vector>

#include "kdem/scene.hpp"

namespace kdem {

struct LineFit {
  double slope = 0, intercept = 0;
  double slope_err = 0, intercept_err = 0;  // standard errors (ordinary least squares)
  int points = 0;
};

// Least-squares line y = intercept + slope x (Eigen, QR). slope_err is the usual
// OLS standard error, sqrt(s^2 / Sxx) with s^2 the residual variance (n - 2 dof).
LineFit fit_line(const std::vector<double>& x, const std::vector<double>& y);

// The steady window of a drain: the samples with fill fraction N/N0 >= to that
// are past the start-up transient, i.e. N/N0 <= from or (after > 0) at least
// `after` tau into the drain. N(t) never rises, so the window is one stretch.
inline bool in_steady_window(double frac, double t, double from, double to, double after) {
  return frac >= to && (frac <= from || (after > 0 && t >= after));
}

// Flow rate from N(t): the line fitted over the samples in the steady window
// (in_steady_window; t is the time since the drain started). W = -slope
// (particles per tau).
struct FlowFit {
  double rate = 0;                // particles / tau (OLS slope)
  double rate_err = 0;            // batch-means standard error (flow_rate_batch_means)
  double rate_err_ols = 0;        // the OLS slope error (too small: the samples are correlated)
  int batches = 0;                // batches behind rate_err (0: too few samples, rate_err NaN)
  double t_begin = 0, t_end = 0;  // the window used
  int points = 0;
};
FlowFit fit_flow_rate(const std::vector<double>& t, const std::vector<double>& n, double n0, double from,
                      double to, int batches = 10, double after = 0);

// Batch means for the rate of a falling count N(t) (samples in time order): the
// samples' intervals are split into `batches` runs of consecutive intervals (as
// equal as the count allows, fewer when there are fewer intervals), each run's
// rate is (N_first - N_last) / (t_last - t_first), and the standard error is
// their sample standard deviation / sqrt(runs). Runs much longer than the flow's
// correlation time are nearly independent, so unlike the OLS error this one does
// not assume independent samples. err is NaN with fewer than 4 runs.
struct BatchMeans {
  double rate = 0, err = 0;
  int batches = 0;
};
BatchMeans flow_rate_batch_means(const std::vector<double>& t, const std::vector<double>& n, int batches);

// The velocity field's bulk speed and its 10% / 50% curves (docs/hopper.md,
// "Velocity field"). speed and count are ny x nx, row-major, cells of side
// `cell` from y = 0. The bulk band is 1.5 a <= y < 2.5 a (clipped to the field);
// it is in the pile when its mean count per cell is at least half the densest
// row's; otherwise (a pile too low for the band: the band would sit at the free
// surface) band_in_pile is false and the bulk speed and curves are NaN.
struct SpeedCurves {
  double bulk_speed = 0;
  bool band_in_pile = false;
  double band_occupancy = 0;  // band's mean count per cell / the densest row's
  std::vector<double> curve_x, curve10, curve50;
};
SpeedCurves speed_curves(const std::vector<double>& speed, const std::vector<double>& count, int nx, int ny,
                         double cell, double opening);

// (dN/dt)_i = (N_{i+1} - N_{i-1}) / (t_{i+1} - t_{i-1}); ends one-sided.
std::vector<double> central_derivative(const std::vector<double>& t, const std::vector<double>& n);

// Reduced units (d = 1, m = 1, g = 1) to SI: one sphere's mass in grams and the
// time unit tau = sqrt(d / g) in seconds.
double sphere_mass_g(const PhysicalConfig& phys);
double tau_seconds(const PhysicalConfig& phys);
// particles/tau -> g/s for spheres of reduced mass m_reduced (1 in the study).
double rate_g_per_s(double particles_per_tau, const PhysicalConfig& phys);

}  // namespace kdem
