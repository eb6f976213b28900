// Host side of the coarse-grained slab stress (docs/hopper.md, "Stress"): the
// free-surface estimate of one sample and the Janssen fit of sigma_yy.
//
// The fit is named fit_janssen_profile (not fit_janssen) so that it does not clash
// with the general fit of that name planned for include/kdem/fits.hpp.
#pragma once

#include <vector>

namespace kdem {

// Height of the pile's mass-equivalent flat free surface in one sample: y0 + h times
// the number of "full" slabs, sum_k M_k / M_bulk, where M_k is the mobile mass in
// slab k and M_bulk the median of the non-empty slabs' masses (the dense bulk,
// for a pile more than a few slabs high). A crater or a few bouncing spheres move
// it only by the mass they displace. y0 when the slabs are empty.
double surface_height(const std::vector<double>& slab_mass, double y0, double h);

struct JanssenFit {
  // Converged on at least 3 points with finite errors and lambda below 10 times the
  // depth range of the points (beyond that no saturation was seen).
  bool ok = false;
  double S = 0, S_err = 0;            // saturation stress
  double lambda = 0, lambda_err = 0;  // screening length
  int points = 0;
  double rms = 0;  // root-mean-square residual
};

// Least-squares fit (Eigen's Levenberg-Marquardt, analytic Jacobian) of
//   sigma(y) = (1/Ns) sum_s S (1 - exp(-(Y_s - y) / lambda)) [y < Y_s]
// to the points (y_k, sigma_k) with y_k >= y_min (nonfinite sigma skipped): the
// Janssen profile S (1 - exp(-depth / lambda)), depth = Y_s - y, averaged over the
// free-surface heights Y_s of the samples that went into the time average. One
// surface gives the plain profile. Errors: sqrt of the diagonal of
// s^2 (J^T J)^-1 with s^2 the residual variance (n - 2 degrees of freedom).
JanssenFit fit_janssen_profile(const std::vector<double>& y, const std::vector<double>& sigma,
                               const std::vector<double>& surfaces, double y_min);

}  // namespace kdem
