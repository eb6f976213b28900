#include "kdem/analysis.hpp"

#include <Eigen/Dense>
#include <cmath>
#include <limits>

namespace kdem {

LineFit fit_line(const std::vector<double>& x, const std::vector<double>& y) {
  LineFit f;
  const int n = static_cast<int>(std::min(x.size(), y.size()));
  f.points = n;
  if (n < 2) return f;
  Eigen::MatrixXd a(n, 2);
  Eigen::VectorXd b(n);
  double xm = 0;
  for (int i = 0; i < n; ++i) xm += x[i];
  xm /= n;
  // Centre x for conditioning; the intercept is shifted back below.
  for (int i = 0; i < n; ++i) {
    a(i, 0) = 1.0;
    a(i, 1) = x[i] - xm;
    b(i) = y[i];
  }
  const Eigen::Vector2d c = a.colPivHouseholderQr().solve(b);
  f.slope = c(1);
  f.intercept = c(0) - c(1) * xm;
  if (n > 2) {
    const double rss = (a * c - b).squaredNorm();
    const double s2 = rss / (n - 2);
    double sxx = 0;
    for (int i = 0; i < n; ++i) sxx += (x[i] - xm) * (x[i] - xm);
    f.slope_err = sxx > 0 ? std::sqrt(s2 / sxx) : 0.0;
    f.intercept_err = std::sqrt(s2 * (1.0 / n + (sxx > 0 ? xm * xm / sxx : 0.0)));
  }
  return f;
}

BatchMeans flow_rate_batch_means(const std::vector<double>& t, const std::vector<double>& n, int batches) {
  BatchMeans out;
  const int samples = static_cast<int>(std::min(t.size(), n.size()));
  const int runs = std::min(batches, samples - 1);
  if (runs < 1) return out;
  std::vector<double> rate(static_cast<std::size_t>(runs));
  for (int b = 0; b < runs; ++b) {
    const std::size_t lo = static_cast<std::size_t>(static_cast<long long>(b) * (samples - 1) / runs);
    const std::size_t hi = static_cast<std::size_t>(static_cast<long long>(b + 1) * (samples - 1) / runs);
    rate[b] = (n[lo] - n[hi]) / (t[hi] - t[lo]);
  }
  double mean = 0;
  for (double r : rate) mean += r;
  mean /= runs;
  out.rate = mean;
  out.batches = runs;
  if (runs < 4) {
    out.err = std::numeric_limits<double>::quiet_NaN();
    return out;
  }
  double var = 0;
  for (double r : rate) var += (r - mean) * (r - mean);
  out.err = std::sqrt(var / (runs - 1) / runs);
  return out;
}

FlowFit fit_flow_rate(const std::vector<double>& t, const std::vector<double>& n, double n0, double from,
                      double to, int batches, double after) {
  FlowFit out;
  std::vector<double> ts, ns;
  for (std::size_t i = 0; i < t.size() && i < n.size(); ++i) {
    const double frac = n0 > 0 ? n[i] / n0 : 0.0;
    if (in_steady_window(frac, t[i], from, to, after)) {
      ts.push_back(t[i]);
      ns.push_back(n[i]);
    }
  }
  const LineFit f = fit_line(ts, ns);
  out.points = f.points;
  if (f.points >= 2) {
    out.rate = -f.slope;
    out.rate_err_ols = f.slope_err;
    const BatchMeans bm = flow_rate_batch_means(ts, ns, batches);
    out.rate_err = bm.err;
    out.batches = bm.batches < 4 ? 0 : bm.batches;
    out.t_begin = ts.front();
    out.t_end = ts.back();
  }
  return out;
}

SpeedCurves speed_curves(const std::vector<double>& speed, const std::vector<double>& count, int nx, int ny,
                         double cell, double opening) {
  SpeedCurves r;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const int y0 = std::min(ny - 1, static_cast<int>(1.5 * opening / cell));
  const int y1 = std::max(y0 + 1, std::min(ny, static_cast<int>(std::ceil(2.5 * opening / cell))));
  auto at = [&](int x, int y) { return static_cast<std::size_t>(y) * nx + x; };
  double densest_row = 0, band_sum = 0, band_max = 0;
  for (int y = 0; y < ny; ++y) {
    double row = 0;
    for (int x = 0; x < nx; ++x) row += count[at(x, y)];
    densest_row = std::max(densest_row, row / nx);
    if (y >= y0 && y < y1) band_sum += row;
  }
  for (int y = y0; y < y1; ++y)
    for (int x = 0; x < nx; ++x) band_max = std::max(band_max, count[at(x, y)]);
  r.band_occupancy = densest_row > 0 ? band_sum / (static_cast<double>(nx) * (y1 - y0)) / densest_row : 0.0;
  r.band_in_pile = r.band_occupancy >= 0.5;
  // Bulk speed: mean cell speed in the band over cells holding at least 10% of the
  // band's largest count, so that sparsely visited cells do not count.
  double sum = 0;
  int used = 0;
  for (int y = y0; y < y1; ++y)
    for (int x = 0; x < nx; ++x)
      if (count[at(x, y)] > 0 && 10 * count[at(x, y)] >= band_max) {
        sum += speed[at(x, y)];
        ++used;
      }
  r.bulk_speed = r.band_in_pile && used > 0 ? sum / used : nan;
  // Per column, scanning down from the top: first cell faster than (1+f) bulk.
  for (int x = 0; x < nx; ++x) {
    r.curve_x.push_back((x + 0.5) * cell);
    double y10 = nan, y50 = nan;
    for (int y = ny - 1; y >= 0 && r.band_in_pile; --y) {
      const double s = speed[at(x, y)];
      if (!(s == s)) continue;
      if (!(y10 == y10) && s > 1.1 * r.bulk_speed) y10 = (y + 0.5) * cell;
      if (!(y50 == y50) && s > 1.5 * r.bulk_speed) y50 = (y + 0.5) * cell;
    }
    r.curve10.push_back(y10);
    r.curve50.push_back(y50);
  }
  return r;
}

std::vector<double> central_derivative(const std::vector<double>& t, const std::vector<double>& n) {
  const std::size_t m = std::min(t.size(), n.size());
  std::vector<double> d(m, 0.0);
  if (m < 2) return d;
  for (std::size_t i = 0; i < m; ++i) {
    const std::size_t lo = i == 0 ? 0 : i - 1;
    const std::size_t hi = i + 1 < m ? i + 1 : m - 1;
    d[i] = (n[hi] - n[lo]) / (t[hi] - t[lo]);
  }
  return d;
}

double sphere_mass_g(const PhysicalConfig& phys) {
  const double d_cm = phys.diameter_m * 100.0;
  return phys.density_g_cm3 * M_PI * d_cm * d_cm * d_cm / 6.0;
}

double tau_seconds(const PhysicalConfig& phys) { return std::sqrt(phys.diameter_m / phys.g_m_s2); }

double rate_g_per_s(double particles_per_tau, const PhysicalConfig& phys) {
  return particles_per_tau * sphere_mass_g(phys) / tau_seconds(phys);
}

}  // namespace kdem
