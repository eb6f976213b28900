// Host-side analysis of hopper measurements: fits and unit conversions.
#pragma once

#include "kdem/scene.hpp"

#include <cstdint>
#include <vector>

namespace kdem {

struct LineFit {
  double slope = 0, intercept = 0;
  double slope_err = 0, intercept_err = 0;  // standard errors (ordinary least squares)
  int points = 0;
};

// Least-squares line y = intercept + slope x (Eigen, QR). slope_err is the usual
// OLS standard error, sqrt(s^2 / Sxx) with s^2 the residual variance (n - 2 dof).
LineFit fit_line(const std::vector<double>& x, const std::vector<double>& y);

// Flow rate from N(t): the line fitted over the samples whose fill fraction
// N/N0 lies in [to, from] (the steady window). W = -slope (particles per tau).
struct FlowFit {
  double rate = 0, rate_err = 0;  // particles / tau
  double t_begin = 0, t_end = 0;  // the window used
  int points = 0;
};
FlowFit fit_flow_rate(const std::vector<double>& t, const std::vector<double>& n, double n0, double from, double to);

// (dN/dt)_i = (N_{i+1} - N_{i-1}) / (t_{i+1} - t_{i-1}); ends one-sided.
std::vector<double> central_derivative(const std::vector<double>& t, const std::vector<double>& n);

// Reduced units (d = 1, m = 1, g = 1) to SI: one sphere's mass in grams and the
// time unit tau = sqrt(d / g) in seconds.
double sphere_mass_g(const PhysicalConfig& phys);
double tau_seconds(const PhysicalConfig& phys);
// particles/tau -> g/s for spheres of reduced mass m_reduced (1 in the study).
double rate_g_per_s(double particles_per_tau, const PhysicalConfig& phys);

}  // namespace kdem
