// The study's fits (docs/study-fits.md) recover the parameters of data generated
// from their own models: exactly without noise, and with seeded Gaussian noise
// within their reported errors, which must match the scatter over many noise
// realisations (a test of the error estimates, not only of the estimates).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <functional>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include "kdem/fits.hpp"
#include "kdem/seed_errors.hpp"

namespace {

using kdem::FitResult;

std::vector<double> range(double lo, double hi, double step) {
  std::vector<double> v;
  for (double x = lo; x <= hi + 1e-9 * step; x += step) v.push_back(x);
  return v;
}

std::vector<double> sample(const std::vector<double>& x, const std::function<double(double)>& f) {
  std::vector<double> y;
  for (double v : x) y.push_back(f(v));
  return y;
}

void expect_params(const FitResult& f, const std::vector<double>& truth, double rel) {
  ASSERT_TRUE(f.converged) << f.message;
  ASSERT_EQ(f.params.size(), truth.size());
  for (std::size_t i = 0; i < truth.size(); ++i)
    EXPECT_NEAR(f.params[i], truth[i], rel * std::abs(truth[i])) << f.names[i];
}

// Fits `reps` noise realisations (fit draws its own noise from rng). Each one must
// lie within 3 reported errors of the truth (allowing 2.5% outliers: unweighted errors
// follow a t distribution, with heavier tails), the
// scatter of each parameter must agree with its rms reported error within tol, and
// the mean must show no bias beyond the statistics.
void check_error_estimates(const std::function<FitResult(std::mt19937_64&)>& fit,
                           const std::vector<double>& truth, int reps = 400, double tol = 0.2) {
  std::mt19937_64 rng(20240611);
  const std::size_t p = truth.size();
  std::vector<double> sum(p, 0), sum2(p, 0), err2(p, 0);
  std::vector<int> outside(p, 0);
  std::vector<std::string> names;
  for (int r = 0; r < reps; ++r) {
    const FitResult f = fit(rng);
    if (r == 0) names = f.names;
    ASSERT_TRUE(f.converged) << "realisation " << r << ": " << f.message;
    for (std::size_t i = 0; i < p; ++i) {
      ASSERT_TRUE(std::isfinite(f.errors[i]) && f.errors[i] > 0) << f.names[i];
      if (r == 0) {
        EXPECT_NEAR(f.params[i], truth[i], 3 * f.errors[i]) << f.names[i] << " (first realisation)";
      }
      outside[i] += std::abs(f.params[i] - truth[i]) > 3 * f.errors[i];
      sum[i] += f.params[i];
      sum2[i] += f.params[i] * f.params[i];
      err2[i] += f.errors[i] * f.errors[i];
    }
  }
  for (std::size_t i = 0; i < p; ++i) {
    const double mean = sum[i] / reps;
    const double scatter = std::sqrt((sum2[i] - reps * mean * mean) / (reps - 1));
    const double reported = std::sqrt(err2[i] / reps);
    EXPECT_NEAR(scatter / reported, 1.0, tol)
        << names[i] << ": scatter " << scatter << ", reported " << reported;
    EXPECT_NEAR(mean, truth[i], 0.3 * reported) << names[i] << " biased";
    EXPECT_LE(outside[i], reps / 40) << names[i] << ": too many fits beyond 3 sigma";
  }
}

// y + N(0, sigma) per point.
std::vector<double> noisy(const std::vector<double>& y, const std::vector<double>& sigma,
                          std::mt19937_64& rng) {
  std::normal_distribution<double> n01(0.0, 1.0);
  std::vector<double> out(y);
  for (std::size_t i = 0; i < y.size(); ++i) out[i] += sigma[i] * n01(rng);
  return out;
}

using Fit = std::function<FitResult(const std::vector<double>&, const std::vector<double>&,
                                    const std::vector<double>&)>;

// Data y = model(x) with errors sigma(y): exact data give `truth` to `rel`, both
// unweighted and weighted; with N(0, sigma) noise, check_error_estimates.
void check_model(const Fit& fit, const std::vector<double>& x, const std::function<double(double)>& model,
                 const std::function<double(double)>& sigma_of, const std::vector<double>& truth,
                 double rel) {
  const std::vector<double> y = sample(x, model), sigma = sample(y, sigma_of);
  const FitResult unweighted = fit(x, y, {});
  expect_params(unweighted, truth, rel);
  EXPECT_FALSE(unweighted.weighted);
  EXPECT_EQ(unweighted.points, static_cast<int>(x.size()));
  EXPECT_EQ(unweighted.dof, static_cast<int>(x.size() - truth.size()));
  const FitResult weighted = fit(x, y, sigma);
  expect_params(weighted, truth, rel);
  EXPECT_TRUE(weighted.weighted);
  check_error_estimates([&](std::mt19937_64& rng) { return fit(x, noisy(y, sigma, rng), sigma); }, truth);
}

// --- power law -----------------------------------------------------------------

TEST(PowerLaw, RecoversParameters) {
  check_model(
      kdem::fit_power_law, range(5, 21, 2), [](double v) { return 2.3 * std::pow(v, 1.6); },
      [](double w) { return 0.03 * w; }, {1.6, 2.3}, 1e-10);
}

// Weighted line through (log x, log W) = (0, 0), (1, 1), (2, 3) with sigma_logW =
// 1, 1, 0.5 (weights 1, 1, 4): S = 6, Sx = 9, Sxx = 17, Sy = 13, Sxy = 25,
// Delta = S Sxx - Sx^2 = 21; gamma = (S Sxy - Sx Sy) / Delta = 11/7,
// log C = (Sy - gamma Sx) / S = -4/21, var(gamma) = S / Delta = 2/7,
// var(log C) = Sxx / Delta = 17/21; residuals 4/21, -8/21, 1/21, chi2 = 4/21.
TEST(PowerLaw, WeightedThreePointsByHand) {
  const double e = std::exp(1.0);
  const std::vector<double> x = {1, e, e * e}, w = {1, e, e * e * e};
  const std::vector<double> w_err = {1 * w[0], 1 * w[1], 0.5 * w[2]};
  const FitResult f = kdem::fit_power_law(x, w, w_err);
  const double c = std::exp(-4.0 / 21);
  ASSERT_TRUE(f.converged);
  EXPECT_TRUE(f.weighted);
  EXPECT_NEAR(f.param("gamma"), 11.0 / 7, 1e-12);
  EXPECT_NEAR(f.param("C"), c, 1e-12);
  EXPECT_NEAR(f.error("gamma"), std::sqrt(2.0 / 7), 1e-12);
  EXPECT_NEAR(f.error("C"), c * std::sqrt(17.0 / 21), 1e-12);
  EXPECT_NEAR(f.chi2, 4.0 / 21, 1e-12);
  EXPECT_EQ(f.points, 3);
  EXPECT_EQ(f.dof, 1);
  // cov(log C, gamma) = -Sx / Delta = -9/21, so cov(gamma, C) = -9/21 C.
  EXPECT_NEAR(f.covariance[1], -9.0 / 21 * c, 1e-12);
  EXPECT_TRUE(f.message.empty()) << f.message;
}

TEST(PowerLaw, SkipsPointsOutsideTheLogAndSaysSo) {
  const double e = std::exp(1.0);
  const std::vector<double> x = {1, 0.0, e, e * e, 3.0}, w = {1, 2.0, e, e * e * e, -1.0};
  const std::vector<double> w_err = {1 * w[0], 0.1, 1 * w[2], 0.5 * w[3], 0.1};
  const FitResult f = kdem::fit_power_law(x, w, w_err);
  EXPECT_EQ(f.points, 3);
  EXPECT_NEAR(f.param("gamma"), 11.0 / 7, 1e-12);
  EXPECT_NE(f.message.find("skipped"), std::string::npos);
  EXPECT_NE(f.message.find("1, 4"), std::string::npos) << f.message;
}

// --- Beverloo ------------------------------------------------------------------

TEST(Beverloo, RecoversParameters) {
  const auto fit = [](const std::vector<double>& a, const std::vector<double>& w,
                      const std::vector<double>& e) { return kdem::fit_beverloo(a, w, e, 1.0); };
  check_model(
      fit, range(6, 22, 2), [](double a) { return 1.7 * std::pow(a - 1.4, 1.5); },
      [](double w) { return 0.02 * w; }, {1.7, 1.4}, 1e-8);
  // d enters only through k d.
  const std::vector<double> a = range(6, 22, 2);
  const std::vector<double> w2 = sample(a, [](double v) { return 1.7 * std::pow(v - 1.4 * 2.0, 1.5); });
  expect_params(kdem::fit_beverloo(a, w2, {}, 2.0), {1.7, 1.4}, 1e-8);
}

// The circular orifice's law: W = W0 (D - k d)^(5/2), recovered from exact and
// noisy data (the check_model cases), d again only through k d; a 3/2 fit of the
// same points is not it, and another exponent is refused.
TEST(Beverloo, RecoversTheFiveHalvesLawOfAnOrifice) {
  const auto fit = [](const std::vector<double>& a, const std::vector<double>& w,
                      const std::vector<double>& e) { return kdem::fit_beverloo(a, w, e, 1.0, 2.5); };
  check_model(
      fit, range(4, 10, 1), [](double a) { return 0.9 * std::pow(a - 1.4, 2.5); },
      [](double w) { return 0.02 * w; }, {0.9, 1.4}, 1e-8);
  const std::vector<double> a = range(4, 10, 1);
  const std::vector<double> w2 = sample(a, [](double v) { return 0.9 * std::pow(v - 1.4 * 0.5, 2.5); });
  expect_params(kdem::fit_beverloo(a, w2, {}, 0.5, 2.5), {0.9, 1.4}, 1e-8);
  const FitResult three_halves = kdem::fit_beverloo(a, w2, {}, 0.5);
  EXPECT_GT(three_halves.reduced_chi2(), 1e-6) << "a 3/2 law fits 5/2 data exactly";
  EXPECT_THROW(kdem::fit_beverloo(a, w2, {}, 0.5, 2.0), std::invalid_argument);
}

TEST(Beverloo, UndeterminedFitIsReportedNotNaN) {
  // No flow at any opening: W0 = 0 fits, and k is then undetermined.
  const FitResult f = kdem::fit_beverloo({6, 8, 10, 12}, {0, 0, 0, 0}, {}, 1.0);
  EXPECT_FALSE(f.converged);
  EXPECT_NE(f.message.find("singular"), std::string::npos) << f.message;
  for (double p : f.params) EXPECT_TRUE(std::isfinite(p));
}

TEST(Beverloo, StartStaysInsideTheModel) {
  // W^(2/3) against a extrapolates to zero above the smallest opening here (no
  // flow at a = 6 and 8, as if clogged), so the line's k = 6.8 would put a - k d < 0.
  const std::vector<double> a = {6, 8, 10, 12, 14};
  const std::vector<double> w = {0.001, 0.001, 30, 60, 90};
  // The best fit lies beyond the model: k stops at the edge a - k d -> 0, which
  // is reported as not converged rather than as a fit.
  const FitResult f = kdem::fit_beverloo(a, w, {}, 1.0);
  EXPECT_LT(f.param("k"), 6.0);
  for (double p : f.params) EXPECT_TRUE(std::isfinite(p));
  EXPECT_FALSE(f.converged);
  EXPECT_NE(f.message.find("smallest opening"), std::string::npos) << f.message;
}

// --- packing fraction ----------------------------------------------------------

double packing(double a) { return 0.82 * (1 - 0.5 * std::exp(-a / 5.0)); }

TEST(Packing, RecoversParameters) {
  check_model(
      kdem::fit_packing, range(4, 24, 1), packing, [](double) { return 0.002; }, {0.82, 0.5, 5.0}, 1e-8);
}

// --- exit profiles -------------------------------------------------------------

double exit_parabola(double X) { return 0.45 + 0.02 * X - 1.6 * X * X; }
double exit_exponential(double X) { return 0.1 * (1 - (-0.05) * std::exp(-4.0 * (std::abs(X) - 1))); }

TEST(ExitProfile, Parabola) {
  const std::vector<double> X = range(-0.5, 0.5, 0.05);
  check_model(
      kdem::fit_parabola, X, exit_parabola, [](double) { return 0.01; }, {0.45, 0.02, -1.6}, 1e-10);
  // Unweighted: the errors come from the residual scatter (chi2/dof), which must
  // estimate the noise it was never told.
  const std::vector<double> H = sample(X, exit_parabola), sigma(X.size(), 0.01);
  check_error_estimates([&](std::mt19937_64& rng) { return kdem::fit_parabola(X, noisy(H, sigma, rng), {}); },
                        {0.45, 0.02, -1.6});
}

TEST(ExitProfile, Exponential) {
  const std::vector<double> X = range(-0.5, 0.5, 0.025);
  check_model(
      kdem::fit_exit_exponential, X, exit_exponential, [](double) { return 0.003; }, {0.1, -0.05, 4.0}, 1e-8);
  // The same kind of profile written with the other sign of C: A (1 - B e^{-C t})
  // with C < 0 and B > 0 is centre-peaked too.
  const auto other = [](double v) { return 0.5 * (1 - 0.8 * std::exp(1.5 * (std::abs(v) - 1))); };
  expect_params(kdem::fit_exit_exponential(X, sample(X, other), {}), {0.5, 0.8, -1.5}, 1e-8);
}

// Exit profiles h = a f(x / a) + noise for openings 6..22, bins of 0.25.
struct Profiles {
  std::vector<double> openings;
  std::vector<std::vector<double>> x, h, h_err;
};
Profiles make_profiles(double h_power, std::mt19937_64& rng) {
  Profiles p;
  std::normal_distribution<double> n01(0.0, 1.0);
  for (double a = 6; a <= 22; a += 4) {
    p.openings.push_back(a);
    std::vector<double> x, h, e;
    for (double xb = -a / 2 + 0.125; xb < a / 2; xb += 0.25) {
      const double sigma = 0.05;
      x.push_back(xb);
      h.push_back(std::pow(a, h_power) * exit_parabola(xb / a) + sigma * n01(rng));
      e.push_back(sigma);
    }
    p.x.push_back(x);
    p.h.push_back(h);
    p.h_err.push_back(e);
  }
  return p;
}

TEST(ExitProfile, CollapseQuality) {
  std::mt19937_64 rng(7);
  const Profiles p = make_profiles(1.0, rng);
  const kdem::ProfileCollapse c = kdem::collapse_exit_profiles(p.openings, p.x, p.h, p.h_err, true);
  ASSERT_EQ(c.X.size(), c.H.size());
  ASSERT_EQ(c.X.size(), c.opening_index.size());
  EXPECT_EQ(c.opening_index.back(), static_cast<int>(p.openings.size()) - 1);
  EXPECT_DOUBLE_EQ(c.X[0], p.x[0][0] / 6.0);
  EXPECT_DOUBLE_EQ(c.H_err[0], 0.05 / 6.0);
  EXPECT_TRUE(c.scale_h);
  // About 300 points: reduced chi2 = 1 +- 0.08.
  EXPECT_NEAR(c.quality, 1.0, 0.3);
  EXPECT_DOUBLE_EQ(c.quality, c.parabola.reduced_chi2());
  const std::vector<double> truth = {0.45, 0.02, -1.6};
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(c.parabola.params[i], truth[i], 3 * c.parabola.errors[i]);
  EXPECT_TRUE(c.exponential.converged || !c.exponential.message.empty());

  // The same profiles without scaling h do not collapse (H = a f(X))...
  const kdem::ProfileCollapse unscaled = kdem::collapse_exit_profiles(p.openings, p.x, p.h, p.h_err, false);
  EXPECT_GT(unscaled.quality, 100.0);
  // ...and neither do profiles h = a^2 f(x / a) scaled by a.
  const Profiles q = make_profiles(2.0, rng);
  EXPECT_GT(kdem::collapse_exit_profiles(q.openings, q.x, q.h, q.h_err, true).quality, 100.0);
}

// --- Janssen -------------------------------------------------------------------

double janssen(double z) { return 50.0 * (1 - std::exp(-z / 20.0)); }

TEST(Janssen, RecoversParameters) {
  check_model(
      kdem::fit_janssen, range(0, 100, 4), janssen, [](double) { return 0.5; }, {50.0, 20.0}, 1e-8);
}

// --- seeds ---------------------------------------------------------------------

TEST(MeanSem, SampleStandardErrorOfTheMean) {
  const kdem::MeanSem m = kdem::mean_sem({1, 2, 3, 4});
  EXPECT_EQ(m.n, 4);
  EXPECT_DOUBLE_EQ(m.mean, 2.5);
  EXPECT_NEAR(m.sem, std::sqrt(5.0 / 3.0 / 4.0), 1e-15);
  const kdem::MeanSem one = kdem::mean_sem({3.5});
  EXPECT_EQ(one.n, 1);
  EXPECT_DOUBLE_EQ(one.mean, 3.5);
  EXPECT_EQ(one.sem, 0.0);
}

// --- bad input -----------------------------------------------------------------

TEST(FitsBadInput, Throws) {
  const std::vector<double> x = {6, 8, 10, 12}, y = {1, 2, 3, 4};
  using std::invalid_argument;
  EXPECT_THROW(kdem::fit_power_law({1, 2, 3}, {1, 2}, {}), invalid_argument);
  EXPECT_THROW(kdem::fit_power_law(x, y, {1, 1}), invalid_argument);
  EXPECT_THROW(kdem::fit_power_law({1, 2}, {1, 2}, {}), invalid_argument);
  // Three points, but only two usable after skipping a - d <= 0.
  EXPECT_THROW(kdem::fit_power_law({0, 2, 3}, {1, 2, 3}, {}), invalid_argument);
  EXPECT_THROW(kdem::fit_beverloo(x, y, {}, 0.0), invalid_argument);
  EXPECT_THROW(kdem::fit_beverloo({6, 8}, {1, 2}, {}, 1.0), invalid_argument);
  EXPECT_THROW(kdem::fit_packing({6, 8, 10}, {0.7, 0.75, 0.78}, {}), invalid_argument);
  EXPECT_THROW(kdem::fit_parabola(x, y, {0.1, -0.1, 0.1, 0.1}), invalid_argument);
  EXPECT_THROW(kdem::fit_parabola(x, y, {0.1, 0.0, 0.1, 0.1}), invalid_argument);
  EXPECT_THROW(kdem::fit_parabola(x, {1, 2, NAN, 4}, {}), invalid_argument);
  EXPECT_THROW(kdem::fit_exit_exponential(x, {1, 2, 3}, {}), invalid_argument);
  EXPECT_THROW(kdem::fit_janssen({1, 2}, {1, 2}, {}), invalid_argument);
  EXPECT_THROW(kdem::fit_janssen(x, y, {1, 1, 1, INFINITY}), invalid_argument);
  EXPECT_THROW(kdem::mean_sem({}), invalid_argument);
  EXPECT_THROW(kdem::mean_sem({1, NAN}), invalid_argument);
  using VV = std::vector<std::vector<double>>;
  const VV bins = {{-1, 0, 1, 2}};
  EXPECT_THROW(kdem::collapse_exit_profiles({6, 8}, bins, bins, {}, true), invalid_argument);
  EXPECT_THROW(kdem::collapse_exit_profiles({6}, bins, VV{{1, 2, 3}}, {}, true), invalid_argument);
  EXPECT_THROW(kdem::collapse_exit_profiles({0}, bins, bins, {}, true), invalid_argument);
  EXPECT_THROW(kdem::collapse_exit_profiles({6}, bins, bins, VV{{1, 1}}, true), invalid_argument);
  // All-zero errors are no errors: unweighted.
  EXPECT_FALSE(kdem::fit_parabola(x, y, {0, 0, 0, 0}).weighted);
  try {
    kdem::fit_beverloo({6, 8}, {1, 2}, {}, 1.0);
  } catch (const invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("fit_beverloo: needs at least 3 points"), std::string::npos)
        << e.what();
  }
}

}  // namespace

