#include "kdem/seed_errors.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <tuple>
#include <utility>

namespace kdem {

namespace {

[[noreturn]] void bad_input(const std::string& what) {
  throw std::invalid_argument("pooled_point_errors: " + what);
}

// The rms of point j's run scales (or |mean| for the relative scatter).
double point_scale(const std::vector<std::vector<double>>& scales, std::size_t j, std::size_t n_runs,
                   double mean) {
  if (scales.empty()) {
    if (!(std::abs(mean) > 0)) bad_input("point " + std::to_string(j) + " has mean 0: no relative scatter");
    return std::abs(mean);
  }
  if (scales[j].size() != n_runs)
    bad_input("point " + std::to_string(j) + " has " + std::to_string(n_runs) + " values but " +
              std::to_string(scales[j].size()) + " scales");
  double ss = 0;
  for (double u : scales[j]) {
    if (!(u > 0) || !std::isfinite(u))
      bad_input("point " + std::to_string(j) + " has a scale " + std::to_string(u) +
                " (must be finite and > 0)");
    ss += u * u;
  }
  return std::sqrt(ss / static_cast<double>(n_runs));
}

// The k-subsets of {0, ..., S-1} in lexicographic order, each passed to visit.
template <class Visit>
void for_each_subset(int S, int k, Visit visit) {
  std::vector<int> idx(k);
  for (int i = 0; i < k; ++i) idx[i] = i;
  while (true) {
    visit(idx);
    int i = k - 1;
    while (i >= 0 && idx[i] == S - k + i) --i;
    if (i < 0) return;
    ++idx[i];
    for (int j = i + 1; j < k; ++j) idx[j] = idx[j - 1] + 1;
  }
}

// param's value and error of one fit, NaN where the fit gives none.
std::pair<double, double> fitted(const SeriesFit& fit, const std::vector<double>& y,
                                 const std::vector<double>& err, const std::string& param) {
  try {
    const FitResult f = fit(y, err);
    if (f.converged) return {f.param(param), f.error(param)};
  } catch (const std::exception&) {
  }
  return {std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::quiet_NaN()};
}

std::vector<std::vector<double>> columns(const std::vector<std::vector<double>>& m,
                                         const std::vector<int>& idx) {
  std::vector<std::vector<double>> out(m.size());
  for (std::size_t j = 0; j < m.size(); ++j)
    for (int s : idx) out[j].push_back(m[j][s]);
  return out;
}

}  // namespace

PointErrors pooled_point_errors(const std::vector<std::vector<double>>& values,
                                const std::vector<std::vector<double>>& scales, bool scales_are_own_errors) {
  if (!scales.empty() && scales.size() != values.size())
    bad_input(std::to_string(values.size()) + " points but scales for " + std::to_string(scales.size()));
  PointErrors out;
  std::vector<double> u(values.size());
  double ss = 0;
  for (std::size_t j = 0; j < values.size(); ++j) {
    if (values[j].empty()) bad_input("point " + std::to_string(j) + " has no values");
    MeanSem m;
    try {
      m = mean_sem(values[j]);
    } catch (const std::invalid_argument& e) {
      bad_input("point " + std::to_string(j) + ": " + e.what());
    }
    out.mean.push_back(m.mean);
    out.sem.push_back(m.sem);
    out.n.push_back(m.n);
    u[j] = point_scale(scales, j, values[j].size(), m.mean);
    for (double x : values[j]) ss += (x - m.mean) * (x - m.mean) / (u[j] * u[j]);
    out.dof += m.n - 1;
  }
  out.ratio = out.dof > 0 ? std::sqrt(ss / out.dof) : std::numeric_limits<double>::quiet_NaN();
  const double floor = scales_are_own_errors && !scales.empty() ? 1.0 : 0.0;
  for (std::size_t j = 0; j < values.size(); ++j)
    out.err.push_back(out.dof > 0 ? u[j] * std::sqrt(std::max(out.ratio * out.ratio, floor) / out.n[j])
                                  : 0.0);
  return out;
}

std::vector<double> weights_or_none(const std::vector<double>& err) {
  for (double e : err)
    if (!(e > 0) || !std::isfinite(e)) return {};
  return err;
}

const char* error_model_name(ErrorModel m) {
  switch (m) {
    case ErrorModel::Sem:
      return "sem";
    case ErrorModel::Pooled:
      return "pooled";
    case ErrorModel::Unweighted:
      return "unweighted";
  }
  return "?";
}

CoverageCheck seed_coverage(const std::vector<std::vector<double>>& values,
                            const std::vector<std::vector<double>>& scales, bool scales_are_own_errors,
                            const SeriesFit& fit, const std::string& param, int k) {
  CoverageCheck out;
  out.param = param;
  out.k = k;
  out.seeds = values.empty() ? 0 : static_cast<int>(values.front().size());
  for (const auto& row : values)
    if (static_cast<int>(row.size()) != out.seeds)
      throw std::invalid_argument("seed_coverage: every point needs the same seeds");
  if (k < 2 || k >= out.seeds)
    throw std::invalid_argument("seed_coverage: k = " + std::to_string(k) + " needs 2 <= k < seeds (" +
                                std::to_string(out.seeds) + ")");
  const PointErrors all = pooled_point_errors(values, scales, scales_are_own_errors);
  std::tie(out.reference, out.reference_error) = fitted(fit, all.mean, weights_or_none(all.err), param);
  std::vector<std::vector<double>> errors(3);
  for (ErrorModel m : {ErrorModel::Sem, ErrorModel::Pooled, ErrorModel::Unweighted}) {
    Coverage c;
    c.model = m;
    out.models.push_back(c);
  }
  for_each_subset(out.seeds, k, [&](const std::vector<int>& idx) {
    const PointErrors pe = pooled_point_errors(
        columns(values, idx), scales.empty() ? scales : columns(scales, idx), scales_are_own_errors);
    const std::vector<double> model_err[3] = {weights_or_none(pe.sem), weights_or_none(pe.err), {}};
    for (int m = 0; m < 3; ++m) {
      const auto [p, e] = fitted(fit, pe.mean, model_err[m], param);
      Coverage& c = out.models[m];
      ++c.subsets;
      const double miss = std::abs(p - out.reference);
      c.held_1 += miss <= e;
      c.held_2 += miss <= 2 * e;
      errors[m].push_back(std::isfinite(e) ? e : std::numeric_limits<double>::infinity());
    }
  });
  for (int m = 0; m < 3; ++m) {
    auto& e = errors[m];
    std::nth_element(e.begin(), e.begin() + static_cast<std::ptrdiff_t>(e.size() / 2), e.end());
    out.models[m].median_error = e[e.size() / 2];
  }
  return out;
}

}  // namespace kdem
