// Host-side fits for the hopper study (docs/study-fits.md): flow-rate scaling,
// packing fraction, exit profiles and their collapse, Janssen stress saturation,
// and seed averages. Linear models are solved with Eigen's QR, nonlinear ones with
// Eigen's Levenberg-Marquardt (unsupported/Eigen/LevenbergMarquardt); no Kokkos.
//
// Errors: every fit takes per-point standard errors. If they are all zero (or the
// vector is empty) the fit is unweighted and the parameter errors are scaled by
// the residual variance chi2/dof; otherwise the weights are 1/err^2 and the errors
// are the unscaled sqrt(diag((J^T W J)^-1)). Bad input (size mismatch, non-finite
// values, negative errors, some errors zero and others not, fewer points than
// parameters + 1) throws std::invalid_argument.
#pragma once

#include <string>
#include <vector>

namespace kdem {

// Parameter estimates with standard errors from the (weighted) covariance.
struct FitResult {
  std::vector<std::string> names;
  std::vector<double> params, errors;
  std::vector<double> covariance;  // row-major params.size()^2, scaled like errors
  double chi2 = 0;                 // weighted residual sum of squares (unweighted: plain RSS)
  int points = 0, dof = 0;         // points used; dof = points - params
  bool weighted = false;           // false: no errors given, errors scaled by chi2/dof
  bool converged = false;
  std::string message;  // why not converged, skipped points, solver notes

  double reduced_chi2() const { return dof > 0 ? chi2 / dof : 0.0; }
  // The value (or error) of the parameter called name; throws std::out_of_range.
  double param(const std::string& name) const;
  double error(const std::string& name) const;
};

// Power law W = C (a - d)^gamma (one wall friction): weighted linear least squares
// on log W = log C + gamma log(a - d) with sigma_logW = W_err / W. Params: gamma, C
// (C's error from log C's by the delta method: err_C = C err_logC); chi2 is in log
// space. Points with a - d <= 0 or W <= 0 are skipped and named in message.
FitResult fit_power_law(const std::vector<double>& a_minus_d, const std::vector<double>& w,
                        const std::vector<double>& w_err);

// Beverloo: W = W0 (a - k d)^n, n = 3/2 for a slot of width a (the default) or
// 5/2 for a circular orifice of diameter a, nonlinear weighted least squares,
// started from the weighted line W^(1/n) = W0^(1/n) (a - k d) (exact for the
// model). Parameter values with a - k d <= 0 at any opening are outside the model
// and never accepted. Params: W0, k.
FitResult fit_beverloo(const std::vector<double>& a, const std::vector<double>& w,
                       const std::vector<double>& w_err, double d, double exponent = 1.5);

// Packing fraction at the opening: phi = B (1 - C exp(-a / L)), L > 0. Params: B, C, L.
FitResult fit_packing(const std::vector<double>& a, const std::vector<double>& phi,
                      const std::vector<double>& phi_err);

// Exit profiles on collapsed coordinates X = x/a (H = h/a when scaled).
// Parabola H = p0 + p1 X + p2 X^2 (linear). Params: p0, p1, p2.
FitResult fit_parabola(const std::vector<double>& X, const std::vector<double>& H,
                       const std::vector<double>& H_err);
// H = A (1 - B exp(-C (|X| - 1))) (nonlinear; C of either sign). Params: A, B, C.
FitResult fit_exit_exponential(const std::vector<double>& X, const std::vector<double>& H,
                               const std::vector<double>& H_err);

// Exit profiles of several openings collapsed onto X = x/a and H = h/a (scale_h)
// or H = h, with H_err scaled like H, and both fits over all collapsed points.
// quality = parabola.reduced_chi2(): about 1 when every opening's profile lies on
// one parabola within its errors, much larger when the profiles do not collapse
// (or the parabola does not describe them). Without errors it is the parabola's
// residual variance in units of H^2, not a dimensionless number.
struct ProfileCollapse {
  std::vector<double> X, H, H_err;
  std::vector<int> opening_index;  // which opening each collapsed point came from
  FitResult parabola, exponential;
  double quality = 0;
  bool scale_h = false;
};
// x[i], h[i] (and h_err[i]) are the bins of opening openings[i]; h_err may be empty
// (no errors at all). Openings must be > 0.
ProfileCollapse collapse_exit_profiles(const std::vector<double>& openings,
                                       const std::vector<std::vector<double>>& x,
                                       const std::vector<std::vector<double>>& h,
                                       const std::vector<std::vector<double>>& h_err, bool scale_h);

// Janssen saturation of the vertical stress with depth z below the free surface:
// sigma_yy(z) = S (1 - exp(-z / lambda)), lambda > 0. Params: S, lambda.
FitResult fit_janssen(const std::vector<double>& depth, const std::vector<double>& sigma,
                      const std::vector<double>& sigma_err);

// Mean and standard error of the mean over seeds: sample std (n - 1) / sqrt(n),
// 0 for n = 1. Throws std::invalid_argument for no values or non-finite ones.
struct MeanSem {
  double mean = 0, sem = 0;
  int n = 0;
};
MeanSem mean_sem(const std::vector<double>& values);

}  // namespace kdem