// Errors with few seeds (kdem/seed_errors.hpp): the error model of seed means on
// made-up series worked by hand, and the resampling check on made-up 10-seed
// studies whose true scatter is known.
namespace {

using kdem::CoverageCheck;
using kdem::ErrorModel;
using kdem::PointErrors;
using Rows = std::vector<std::vector<double>>;

// Two seeds that agree exactly at one point: the plain error there is 0 (which
// would weigh that point infinitely, or leave the fit unweighted); the pooled one
// is the series' scatter at that point's own scale. By hand: deviations in units
// of u are (1, -1)/1, (0, 0)/2, (2, -2)/2 -> r^2 = (2 + 0 + 2) / 3 dof = 4/3.
TEST(SeedErrors, TwoSeedsThatAgreeStillHaveTheSeriesScatter) {
  const Rows values = {{9, 11}, {20, 20}, {28, 32}};
  const Rows own = {{1, 1}, {2, 2}, {2, 2}};
  const PointErrors pe = kdem::pooled_point_errors(values, own, true);
  EXPECT_EQ(pe.dof, 3);
  EXPECT_NEAR(pe.ratio, std::sqrt(4.0 / 3.0), 1e-14);
  EXPECT_DOUBLE_EQ(pe.sem[1], 0.0);
  EXPECT_NEAR(pe.err[0], 1.0 * std::sqrt(4.0 / 3.0 / 2.0), 1e-14);
  EXPECT_NEAR(pe.err[1], 2.0 * std::sqrt(4.0 / 3.0 / 2.0), 1e-14);
  EXPECT_NEAR(pe.err[2], 2.0 * std::sqrt(4.0 / 3.0 / 2.0), 1e-14);
  EXPECT_DOUBLE_EQ(pe.mean[2], 30.0);
  // The plain errors are unusable as weights; the pooled ones are.
  EXPECT_TRUE(kdem::weights_or_none(pe.sem).empty());
  EXPECT_EQ(kdem::weights_or_none(pe.err).size(), 3u);
}

// Seeds that scatter less than the runs' own errors cannot be trusted below them
// (a run's value scatters at least by its own error): r is floored at 1. Scales
// that are only a shape (the packing's snapshot scatter) are not a floor.
TEST(SeedErrors, OwnErrorsFloorTheScatterAndShapesDoNot) {
  const Rows values = {{10, 10.2}, {20, 20.2}};
  const Rows own = {{1, 1}, {3, 1}};  // point 1: rms sqrt(5)
  const PointErrors floored = kdem::pooled_point_errors(values, own, true);
  EXPECT_LT(floored.ratio, 1.0);
  EXPECT_NEAR(floored.err[0], 1.0 / std::sqrt(2.0), 1e-14);
  EXPECT_NEAR(floored.err[1], std::sqrt(5.0) / std::sqrt(2.0), 1e-14);
  const PointErrors shape = kdem::pooled_point_errors(values, own, false);
  EXPECT_NEAR(shape.err[0], shape.ratio / std::sqrt(2.0), 1e-14);
  // Without scales the relative scatter is pooled: 0.1/10.1 and 0.1/20.1 per seed.
  const PointErrors rel = kdem::pooled_point_errors(values, {}, true);
  const double r2 = 2 * (std::pow(0.1 / 10.1, 2) + std::pow(0.1 / 20.1, 2)) / 2;
  EXPECT_NEAR(rel.ratio, std::sqrt(r2), 1e-14);
  EXPECT_NEAR(rel.err[1], 20.1 * std::sqrt(r2 / 2), 1e-12);
}

// One seed per point says nothing of the seed scatter: no weights (the fits are
// then unweighted), whatever the runs' own errors. Points with more seeds than
// others get the pooled scatter over sqrt(their own n).
TEST(SeedErrors, OneSeedGivesNoWeightsAndUnevenSeedsDivideByTheirOwnCount) {
  const PointErrors one = kdem::pooled_point_errors({{5}, {7}}, {{1}, {1}}, true);
  EXPECT_EQ(one.dof, 0);
  EXPECT_TRUE(std::isnan(one.ratio));
  EXPECT_TRUE(kdem::weights_or_none(one.err).empty());
  const PointErrors uneven = kdem::pooled_point_errors({{5}, {6, 8, 10}}, {{1}, {1, 1, 1}}, true);
  EXPECT_EQ(uneven.dof, 2);
  EXPECT_NEAR(uneven.ratio, 2.0, 1e-14);  // deviations -2, 0, 2 over 2 dof: r^2 = 8 / 2
  EXPECT_NEAR(uneven.err[0], 2.0, 1e-14);
  EXPECT_NEAR(uneven.err[1], 2.0 / std::sqrt(3.0), 1e-14);
}

TEST(SeedErrors, BadInputNamesThePoint) {
  auto message = [](const Rows& v, const Rows& u) {
    try {
      kdem::pooled_point_errors(v, u, true);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_NE(message({{1}, {}}, {}).find("point 1 has no values"), std::string::npos);
  EXPECT_NE(message({{1, NAN}}, {}).find("point 0"), std::string::npos);
  EXPECT_NE(message({{1, 2}}, {{1}}).find("2 values but 1 scales"), std::string::npos);
  EXPECT_NE(message({{1, 2}}, {{1, 0}}).find("finite and > 0"), std::string::npos);
  EXPECT_NE(message({{0, 0}}, {}).find("mean 0"), std::string::npos);
  EXPECT_NE(message({{1}}, {{1}, {1}}).find("scales for 2"), std::string::npos);
  const kdem::SeriesFit fit = [](const std::vector<double>& y, const std::vector<double>& e) {
    return kdem::fit_power_law({1, 2, 3}, y, e);
  };
  EXPECT_THROW(kdem::seed_coverage({{1, 2}, {2, 3}, {3, 4}}, {}, true, fit, "gamma", 2),
               std::invalid_argument);
  EXPECT_THROW(kdem::seed_coverage({{1, 2, 3}, {2, 3}, {3, 4, 5}}, {}, true, fit, "gamma", 2),
               std::invalid_argument);
}

// Made-up 10-seed studies of W = C (a - d)^gamma at the seed-size study's nine
// openings: each drain reports an own error of 3% of W, and its value scatters
// from seed to seed by twice that (the pile adds its own variance), so the right
// point error of a 2-seed mean is 6% W / sqrt(2). Over every pair of seeds of 40
// such studies (1800 pair fits), the pooled model must hold gamma about as often
// as right errors do (74% for pairs of 10 seeds, a little less for errors
// estimated from 9 dof), and the plain 2-seed standard errors must hold it
// clearly less often: one chance agreement makes its point dominate.
TEST(SeedCoverage, PooledErrorsHoldTheTenSeedExponentAndTwoSeedSemsDoNot) {
  const std::vector<double> amd = {5, 7, 9, 11, 13, 15, 17, 19, 21};
  const kdem::SeriesFit fit = [&](const std::vector<double>& y, const std::vector<double>& e) {
    return kdem::fit_power_law(amd, y, e);
  };
  std::mt19937_64 rng(20261224);
  std::normal_distribution<double> n01(0.0, 1.0);
  int pairs = 0, held[3] = {0, 0, 0}, held2[3] = {0, 0, 0};
  for (int study = 0; study < 40; ++study) {
    Rows values(amd.size()), own(amd.size());
    for (std::size_t j = 0; j < amd.size(); ++j) {
      const double w = 0.8 * std::pow(amd[j], 1.4);
      for (int s = 0; s < 10; ++s) {
        values[j].push_back(w * (1 + 0.06 * n01(rng)));
        own[j].push_back(0.03 * w);
      }
    }
    const CoverageCheck c = kdem::seed_coverage(values, own, true, fit, "gamma", 2);
    ASSERT_EQ(c.models.size(), 3u);
    EXPECT_EQ(c.models[1].model, ErrorModel::Pooled);
    for (int m = 0; m < 3; ++m) {
      EXPECT_EQ(c.models[m].subsets, 45);
      held[m] += c.models[m].held_1;
      held2[m] += c.models[m].held_2;
    }
    pairs += 45;
  }
  const double sem = double(held[0]) / pairs, pooled = double(held[1]) / pairs;
  const double unweighted = double(held[2]) / pairs;
  EXPECT_GT(pooled, 0.64) << "pooled errors too small";
  EXPECT_LT(pooled, 0.84) << "pooled errors too large";
  EXPECT_GT(double(held2[1]) / pairs, 0.93);
  EXPECT_LT(sem, pooled - 0.1) << "sem " << sem << " pooled " << pooled;
  // The unweighted fit estimates its scatter from its 7 residual dof: close to right.
  EXPECT_GT(unweighted, 0.6);
  RecordProperty("held_sem", std::to_string(sem));
  RecordProperty("held_pooled", std::to_string(pooled));
  RecordProperty("held_unweighted", std::to_string(unweighted));
  std::printf("held within 1 error: sem %.3f, pooled %.3f, unweighted %.3f (%d pairs)\n", sem, pooled,
              unweighted, pairs);
}

}  // namespace
