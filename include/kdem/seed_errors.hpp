// Errors of seed means that hold with few seeds, and the resampling check that
// chooses between error models (docs/study-fits.md "Errors with few seeds").
// Host code on the fits of fits.hpp; no Kokkos, no Eigen in the interface.
//
// With n seeds a point's standard error of the mean has n - 1 degrees of freedom:
// at two seeds it is one absolute difference, and two seeds that agree by chance
// give a point an error near zero that then dominates a weighted fit. The pooled
// model measures the seed-to-seed scatter of a whole series in units of a per-run
// scale u (a run's own error, or a number proportional to its scatter), so that
// its estimate has sum_j (n_j - 1) degrees of freedom instead of n_j - 1.
#pragma once

#include <functional>
#include <string>
#include <vector>

#include "kdem/fits.hpp"

namespace kdem {

// Per point j of one series: the mean over its runs, the plain standard error of
// the mean (mean_sem), and the pooled model's error
//   err_j = u_j sqrt(max(r^2, f) / n_j),  r^2 = sum_j sum_i ((x_ij - m_j) / u_j)^2 / dof,
// with u_j the rms of the runs' scales at j, dof = sum_j (n_j - 1), and f = 1 when
// the scales are the runs' own errors (a run's value scatters at least by its own
// error, so the seed scatter is floored there) or 0 when they are a shape only.
// Empty `scales` pools the relative scatter (u_j = |m_j|, no floor). Without any
// degree of freedom (one run per point) nothing is known of the seed-to-seed
// scatter: every err is 0, which the fits read as "unweighted".
struct PointErrors {
  std::vector<double> mean, sem, err;
  std::vector<int> n;
  double ratio = 0;  // r: the pooled seed scatter in units of u (NaN without dof)
  int dof = 0;
};
// Throws std::invalid_argument (naming the point) for a point without values,
// non-finite values, scales that do not match the values, or a scale that is not
// finite and > 0.
PointErrors pooled_point_errors(const std::vector<std::vector<double>>& values,
                                const std::vector<std::vector<double>>& scales, bool scales_are_own_errors);

// Errors usable as a fit's weights: `err` when every one is finite and > 0, else
// none (empty: the fit is unweighted).
std::vector<double> weights_or_none(const std::vector<double>& err);

// The error models that the study reports side by side.
enum class ErrorModel {
  Sem,        // each point's own standard error over its seeds (mean_sem)
  Pooled,     // pooled_point_errors (the headline)
  Unweighted  // no point errors: the fit's errors from its own residuals (chi2/dof)
};
const char* error_model_name(ErrorModel m);

// A fit of one series from its point means and errors (errors empty: unweighted).
using SeriesFit = std::function<FitResult(const std::vector<double>& y, const std::vector<double>& y_err)>;

// The resampling check: for every k-subset of a series' S seeds (values[j][s] and
// scales[j][s] of point j and seed s; every point has all S seeds), the series is
// fitted over those seeds alone with each error model, and counted as holding when
// |p_k - p_all| <= z err_k for parameter `param`, with p_all the fit over all S
// seeds with the pooled model. Subsets whose fit throws or gives no finite error
// are counted as not held. A subset shares k of the reference's S seeds, so for a
// model whose errors are right the rate of |p_k - p_all| <= err_k is about the
// normal probability of |Z| <= 1 / sqrt(1 - k/S) (74% for k = 2, S = 10).
struct Coverage {
  ErrorModel model = ErrorModel::Pooled;
  int subsets = 0, held_1 = 0, held_2 = 0;  // within 1 and 2 errors
  double median_error = 0;                  // median err_k over the subsets
};
struct CoverageCheck {
  std::string param;
  int seeds = 0, k = 0;
  double reference = 0, reference_error = 0;
  std::vector<Coverage> models;  // Sem, Pooled, Unweighted
};
CoverageCheck seed_coverage(const std::vector<std::vector<double>>& values,
                            const std::vector<std::vector<double>>& scales, bool scales_are_own_errors,
                            const SeriesFit& fit, const std::string& param, int k);

}  // namespace kdem
