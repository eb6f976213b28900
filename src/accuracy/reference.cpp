// High-accuracy references for single contacts (see include/kdem/reference.hpp and
// the derivations in tests/test_collision.cpp and tests/test_wall_impact.cpp).
#include "kdem/reference.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <stdexcept>

namespace kdem::reference {

double hertz_peak_overlap(double kn, double meff, double reff, double v) {
  return std::pow(5.0 * meff * v * v / (4.0 * kn * std::sqrt(reff)), 0.4);
}

double hertz_contact_time(double kn, double meff, double reff, double v) {
  return kHertzTimeConstant * hertz_peak_overlap(kn, meff, reff, v) / v;
}

// ---------------------------------------------------------------------------
// Binary collision: fixed-step RK4 on (delta, delta') with event location by
// bisection on the length of the last step.
// ---------------------------------------------------------------------------
double NormalLaw::accel(double delta, double rate) const {
  if (delta <= 0.0) return 0.0;
  return -std::sqrt(delta * reff) * (kn * delta / meff + gamma_n * rate);
}

namespace {

struct State1D {
  double delta, rate;
};

State1D rk4_step(const NormalLaw& law, State1D y, double h) {
  auto f = [&](const State1D& s) { return State1D{s.rate, law.accel(s.delta, s.rate)}; };
  const State1D k1 = f(y);
  const State1D k2 = f({y.delta + 0.5 * h * k1.delta, y.rate + 0.5 * h * k1.rate});
  const State1D k3 = f({y.delta + 0.5 * h * k2.delta, y.rate + 0.5 * h * k2.rate});
  const State1D k4 = f({y.delta + h * k3.delta, y.rate + h * k3.rate});
  return {y.delta + h / 6.0 * (k1.delta + 2 * k2.delta + 2 * k3.delta + k4.delta),
          y.rate + h / 6.0 * (k1.rate + 2 * k2.rate + 2 * k3.rate + k4.rate)};
}

// Finds the step length in (0, h] at which g(rk4_step(y, length)) changes sign
// (g > 0 at 0, g <= 0 at h).
template <class G>
double bisect_step(const NormalLaw& law, State1D y, double h, G g) {
  double lo = 0.0, hi = h;
  for (int it = 0; it < 80; ++it) {
    const double mid = 0.5 * (lo + hi);
    if (g(rk4_step(law, y, mid)) > 0.0)
      lo = mid;
    else
      hi = mid;
  }
  return 0.5 * (lo + hi);
}

}  // namespace

Collision binary_collision(const NormalLaw& law, double v, int steps_per_hertz_time) {
  const double h = hertz_contact_time(law.kn, law.meff, law.reff, v) / steps_per_hertz_time;
  State1D y{0.0, v};
  double t = 0.0;
  Collision out{0, 0, 0};
  bool peaked = false;
  for (long n = 0; n < 100L * steps_per_hertz_time; ++n) {
    const State1D next = rk4_step(law, y, h);
    if (!peaked && next.rate <= 0.0) {
      const double hp = bisect_step(law, y, h, [](const State1D& s) { return s.rate; });
      out.peak = rk4_step(law, y, hp).delta;
      peaked = true;
    }
    if (peaked && next.delta <= 0.0) {
      const double he = bisect_step(law, y, h, [](const State1D& s) { return s.delta; });
      const State1D end = rk4_step(law, y, he);
      out.duration = t + he;
      out.restitution = -end.rate / v;
      return out;
    }
    y = next;
    t += h;
  }
  throw std::runtime_error("reference binary collision did not end within 100 Hertz contact times");
}

// ---------------------------------------------------------------------------
// Wall impact: fixed-step RK4 on y = (delta, delta', v_x, w_z, s) with the spring
// in one of two modes, and event location (bisection on the step length) for the
// stick -> slip and slip -> stick switches, the sign change of Fn (|Fn| has a kink)
// and the end of the contact. Two more components integrate the diagnostics.
// ---------------------------------------------------------------------------
namespace {

constexpr int kDim = 7;
using Vec = std::array<double, kDim>;
enum { kDelta = 0, kRate = 1, kVx = 2, kWz = 3, kS = 4, kAttractive = 5, kStick = 6 };

struct Mode {
  bool slip = false;
  double sigma = 0.0;  // direction of s while slipping
};

// Normal force Fn = P (kn delta - m gamma_n v_y) = P (kn delta + m gamma_n delta'),
// so delta'' = -P (kn delta / m + gamma_n delta'), P = sqrt(delta R). Tangential:
// F_t = -P kt s with |F_t| <= mu |Fn|; the torque -R (n x F_t) has z component
// +R F_t, so m v_x' = F_t and I w_z' = R F_t (I = 0.4 m R^2).
struct WallOde {
  WallLaw w;
  double inertia() const { return 0.4 * w.m * w.R * w.R; }
  // Fn / P (signed; negative when the damping makes the force attractive).
  double fn_over_p(const Vec& y) const { return w.kn * y[kDelta] + w.m * w.gamma_n * y[kRate]; }
  double p(const Vec& y) const { return std::sqrt(std::max(y[kDelta], 0.0) * w.R); }
  double accel_n(const Vec& y) const {
    return y[kDelta] > 0.0 ? -p(y) * (w.kn * y[kDelta] / w.m + w.gamma_n * y[kRate]) : 0.0;
  }
  // The spring length at the Coulomb limit, mu |Fn| / (P kt): P cancels.
  double smax(const Vec& y) const { return w.mu * std::abs(fn_over_p(y)) / w.kt; }
  double smax_rate(const Vec& y) const {
    const double d = w.kn * y[kRate] + w.m * w.gamma_n * accel_n(y);
    return w.mu * (fn_over_p(y) >= 0.0 ? d : -d) / w.kt;
  }
  double slip_velocity(const Vec& y) const { return y[kVx] + w.R * y[kWz]; }
  double tangential_force(const Vec& y, const Mode& mode) const {
    if (y[kDelta] <= 0.0) return 0.0;
    if (mode.slip) return -mode.sigma * w.mu * p(y) * std::abs(fn_over_p(y));
    return -p(y) * w.kt * y[kS];
  }
  Vec rhs(const Vec& y, const Mode& mode) const {
    const double ft = tangential_force(y, mode);
    Vec f{};
    f[kDelta] = y[kRate];
    f[kRate] = accel_n(y);
    f[kVx] = ft / w.m;
    f[kWz] = w.R * ft / inertia();
    f[kS] = mode.slip ? 0.0 : slip_velocity(y);  // also at delta = 0: the first stage
    const double fn = y[kDelta] > 0.0 ? p(y) * fn_over_p(y) : 0.0;
    f[kAttractive] = std::max(-fn, 0.0) / w.m;
    f[kStick] = mode.slip ? 0.0 : std::abs(fn) / w.m;
    return f;
  }
  Vec rk4(const Vec& y, double h, const Mode& mode) const {
    auto axpy = [](const Vec& a, double s, const Vec& b) {
      Vec r;
      for (int i = 0; i < kDim; ++i) r[i] = a[i] + s * b[i];
      return r;
    };
    const Vec k1 = rhs(y, mode);
    const Vec k2 = rhs(axpy(y, 0.5 * h, k1), mode);
    const Vec k3 = rhs(axpy(y, 0.5 * h, k2), mode);
    const Vec k4 = rhs(axpy(y, h, k3), mode);
    Vec out;
    for (int i = 0; i < kDim; ++i) out[i] = y[i] + h / 6.0 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
    if (mode.slip) out[kS] = mode.sigma * smax(out);
    return out;
  }
  // Which event (if any) happened between y0 and y1 in `mode`.
  enum Event { kNone, kEnd, kToSlip, kToStick, kFnSign };
  Event event(const Vec& y0, const Vec& y1, const Mode& mode) const {
    if (y1[kDelta] <= 0.0) return kEnd;
    if ((fn_over_p(y0) >= 0.0) != (fn_over_p(y1) >= 0.0)) return kFnSign;
    if (!mode.slip && std::abs(y1[kS]) >= smax(y1)) return kToSlip;
    if (mode.slip && mode.sigma * slip_velocity(y1) < smax_rate(y1)) return kToStick;
    return kNone;
  }
};

}  // namespace

WallImpact wall_impact(const WallLaw& law, double vn, double vx, double wz, int steps) {
  const WallOde ode{law};
  const double h = hertz_contact_time(law.kn, law.m, law.R, vn) / steps;
  Vec y{0.0, vn, vx, wz, 0.0, 0.0, 0.0};
  Mode mode;
  double t = 0.0;
  for (long n = 0; n < 100L * steps; ++n) {
    Vec y1 = ode.rk4(y, h, mode);
    WallOde::Event ev = ode.event(y, y1, mode);
    double hs = h;
    if (ev != WallOde::kNone) {
      double lo = 0.0, hi = h;
      for (int it = 0; it < 70; ++it) {
        const double mid = 0.5 * (lo + hi);
        if (ode.event(y, ode.rk4(y, mid, mode), mode) == WallOde::kNone)
          lo = mid;
        else
          hi = mid;
      }
      hs = hi;
      y1 = ode.rk4(y, hs, mode);
      ev = ode.event(y, y1, mode);
    }
    t += hs;
    y = y1;
    if (ev == WallOde::kEnd) return WallImpact{-y[kRate], y[kVx], y[kWz], t, y[kAttractive], y[kStick]};
    if (ev == WallOde::kToSlip) {
      mode.slip = true;
      mode.sigma = y[kS] >= 0.0 ? 1.0 : -1.0;
      y[kS] = mode.sigma * ode.smax(y);
    } else if (ev == WallOde::kToStick) {
      mode.slip = false;
    }
  }
  throw std::runtime_error("reference wall impact did not end within 100 Hertz contact times");
}

}  // namespace kdem::reference
