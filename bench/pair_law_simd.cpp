// Pair law, scalar against vectorised (docs/performance.md, "What each candidate
// measured"): the Hertz-history law of kdem's kernels (contact_law.hpp) over a
// half list of a dense monolayer (3.0 listed, 1.9 touching pairs per sphere, close
// to the bench hopper's 2.8 and 1.9), once as kdem's pair pass does it (branch on
// contact) and once written for the vectoriser (every lane evaluates, results
// selected). Both give the same bits (printed checksum). Build and run from the
// repository root (one command; -mprefer-vector-width 256 or 128 for narrower):
//   g++ -O3 -fopenmp -ffp-contract=off -fno-math-errno -fno-tree-slp-vectorize
//       -march=native -mprefer-vector-width=512 -std=c++17 -Iinclude -Isrc
//       -isystem .deps/kokkos/include -o build/pair_law_simd bench/pair_law_simd.cpp
//   build/pair_law_simd
#include <chrono>
#include <cstdio>
#include <random>
#include <vector>

#include "core/kernels/contact_law.hpp"
using namespace kdem;
using namespace kdem::kernels;
struct P {
  const double *x, *y, *z, *vx, *vy, *vz, *wx, *wy, *wz, *r, *m;
};
// Separation and radius sum of pair (i, j).
__attribute__((always_inline)) inline ContactGeometry<double> separation(const P& p, int i, int j) {
  ContactGeometry<double> g;
  g.d[0] = p.x[i] - p.x[j];
  g.d[1] = p.y[i] - p.y[j];
  g.d[2] = p.z[i] - p.z[j];
  g.rsq = g.d[0] * g.d[0] + g.d[1] * g.d[1] + g.d[2] * g.d[2];
  g.radsum = p.r[i] + p.r[j];
  return g;
}

// The rest of the geometry and the law (as kdem before the per-pair reduced
// radius and mass); updates the shear s.
__attribute__((always_inline)) inline ContactForce<double> law(const P& p, int i, int j,
                                                               ContactGeometry<double>& g,
                                                               const ContactParams& c, double dt,
                                                               double s[3]) {
  const double ri = p.r[i], rj = p.r[j], mi = p.m[i], mj = p.m[j];
  g.reff = ri * rj / g.radsum;
  g.meff = mi * mj / (mi + mj);
  g.vr[0] = p.vx[i] - p.vx[j];
  g.vr[1] = p.vy[i] - p.vy[j];
  g.vr[2] = p.vz[i] - p.vz[j];
  g.wsum[0] = ri * p.wx[i] + rj * p.wx[j];
  g.wsum[1] = ri * p.wy[i] + rj * p.wy[j];
  g.wsum[2] = ri * p.wz[i] + rj * p.wz[j];
  return frictional_contact(c, dt, true, g, s);
}

// VEC: every lane evaluates and selects (vectorisable); else kdem's branch.
template <bool VEC>
__attribute__((noinline)) void run(int np, const int* __restrict own, const int* __restrict par, P p,
                                   double* __restrict sh, double* __restrict ft, double* __restrict tt,
                                   unsigned char* __restrict touch, ContactParams c, double dt) {
  if (VEC) {
#pragma GCC ivdep
    for (int k = 0; k < np; ++k) {
      const int i = own[k], j = par[k];
      ContactGeometry<double> g = separation(p, i, j);
      const bool t = g.rsq < g.radsum * g.radsum;
      double s[3] = {sh[3 * k], sh[3 * k + 1], sh[3 * k + 2]};
      const ContactForce<double> cf = law(p, i, j, g, c, dt, s);
      touch[k] = t;
      for (int q = 0; q < 3; ++q) {
        sh[3 * k + q] = t ? s[q] : 0.0;
        ft[3 * k + q] = t ? cf.f[q] : 0.0;
        tt[3 * k + q] = t ? cf.n_x_ft[q] : 0.0;
      }
    }
    return;
  }
  for (int k = 0; k < np; ++k) {
    const int i = own[k], j = par[k];
    ContactGeometry<double> g = separation(p, i, j);
    if (!(g.rsq < g.radsum * g.radsum)) {
      if (touch[k]) {
        touch[k] = 0;
        sh[3 * k] = sh[3 * k + 1] = sh[3 * k + 2] = 0;
      }
      continue;
    }
    double s[3] = {sh[3 * k], sh[3 * k + 1], sh[3 * k + 2]};
    const ContactForce<double> cf = law(p, i, j, g, c, dt, s);
    touch[k] = 1;
    for (int q = 0; q < 3; ++q) {
      sh[3 * k + q] = s[q];
      ft[3 * k + q] = cf.f[q];
      tt[3 * k + q] = cf.n_x_ft[q];
    }
  }
}

