// Free-surface estimate and Janssen fit for the slab stress (include/kdem/stress.hpp).
#include "kdem/stress.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <unsupported/Eigen/LevenbergMarquardt>

namespace kdem {

double surface_height(const std::vector<double>& slab_mass, double y0, double h) {
  std::vector<double> filled;
  double total = 0;
  for (double m : slab_mass)
    if (m > 0) {
      filled.push_back(m);
      total += m;
    }
  if (filled.empty()) return y0;
  std::sort(filled.begin(), filled.end());
  const std::size_t n = filled.size();
  const double median = n % 2 ? filled[n / 2] : 0.5 * (filled[n / 2 - 1] + filled[n / 2]);
  return y0 + h * total / median;
}

namespace {

// Residuals model(y_k) - sigma_k; parameters (S, log lambda) so lambda stays positive.
struct JanssenFunctor : Eigen::DenseFunctor<double> {
  const std::vector<double>& y;
  const std::vector<double>& sigma;
  const std::vector<double>& surfaces;
  JanssenFunctor(const std::vector<double>& y_, const std::vector<double>& s_,
                 const std::vector<double>& surf)
      : Eigen::DenseFunctor<double>(2, static_cast<int>(y_.size())), y(y_), sigma(s_), surfaces(surf) {}

  // Mean over the surfaces of (1 - e) and of depth * e / lambda^2 * lambda (d/dlog lambda).
  void shape(double yk, double lambda, double& g, double& dg_dlog) const {
    g = 0;
    dg_dlog = 0;
    for (double ys : surfaces) {
      const double depth = ys - yk;
      if (depth <= 0) continue;
      const double e = std::exp(-depth / lambda);
      g += 1.0 - e;
      dg_dlog -= e * depth / lambda;
    }
    g /= static_cast<double>(surfaces.size());
    dg_dlog /= static_cast<double>(surfaces.size());
  }
  int operator()(const Eigen::VectorXd& p, Eigen::VectorXd& fvec) const {
    const double lambda = std::exp(p(1));
    for (std::size_t k = 0; k < y.size(); ++k) {
      double g, dg;
      shape(y[k], lambda, g, dg);
      fvec(static_cast<Eigen::Index>(k)) = p(0) * g - sigma[k];
    }
    return 0;
  }
  int df(const Eigen::VectorXd& p, Eigen::MatrixXd& jac) const {
    const double lambda = std::exp(p(1));
    for (std::size_t k = 0; k < y.size(); ++k) {
      double g, dg;
      shape(y[k], lambda, g, dg);
      jac(static_cast<Eigen::Index>(k), 0) = g;
      jac(static_cast<Eigen::Index>(k), 1) = p(0) * dg;
    }
    return 0;
  }
};

}  // namespace

JanssenFit fit_janssen_profile(const std::vector<double>& y_all, const std::vector<double>& sigma_all,
                               const std::vector<double>& surfaces, double y_min) {
  JanssenFit fit;
  if (surfaces.empty()) return fit;
  std::vector<double> y, sigma;
  for (std::size_t k = 0; k < y_all.size() && k < sigma_all.size(); ++k)
    if (y_all[k] >= y_min && std::isfinite(sigma_all[k])) {
      y.push_back(y_all[k]);
      sigma.push_back(sigma_all[k]);
    }
  fit.points = static_cast<int>(y.size());
  if (fit.points < 3) return fit;
  // Start: S from the deepest quarter of the points (saturated if the pile is deep
  // against lambda), lambda from where the profile first reaches 1 - 1/e of it.
  const double top = *std::max_element(surfaces.begin(), surfaces.end());
  std::vector<std::size_t> order(y.size());
  for (std::size_t k = 0; k < order.size(); ++k) order[k] = k;
  std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return y[a] < y[b]; });
  double s0 = 0;
  const std::size_t quarter = std::max<std::size_t>(1, order.size() / 4);
  for (std::size_t q = 0; q < quarter; ++q) s0 += sigma[order[q]];
  s0 /= static_cast<double>(quarter);
  double lambda0 = 0.25 * std::max(1e-6, top - y[order.front()]);
  for (auto it = order.rbegin(); it != order.rend(); ++it)
    if (sigma[*it] >= (1.0 - std::exp(-1.0)) * s0) {
      lambda0 = std::max(lambda0 * 1e-3, top - y[*it]);
      break;
    }
  Eigen::VectorXd p(2);
  p << s0, std::log(lambda0);
  JanssenFunctor functor(y, sigma, surfaces);
  Eigen::LevenbergMarquardt<JanssenFunctor> lm(functor);
  lm.setMaxfev(2000);
  const Eigen::LevenbergMarquardtSpace::Status status = lm.minimize(p);
  const bool converged = status == Eigen::LevenbergMarquardtSpace::RelativeReductionTooSmall ||
                         status == Eigen::LevenbergMarquardtSpace::RelativeErrorTooSmall ||
                         status == Eigen::LevenbergMarquardtSpace::RelativeErrorAndReductionTooSmall ||
                         status == Eigen::LevenbergMarquardtSpace::CosinusTooSmall ||
                         // at machine precision: as converged as it can be
                         status == Eigen::LevenbergMarquardtSpace::FtolTooSmall ||
                         status == Eigen::LevenbergMarquardtSpace::XtolTooSmall ||
                         status == Eigen::LevenbergMarquardtSpace::GtolTooSmall;
  Eigen::VectorXd res(y.size());
  functor(p, res);
  Eigen::MatrixXd jac(y.size(), 2);
  functor.df(p, jac);
  const double rss = res.squaredNorm();
  fit.rms = std::sqrt(rss / static_cast<double>(y.size()));
  fit.S = p(0);
  fit.lambda = std::exp(p(1));
  const Eigen::Matrix2d jtj = jac.transpose() * jac;
  const double s2 = fit.points > 2 ? rss / (fit.points - 2) : 0.0;
  Eigen::FullPivLU<Eigen::Matrix2d> lu(jtj);
  if (lu.isInvertible()) {
    const Eigen::Matrix2d cov = s2 * lu.inverse();
    fit.S_err = std::sqrt(std::max(0.0, cov(0, 0)));
    fit.lambda_err = fit.lambda * std::sqrt(std::max(0.0, cov(1, 1)));  // d lambda = lambda d log lambda
  } else {
    fit.S_err = fit.lambda_err = NAN;
  }
  // A lambda far beyond the pile's depth means no saturation was seen: the data
  // then fix only S / lambda (the hydrostatic slope), not S and lambda apart.
  const double depth_range = top - y[order.front()];
  fit.ok = converged && std::isfinite(fit.S) && std::isfinite(fit.lambda) && std::isfinite(fit.S_err) &&
           std::isfinite(fit.lambda_err) && fit.lambda < 10.0 * depth_range;
  return fit;
}

}  // namespace kdem
