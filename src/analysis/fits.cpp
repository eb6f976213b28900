#include "kdem/fits.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <unsupported/Eigen/LevenbergMarquardt>

namespace kdem {

namespace {

using Eigen::MatrixXd;
using Eigen::VectorXd;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

[[noreturn]] void bad_input(const char* fn, const std::string& what) {
  throw std::invalid_argument(std::string(fn) + ": " + what);
}

void note(std::string& message, const std::string& text) {
  if (!message.empty()) message += "; ";
  message += text;
}

std::string num(double v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

VectorXd to_eigen(const std::vector<double>& v) {
  return Eigen::Map<const VectorXd>(v.data(), static_cast<Eigen::Index>(v.size()));
}

// Data vectors of one fit: equal lengths, finite values.
void check_data(const char* fn, const std::vector<double>& x, const char* x_name,
                const std::vector<double>& y, const char* y_name) {
  if (x.size() != y.size())
    bad_input(fn, std::string(x_name) + " has " + std::to_string(x.size()) + " values but " + y_name +
                      " has " + std::to_string(y.size()));
  for (std::size_t i = 0; i < x.size(); ++i)
    if (!std::isfinite(x[i]) || !std::isfinite(y[i]))
      bad_input(fn, "non-finite " + std::string(x_name) + " or " + y_name + " at point " + std::to_string(i));
}

// Error vector: empty (no errors) or one finite, non-negative value per point.
void check_errors(const char* fn, const std::vector<double>& err, std::size_t n, const char* name) {
  if (err.empty()) return;
  if (err.size() != n)
    bad_input(fn, std::string(name) + " has " + std::to_string(err.size()) + " values for " +
                      std::to_string(n) + " points (give one per point, or none for an unweighted fit)");
  for (std::size_t i = 0; i < n; ++i)
    if (!std::isfinite(err[i]) || err[i] < 0)
      bad_input(fn, std::string(name) + " at point " + std::to_string(i) + " is " + num(err[i]) +
                        " (errors must be finite and >= 0)");
}

// dof >= 1 so that the residual says something: the unweighted error scale
// chi2/dof needs it, and a weighted fit that interpolates its points tests nothing.
void require_points(const char* fn, std::size_t n, int n_params) {
  if (static_cast<int>(n) < n_params + 1)
    bad_input(fn, "needs at least " + std::to_string(n_params + 1) + " points for " +
                      std::to_string(n_params) + " parameters, got " + std::to_string(n));
}

// Per-point sigmas. All zero (a single seed per point gives sem 0) means no
// information on the scatter: unweighted, sigma = 1. Some zero and some not would
// give the zero ones infinite weight, which no caller can mean: an error.
struct Sigmas {
  VectorXd s;
  bool weighted = false;
};
Sigmas sigmas_of(const char* fn, const std::vector<double>& err, std::size_t n, const char* name) {
  Sigmas out;
  out.s = VectorXd::Ones(static_cast<Eigen::Index>(n));
  std::size_t zeros = 0;
  for (double e : err) zeros += e == 0.0;
  if (err.empty() || zeros == err.size()) return out;
  if (zeros > 0)
    bad_input(fn, std::to_string(zeros) + " of " + std::to_string(err.size()) + " " + name +
                      " are zero: give all errors (> 0) or none");
  out.s = to_eigen(err);
  out.weighted = true;
  return out;
}

// Errors, covariance, chi2 and dof from the weighted residuals r = (model - y) / sigma
// and their Jacobian J at the solution: cov = (J^T J)^-1 = (J^T W J)^-1 in the
// unweighted Jacobian, from J's QR (better conditioned than inverting J^T J),
// scaled by chi2/dof when unweighted.
void finish(FitResult& f, const VectorXd& r, const MatrixXd& J, bool weighted) {
  const int p = static_cast<int>(J.cols());
  f.points = static_cast<int>(r.size());
  f.dof = f.points - p;
  f.chi2 = r.squaredNorm();
  f.weighted = weighted;
  f.errors.assign(p, kNaN);
  f.covariance.assign(static_cast<std::size_t>(p) * p, kNaN);
  Eigen::ColPivHouseholderQR<MatrixXd> qr(J);
  if (qr.rank() < p) {
    f.converged = false;
    note(f.message, "singular covariance (Jacobian rank " + std::to_string(qr.rank()) + " of " +
                        std::to_string(p) + "): the data do not determine every parameter; errors are NaN");
    return;
  }
  const MatrixXd R = qr.matrixR().topLeftCorner(p, p).triangularView<Eigen::Upper>();
  const MatrixXd r_inv = R.triangularView<Eigen::Upper>().solve(MatrixXd::Identity(p, p));
  MatrixXd cov = qr.colsPermutation() * (r_inv * r_inv.transpose()) * qr.colsPermutation().transpose();
  if (!weighted) cov *= f.chi2 / f.dof;
  for (int i = 0; i < p; ++i) {
    f.errors[i] = std::sqrt(std::max(cov(i, i), 0.0));
    for (int j = 0; j < p; ++j) f.covariance[static_cast<std::size_t>(i) * p + j] = cov(i, j);
  }
}

// Weighted linear least squares y ~ A c (rows divided by sigma), by QR.
struct Lls {
  VectorXd coef;
  double chi2 = 0;
  bool full_rank = false;
};
Lls solve_lls(const MatrixXd& A, const VectorXd& y, const VectorXd& s) {
  const MatrixXd Aw = s.cwiseInverse().asDiagonal() * A;
  const VectorXd yw = y.cwiseQuotient(s);
  Eigen::ColPivHouseholderQR<MatrixXd> qr(Aw);
  Lls out;
  out.full_rank = qr.rank() == A.cols();
  out.coef = qr.solve(yw);
  out.chi2 = (Aw * out.coef - yw).squaredNorm();
  return out;
}

FitResult linear_fit(const MatrixXd& A, const VectorXd& y, const Sigmas& sig,
                     std::vector<std::string> names) {
  FitResult f;
  f.names = std::move(names);
  const Lls sol = solve_lls(A, y, sig.s);
  f.params.assign(sol.coef.data(), sol.coef.data() + sol.coef.size());
  f.converged = true;  // a linear fit has its answer in one step, or a singular covariance below
  const MatrixXd Aw = sig.s.cwiseInverse().asDiagonal() * A;
  finish(f, Aw * sol.coef - y.cwiseQuotient(sig.s), Aw, sig.weighted);
  return f;
}

// y = model(p; x); fills f (and grad, d model / d p, when not null). Returns false
// where p lies outside the model at this x (e.g. a - k d <= 0 in Beverloo's law).
using Model = std::function<bool(const VectorXd& p, double x, double* f, double* grad)>;

// Residuals of parameters outside the model: far above any real residual, so
// Levenberg-Marquardt rejects such a step and shrinks its trust region instead of
// ever accepting (or evaluating the Jacobian at) an invalid point.
constexpr double kOutside = 1e100;

struct LmFunctor : Eigen::DenseFunctor<double> {
  const VectorXd &x, &y, &s;
  const Model& model;
  LmFunctor(const VectorXd& x_, const VectorXd& y_, const VectorXd& s_, const Model& model_, int n_params)
      : Eigen::DenseFunctor<double>(n_params, static_cast<int>(x_.size())),
        x(x_),
        y(y_),
        s(s_),
        model(model_) {}

  int operator()(const VectorXd& p, VectorXd& fvec) const {
    for (Eigen::Index i = 0; i < x.size(); ++i) {
      double f = 0;
      if (!model(p, x(i), &f, nullptr) || !std::isfinite(f)) {
        fvec.setConstant(kOutside);
        return 0;
      }
      fvec(i) = (f - y(i)) / s(i);
    }
    return 0;
  }
  int df(const VectorXd& p, MatrixXd& jac) const {
    VectorXd grad(p.size());
    for (Eigen::Index i = 0; i < x.size(); ++i) {
      double f = 0;
      if (!model(p, x(i), &f, grad.data())) grad.setZero();
      jac.row(i) = grad.transpose() / s(i);
    }
    return 0;
  }
};

// Levenberg-Marquardt's exit status: converged or not, and a note for the message.
bool lm_converged(Eigen::LevenbergMarquardtSpace::Status status, std::string& message) {
  using namespace Eigen::LevenbergMarquardtSpace;
  switch (status) {
    case RelativeReductionTooSmall:
    case RelativeErrorTooSmall:
    case RelativeErrorAndReductionTooSmall:
    case CosinusTooSmall:
      return true;
    case FtolTooSmall:
    case XtolTooSmall:
    case GtolTooSmall:
      // No further reduction possible at machine precision: a minimum all the same.
      note(message, "solver stopped at machine precision (status " + std::to_string(status) + ")");
      return true;
    case TooManyFunctionEvaluation:
      note(message, "not converged: too many function evaluations");
      return false;
    default:
      note(message, "not converged: Levenberg-Marquardt status " + std::to_string(status));
      return false;
  }
}

FitResult no_start(std::vector<std::string> names, std::size_t n) {
  FitResult f;
  const int p = static_cast<int>(names.size());
  f.names = std::move(names);
  f.params.assign(p, kNaN);
  f.errors.assign(p, kNaN);
  f.points = static_cast<int>(n);
  f.dof = f.points - p;
  note(f.message, "not converged: no valid starting values found");
  return f;
}

FitResult nonlinear_fit(std::vector<std::string> names, const VectorXd& x, const VectorXd& y,
                        const Sigmas& sig, const VectorXd& start, const Model& model) {
  FitResult f;
  f.names = std::move(names);
  const int p = static_cast<int>(start.size());
  LmFunctor functor(x, y, sig.s, model, p);
  VectorXd params = start;
  {
    VectorXd r0(x.size());
    functor(params, r0);
    if (r0(0) == kOutside) return no_start(f.names, static_cast<std::size_t>(x.size()));
  }
  Eigen::LevenbergMarquardt<LmFunctor> lm(functor);
  // Tighter than the sqrt(eps) defaults so exact data give the parameters to ~1e-10.
  lm.setXtol(1e-12);
  lm.setFtol(1e-12);
  lm.setMaxfev(2000);
  const auto status = lm.minimize(params);
  f.params.assign(params.data(), params.data() + p);
  f.converged = lm_converged(status, f.message);
  if (!params.allFinite()) {
    f.converged = false;
    note(f.message, "not converged: non-finite parameters");
    f.errors.assign(p, kNaN);
    return f;
  }
  VectorXd r(x.size());
  MatrixXd J(x.size(), p);
  functor(params, r);
  functor.df(params, J);
  if (r(0) == kOutside) {  // cannot happen for an accepted step; never report a penalty as chi2
    f.converged = false;
    note(f.message, "not converged: parameters outside the model");
    f.errors.assign(p, kNaN);
    return f;
  }
  finish(f, r, J, sig.weighted);
  return f;
}

std::vector<double> log_grid(double lo, double hi, int n) {
  std::vector<double> g(n);
  for (int i = 0; i < n; ++i) g[i] = lo * std::pow(hi / lo, static_cast<double>(i) / (n - 1));
  return g;
}

// Start values for a model that is linear in all parameters but one rate: on a
// grid of rates the linear coefficients are the weighted least-squares solution,
// and the rate with the smallest chi2 wins. This needs no guess of a decay length
// from noisy data. to_params maps (rate, coefficients) to the model's parameters;
// non-finite results are passed over. Returns an empty vector if no rate works.
VectorXd separable_start(const VectorXd& y, const VectorXd& s, const std::vector<double>& rates,
                         const std::function<MatrixXd(double)>& design,
                         const std::function<VectorXd(double, const VectorXd&)>& to_params) {
  VectorXd best;
  double best_chi2 = std::numeric_limits<double>::infinity();
  for (double rate : rates) {
    const MatrixXd A = design(rate);
    if (!A.allFinite()) continue;
    const Lls sol = solve_lls(A, y, s);
    if (!sol.full_rank || !(sol.chi2 < best_chi2)) continue;
    const VectorXd p = to_params(rate, sol.coef);
    if (!p.allFinite()) continue;
    best = p;
    best_chi2 = sol.chi2;
  }
  return best;
}

// std::exp per element: Eigen's vectorised exp/pow set off GCC 12's false
// -Wuninitialized in its AVX-512 intrinsics, and these vectors are short.
const auto exp_scalar = [](double v) { return std::exp(v); };

double span_of(const VectorXd& v) {
  const double span = v.maxCoeff() - v.minCoeff();
  return span > 0 ? span : 1.0;
}

// The checked data of one fit: x and y as Eigen vectors, and the per-point sigmas.
struct FitData {
  VectorXd x, y;
  Sigmas sig;
};
FitData prepare(const char* fn, const std::vector<double>& x, const char* x_name,
                const std::vector<double>& y, const char* y_name, const std::vector<double>& err,
                const char* err_name, int n_params) {
  check_data(fn, x, x_name, y, y_name);
  check_errors(fn, err, y.size(), err_name);
  require_points(fn, y.size(), n_params);
  return {to_eigen(x), to_eigen(y), sigmas_of(fn, err, y.size(), err_name)};
}

// A model linear in all parameters but one rate: started by separable_start,
// finished by Levenberg-Marquardt.
FitResult separable_fit(std::vector<std::string> names, const FitData& data, const std::vector<double>& rates,
                        const std::function<MatrixXd(double)>& design,
                        const std::function<VectorXd(double, const VectorXd&)>& to_params,
                        const Model& model) {
  const VectorXd start = separable_start(data.y, data.sig.s, rates, design, to_params);
  if (start.size() == 0) return no_start(std::move(names), static_cast<std::size_t>(data.x.size()));
  return nonlinear_fit(std::move(names), data.x, data.y, data.sig, start, model);
}

}  // namespace

double FitResult::param(const std::string& name) const {
  for (std::size_t i = 0; i < names.size(); ++i)
    if (names[i] == name) return params.at(i);
  throw std::out_of_range("FitResult: no parameter " + name);
}

double FitResult::error(const std::string& name) const {
  for (std::size_t i = 0; i < names.size(); ++i)
    if (names[i] == name) return errors.at(i);
  throw std::out_of_range("FitResult: no parameter " + name);
}

FitResult fit_power_law(const std::vector<double>& a_minus_d, const std::vector<double>& w,
                        const std::vector<double>& w_err) {
  const char* fn = "fit_power_law";
  check_data(fn, a_minus_d, "a_minus_d", w, "w");
  check_errors(fn, w_err, w.size(), "w_err");
  std::vector<double> lx, ly, err;
  std::string skipped;
  for (std::size_t i = 0; i < w.size(); ++i) {
    if (a_minus_d[i] <= 0 || w[i] <= 0) {
      skipped += (skipped.empty() ? "" : ", ") + std::to_string(i);
      continue;
    }
    lx.push_back(std::log(a_minus_d[i]));
    ly.push_back(std::log(w[i]));
    if (!w_err.empty()) err.push_back(w_err[i] / w[i]);  // sigma of log W, to first order
  }
  require_points(fn, lx.size(), 2);
  const Sigmas sig = sigmas_of(fn, err, lx.size(), "w_err");
  MatrixXd A(lx.size(), 2);
  A.col(0).setOnes();
  A.col(1) = to_eigen(lx);
  FitResult line = linear_fit(A, to_eigen(ly), sig, {"log C", "gamma"});

  // (log C, gamma) -> (gamma, C): C = exp(log C), so err_C = C err_logC (delta method).
  FitResult f = line;
  const double c = std::exp(line.params[0]);
  f.names = {"gamma", "C"};
  f.params = {line.params[1], c};
  f.errors = {line.errors[1], c * line.errors[0]};
  const auto& cv = line.covariance;  // row-major 2x2 in (log C, gamma)
  f.covariance = {cv[3], c * cv[1], c * cv[2], c * c * cv[0]};
  if (!skipped.empty()) note(f.message, "skipped points with a - d <= 0 or W <= 0: " + skipped);
  return f;
}

FitResult fit_beverloo(const std::vector<double>& a, const std::vector<double>& w,
                       const std::vector<double>& w_err, double d, double exponent) {
  const char* fn = "fit_beverloo";
  const FitData data = prepare(fn, a, "a", w, "w", w_err, "w_err", 2);
  if (!(d > 0) || !std::isfinite(d)) bad_input(fn, "d must be finite and > 0, got " + num(d));
  if (exponent != 1.5 && exponent != 2.5)
    bad_input(fn, "the exponent must be 1.5 (a slot) or 2.5 (a circular orifice), got " + num(exponent));
  const bool slot = exponent == 1.5;
  // u^exponent as root(u) times whole powers (the slot's u * sqrt(u) as before).
  const auto power = [slot](double u, double root) { return slot ? u * root : u * u * root; };
  const Sigmas& sig = data.sig;
  const VectorXd &ea = data.x, &ew = data.y;
  const double a_min = ea.minCoeff();

  // Start: the line W^(1/n) = W0^(1/n) a - W0^(1/n) k d through the points with W > 0
  // (sigma propagated to first order), which is exact for data on the model.
  double k = 1.5;
  {
    std::vector<double> xs, ys, ss;
    for (std::size_t i = 0; i < a.size(); ++i) {
      if (w[i] <= 0) continue;
      xs.push_back(a[i]);
      if (slot) {
        ys.push_back(std::cbrt(w[i] * w[i]));
        ss.push_back(sig.weighted ? 2.0 / 3.0 * w_err[i] / std::cbrt(w[i]) : 1.0);
      } else {
        ys.push_back(std::pow(w[i], 0.4));
        ss.push_back(sig.weighted ? 0.4 * w_err[i] * std::pow(w[i], -0.6) : 1.0);
      }
    }
    if (xs.size() >= 2) {
      MatrixXd A(xs.size(), 2);
      A.col(0).setOnes();
      A.col(1) = to_eigen(xs);
      const Lls line = solve_lls(A, to_eigen(ys), to_eigen(ss));
      if (line.full_rank && line.coef(1) > 0) k = -line.coef(0) / (line.coef(1) * d);
    }
  }
  // Keep the start inside the model (every a - k d > 0), then W0 is linear:
  // the weighted least-squares W0 for that k.
  if (!(a_min - k * d > 0)) k = (a_min - 0.5 * d) / d;
  const VectorXd g =
      (ea.array() - k * d).unaryExpr([&](double u) { return power(u, std::sqrt(u)); }).matrix();
  const VectorXd wt = sig.s.cwiseInverse().cwiseAbs2();
  const double w0 = (wt.array() * ew.array() * g.array()).sum() / (wt.array() * g.array().square()).sum();

  const Model model = [d, slot, power](const VectorXd& p, double x, double* f, double* grad) {
    const double u = x - p(1) * d;
    if (!(u > 0)) return false;
    const double root = std::sqrt(u);
    *f = p(0) * power(u, root);
    if (grad) {
      grad[0] = power(u, root);
      grad[1] = slot ? -1.5 * p(0) * root * d : -2.5 * p(0) * u * root * d;
    }
    return true;
  };
  FitResult f = nonlinear_fit({"W0", "k"}, ea, ew, sig, (VectorXd(2) << w0, k).finished(), model);
  // Steps past a - k d = 0 are rejected, so a best fit beyond the model ends on its
  // edge, k d -> smallest a, looking converged: it is not a fit of the model.
  const double edge = a_min - f.params[1] * d;
  if (f.converged && edge < 1e-6 * d) {
    f.converged = false;
    note(f.message, "not converged: k ran into the smallest opening (a - k d = " + num(edge) +
                        " at a = " + num(a_min) + "); the data want a - k d <= 0 there");
  }
  return f;
}

FitResult fit_packing(const std::vector<double>& a, const std::vector<double>& phi,
                      const std::vector<double>& phi_err) {
  const FitData data = prepare("fit_packing", a, "a", phi, "phi", phi_err, "phi_err", 3);
  const VectorXd& ea = data.x;
  const double a0 = ea.minCoeff(), span = span_of(ea);

  // For fixed L, phi = B - (B C) exp(-a / L) is linear in B and B C; the column is
  // taken relative to the smallest opening, exp(-(a - a0) / L), so it stays O(1).
  const auto design = [&](double L) {
    MatrixXd A(ea.size(), 2);
    A.col(0).setOnes();
    A.col(1) = -((a0 - ea.array()) / L).unaryExpr(exp_scalar).matrix();
    return A;
  };
  const auto to_params = [&](double L, const VectorXd& c) {
    return (VectorXd(3) << c(0), c(1) * std::exp(a0 / L) / c(0), L).finished();
  };
  const Model model = [](const VectorXd& p, double x, double* f, double* grad) {
    if (!(p(2) > 0)) return false;
    const double e = std::exp(-x / p(2));
    *f = p(0) * (1 - p(1) * e);
    if (grad) {
      grad[0] = 1 - p(1) * e;
      grad[1] = -p(0) * e;
      grad[2] = -p(0) * p(1) * e * x / (p(2) * p(2));
    }
    return true;
  };
  return separable_fit({"B", "C", "L"}, data, log_grid(span / 50, span * 50, 61), design, to_params, model);
}

FitResult fit_parabola(const std::vector<double>& X, const std::vector<double>& H,
                       const std::vector<double>& H_err) {
  const FitData data = prepare("fit_parabola", X, "X", H, "H", H_err, "H_err", 3);
  const VectorXd& ex = data.x;
  MatrixXd A(ex.size(), 3);
  A.col(0).setOnes();
  A.col(1) = ex;
  A.col(2) = ex.cwiseAbs2();
  return linear_fit(A, data.y, data.sig, {"p0", "p1", "p2"});
}

FitResult fit_exit_exponential(const std::vector<double>& X, const std::vector<double>& H,
                               const std::vector<double>& H_err) {
  FitData data = prepare("fit_exit_exponential", X, "X", H, "H", H_err, "H_err", 3);
  data.x = (data.x.array().abs() - 1.0).matrix();  // the model's variable t = |X| - 1
  const VectorXd& t = data.x;
  const double t0 = t.minCoeff(), span = span_of(t);

  // For fixed C, H = A - (A B) exp(-C t) is linear in A and A B; exp(-C (t - t0))
  // keeps the column O(1) at the start of the range. A profile peaked at the centre
  // has C > 0 with B < 0, or C < 0 with B > 0: the grid takes both signs.
  std::vector<double> rates = log_grid(0.05 / span, 40 / span, 40);
  for (std::size_t i = 0, n = rates.size(); i < n; ++i) rates.push_back(-rates[i]);
  const auto design = [&](double c) {
    MatrixXd A(t.size(), 2);
    A.col(0).setOnes();
    A.col(1) = -(-c * (t.array() - t0)).unaryExpr(exp_scalar).matrix();
    return A;
  };
  const auto to_params = [&](double c, const VectorXd& k) {
    return (VectorXd(3) << k(0), k(1) * std::exp(c * t0) / k(0), c).finished();
  };
  const Model model = [](const VectorXd& p, double tt, double* f, double* grad) {
    const double e = std::exp(-p(2) * tt);
    *f = p(0) * (1 - p(1) * e);
    if (grad) {
      grad[0] = 1 - p(1) * e;
      grad[1] = -p(0) * e;
      grad[2] = p(0) * p(1) * e * tt;
    }
    return true;
  };
  return separable_fit({"A", "B", "C"}, data, rates, design, to_params, model);
}

ProfileCollapse collapse_exit_profiles(const std::vector<double>& openings,
                                       const std::vector<std::vector<double>>& x,
                                       const std::vector<std::vector<double>>& h,
                                       const std::vector<std::vector<double>>& h_err, bool scale_h) {
  const char* fn = "collapse_exit_profiles";
  const std::size_t n = openings.size();
  if (x.size() != n || h.size() != n || (!h_err.empty() && h_err.size() != n))
    bad_input(fn, "openings, x, h (and h_err unless empty) need one entry per opening: " + std::to_string(n) +
                      " openings, " + std::to_string(x.size()) + " x, " + std::to_string(h.size()) + " h, " +
                      std::to_string(h_err.size()) + " h_err");
  ProfileCollapse out;
  out.scale_h = scale_h;
  for (std::size_t i = 0; i < n; ++i) {
    const double a = openings[i];
    if (!(a > 0) || !std::isfinite(a)) bad_input(fn, "opening " + std::to_string(i) + " is " + num(a));
    const std::string which = "opening " + std::to_string(i) + ": ";
    if (x[i].size() != h[i].size())
      bad_input(fn,
                which + std::to_string(x[i].size()) + " x bins but " + std::to_string(h[i].size()) + " h");
    const bool has_err = !h_err.empty() && !h_err[i].empty();
    if (has_err && h_err[i].size() != h[i].size())
      bad_input(fn,
                which + std::to_string(h_err[i].size()) + " h_err for " + std::to_string(h[i].size()) + " h");
    const double hs = scale_h ? 1.0 / a : 1.0;
    for (std::size_t j = 0; j < x[i].size(); ++j) {
      out.X.push_back(x[i][j] / a);
      out.H.push_back(h[i][j] * hs);
      out.H_err.push_back(has_err ? h_err[i][j] * hs : 0.0);
      out.opening_index.push_back(static_cast<int>(i));
    }
  }
  out.parabola = fit_parabola(out.X, out.H, out.H_err);
  out.exponential = fit_exit_exponential(out.X, out.H, out.H_err);
  out.quality = out.parabola.reduced_chi2();
  return out;
}

FitResult fit_janssen(const std::vector<double>& depth, const std::vector<double>& sigma,
                      const std::vector<double>& sigma_err) {
  const FitData data = prepare("fit_janssen", depth, "depth", sigma, "sigma", sigma_err, "sigma_err", 2);
  const VectorXd& z = data.x;
  const double scale = std::max(z.cwiseAbs().maxCoeff(), span_of(z));

  // For fixed lambda the model is linear in S.
  const auto design = [&](double lambda) {
    MatrixXd A(z.size(), 1);
    A.col(0) = 1 - (-z.array() / lambda).unaryExpr(exp_scalar);
    return A;
  };
  const auto to_params = [](double lambda, const VectorXd& c) {
    return (VectorXd(2) << c(0), lambda).finished();
  };
  const Model model = [](const VectorXd& p, double x, double* f, double* grad) {
    if (!(p(1) > 0)) return false;
    const double e = std::exp(-x / p(1));
    *f = p(0) * (1 - e);
    if (grad) {
      grad[0] = 1 - e;
      grad[1] = -p(0) * e * x / (p(1) * p(1));
    }
    return true;
  };
  return separable_fit({"S", "lambda"}, data, log_grid(scale / 100, scale * 50, 61), design, to_params,
                       model);
}

MeanSem mean_sem(const std::vector<double>& values) {
  if (values.empty()) throw std::invalid_argument("mean_sem: no values");
  MeanSem m;
  m.n = static_cast<int>(values.size());
  for (std::size_t i = 0; i < values.size(); ++i) {
    if (!std::isfinite(values[i]))
      throw std::invalid_argument("mean_sem: value " + std::to_string(i) + " is " + num(values[i]));
    m.mean += values[i];
  }
  m.mean /= m.n;
  if (m.n > 1) {
    double ss = 0;
    for (double v : values) ss += (v - m.mean) * (v - m.mean);
    m.sem = std::sqrt(ss / (m.n - 1) / m.n);
  }
  return m;
}

}  // namespace kdem