int main() {
  // 2D-ish lattice: particles on a row-major grid spacing 0.98 (touching) with some 1.1 (listed, not
  // touching)
  const int nx = 100, ny = 100, n = nx * ny;
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> u(-0.03, 0.03);
  std::vector<double> x(n), y(n), z(n), vx(n), vy(n), vz(n), wx(n), wy(n), wz(n), r(n, 0.5), m(n, 1.0);
  for (int a = 0; a < ny; ++a)
    for (int b = 0; b < nx; ++b) {
      int i = a * nx + b;
      x[i] = b * 0.99 + u(rng) + (a % 2) * 0.5;
      y[i] = a * 0.99 * 0.866 + u(rng);
      z[i] = 0.6 + u(rng);
      vx[i] = u(rng);
      vy[i] = u(rng);
      vz[i] = u(rng);
      wx[i] = u(rng);
      wy[i] = u(rng);
      wz[i] = u(rng);
    }
  std::vector<int> own, par;
  for (int i = 0; i < n; ++i)
    for (int j = i + 1; j < n && j < i + 2 * nx; ++j) {
      double dx = x[i] - x[j], dy = y[i] - y[j], dz = z[i] - z[j];
      if (dx * dx + dy * dy + dz * dz < 1.2 * 1.2) {
        own.push_back(i);
        par.push_back(j);
      }
    }
  int np = own.size();
  std::vector<double> sh(3 * np, 0.0), ft(3 * np), tt(3 * np);
  std::vector<unsigned char> touch(np, 0);
  P p{x.data(),  y.data(),  z.data(),  vx.data(), vy.data(), vz.data(),
      wx.data(), wy.data(), wz.data(), r.data(),  m.data()};
  ContactParams c;
  int tc = 0;
  for (int k = 0; k < np; ++k) {
    double dx = x[own[k]] - x[par[k]], dy = y[own[k]] - y[par[k]], dz = z[own[k]] - z[par[k]];
    tc += dx * dx + dy * dy + dz * dz < 1.0;
  }
  printf("%d spheres: listed pairs/sphere %.2f, touching %.2f\n", n, np / (double)n, tc / (double)n);
  for (int rep = 0; rep < 3; ++rep)
    for (int v = 0; v < 2; ++v) {
      std::fill(sh.begin(), sh.end(), 0.0);
      auto t0 = std::chrono::steady_clock::now();
      for (int it = 0; it < 500; ++it) {
        if (v)
          run<true>(np, own.data(), par.data(), p, sh.data(), ft.data(), tt.data(), touch.data(), c, 1e-4);
        else
          run<false>(np, own.data(), par.data(), p, sh.data(), ft.data(), tt.data(), touch.data(), c, 1e-4);
      }
      double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      printf("%s %.2f ns/pair  %.2f ns/particle  chk %.17g\n", v ? "vec   " : "scalar", s / 500 / np * 1e9,
             s / 500 / n * 1e9, ft[3 * 7] + sh[3 * 9 + 1]);
    }
}
