// The study's fits (docs/study-fits.md) recover the parameters of data generated
// from their own models: exactly without noise, and with seeded Gaussian noise
// within their reported errors, which must match the scatter over many noise
// realisations (a test of the error estimates, not only of the estimates).
#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <random>
#include <stdexcept>
#include <vector>

#include "kdem/fits.hpp"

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
