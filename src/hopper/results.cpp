// A finished hopper run's measurements from its accumulators (exit profile,
// velocity field, centre line, stress) and its outputs: run.h5 and summary.json.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "core/run_summary.hpp"
#include "hopper/detail.hpp"
#include "kdem/h5.hpp"
#include "kdem/io.hpp"

namespace fs = std::filesystem;

namespace kdem {
namespace hopper_detail {

namespace {

double fixed_mean(std::int64_t sum, std::int64_t count) {
  return count > 0 ? static_cast<double>(sum) / kernels::kFixedScale / static_cast<double>(count)
                   : std::numeric_limits<double>::quiet_NaN();
}

FieldResult analyse_field(const kernels::HopperProbe& pr, double opening,
                          const std::vector<std::int64_t>& cnt, const std::vector<std::int64_t>& sx,
                          const std::vector<std::int64_t>& sy) {
  FieldResult r;
  const int nx = pr.field_nx, ny = pr.field_ny;
  const std::size_t cells = static_cast<std::size_t>(nx) * ny;
  r.vx.assign(cells, NAN);
  r.vy.assign(cells, NAN);
  r.speed.assign(cells, NAN);
  r.count.assign(cells, 0);
  for (std::size_t c = 0; c < cells; ++c) {
    r.count[c] = static_cast<double>(cnt[c]);
    if (cnt[c] == 0) continue;
    r.vx[c] = fixed_mean(sx[c], cnt[c]);
    r.vy[c] = fixed_mean(sy[c], cnt[c]);
    r.speed[c] = std::hypot(r.vx[c], r.vy[c]);
  }
  const SpeedCurves c = speed_curves(r.speed, r.count, nx, ny, pr.cell, opening);
  r.bulk_speed = c.bulk_speed;
  r.band_in_pile = c.band_in_pile;
  r.band_occupancy = c.band_occupancy;
  r.curve_x = c.curve_x;
  r.curve10 = c.curve10;
  r.curve50 = c.curve50;
  return r;
}

StressProfile analyse_stress(const HopperConfig& h, const kernels::StressProbe& pr, const HopperProgress& hp,
                             const std::vector<std::vector<std::int64_t>>& acc) {
  StressProfile r;
  const double samples = static_cast<double>(hp.stress_samples);
  auto mean = [&](std::int64_t sum) {
    return hp.stress_samples > 0 ? static_cast<double>(sum) / kernels::kFixedScale / samples
                                 : std::numeric_limits<double>::quiet_NaN();
  };
  const double volume = pr.h * pr.area;
  for (int k = 0; k < pr.slabs; ++k) {
    r.y.push_back(pr.y0 + (k + 0.5) * pr.h);
    for (int c = 0; c < kernels::kStressComponents; ++c) {
      const std::size_t i = static_cast<std::size_t>(k) * kernels::kStressComponents + c;
      r.contact.push_back(mean(acc[kAccStressContact][i]));
      r.kinetic.push_back(mean(acc[kAccStressKinetic][i]));
    }
    r.phi.push_back(mean(acc[kAccStressMass][k]) / h.density / volume);  // sphere volume = m / density
    const std::size_t yy = static_cast<std::size_t>(k) * kernels::kStressComponents + 4;
    r.total_yy.push_back(r.contact[yy] + r.kinetic[yy]);
  }
  if (!hp.stress_surface.empty()) {
    r.surface_mean = 0;
    for (double v : hp.stress_surface) r.surface_mean += v;
    r.surface_mean /= static_cast<double>(hp.stress_surface.size());
  }
  // Below about one opening width above the base the converging flow unloads the
  // pile: no Janssen column there.
  r.fit_y_min = h.opening;
  r.fit = fit_janssen_profile(r.y, r.total_yy, hp.stress_surface, r.fit_y_min);
  return r;
}

void write_stress(h5::File& f, const kernels::StressProbe& pr, const HopperProgress& hp,
                  const StressProfile& s) {
  f.group("/stress");
  f.attr("/stress", "description",
         std::string("slab-averaged stress, compressive positive: contact (1/V) sum f_a r_b w over touching "
                     "pairs, kinetic (1/V) sum m v'_a v'_b about the slab mean velocity; units m g / d^2"));
  f.attr("/stress", "components", std::string("xx,xy,xz,yx,yy,yz,zx,zy,zz"));
  f.attr("/stress", "slab", pr.h);
  f.attr("/stress", "y0", pr.y0);
  f.attr("/stress", "samples", hp.stress_samples);
  f.attr("/stress", "surface_mean", s.surface_mean);
  f.attr("/stress", "janssen_S", s.fit.S);
  f.attr("/stress", "janssen_S_err", s.fit.S_err);
  f.attr("/stress", "janssen_lambda", s.fit.lambda);
  f.attr("/stress", "janssen_lambda_err", s.fit.lambda_err);
  f.attr("/stress", "janssen_points", static_cast<std::int64_t>(s.fit.points));
  f.attr("/stress", "janssen_converged", static_cast<std::int64_t>(s.fit.ok));
  f.attr("/stress", "janssen_y_min", s.fit_y_min);
  f.attr("/stress", "janssen_rms", s.fit.rms);
  f.write("/stress/y", s.y);
  f.write("/stress/contact", s.contact, kernels::kStressComponents);
  f.write("/stress/kinetic", s.kinetic, kernels::kStressComponents);
  f.write("/stress/phi", s.phi);
  f.write("/stress/surface_y", hp.stress_surface);
}

// The mean and sample standard deviation of packing samples (NaN when none).
void packing_stats(const std::vector<double>& phi, double& mean, double& sd) {
  if (phi.empty()) return;
  mean = 0;
  for (double v : phi) mean += v;
  mean /= phi.size();
  double var = 0;
  for (double v : phi) var += (v - mean) * (v - mean);
  sd = phi.size() > 1 ? std::sqrt(var / (phi.size() - 1)) : 0.0;
}

// The exit speed: mean |v| per bin, over the whole opening box, and over the bins
// whose centre lies within half a diameter of the opening's centre line.
void exit_speeds(const std::vector<std::vector<std::int64_t>>& acc, double diameter, HopperResults& r) {
  std::int64_t n = 0, n_centre = 0, sum = 0, sum_centre = 0;
  for (std::size_t b = 0; b < r.exit_x.size(); ++b) {
    const std::int64_t c = acc[kAccExitCount][b], s = acc[kAccExitSpeed][b];
    r.exit_v.push_back(fixed_mean(s, c));
    n += c;
    sum += s;
    if (std::abs(r.exit_x[b]) < 0.5 * diameter) {
      n_centre += c;
      sum_centre += s;
    }
  }
  r.exit_speed = fixed_mean(sum, n);
  r.exit_speed_centre = fixed_mean(sum_centre, n_centre);
}

// The centre line's v_y per 1x1 cell and a_y = v_y dv_y/dy by central differences
// (Eulerian), and the tracked spheres' mean a_y per cell (Lagrangian).
void centreline(const kernels::HopperProbe& pr, const std::vector<std::vector<std::int64_t>>& acc,
                HopperResults& r) {
  for (int y = 0; y < pr.centre_ny; ++y) {
    r.centre_y.push_back(y + 0.5);
    r.centre_vy.push_back(fixed_mean(acc[kAccCentreVy][y], acc[kAccCentreCount][y]));
    r.centre_n.push_back(static_cast<double>(acc[kAccCentreCount][y]));
    r.centre_ay_lag.push_back(fixed_mean(acc[kAccCentreLagAy][y], acc[kAccCentreLagCount][y]));
    r.centre_n_lag.push_back(static_cast<double>(acc[kAccCentreLagCount][y]));
  }
  for (int y = 0; y < pr.centre_ny; ++y) {
    const int lo = std::max(0, y - 1), hi = std::min(pr.centre_ny - 1, y + 1);
    r.centre_ay.push_back(hi > lo ? r.centre_vy[y] * (r.centre_vy[hi] - r.centre_vy[lo]) /
                                        (r.centre_y[hi] - r.centre_y[lo])
                                  : NAN);
  }
}

// run.h5 root attributes and /parameters: what ran, with which keys.
void write_run_parameters(h5::File& f, const Scene& scene, const RuntimeInfo& info,
                          const HopperProgress& hp) {
  const HopperConfig& h = *scene.hopper;
  const double dt = scene.run.dt;
  h5::write_schema(f, h5::kRunSchema);
  f.attr("/", "kdem_version", info.kdem_version);
  f.attr("/", "backend", info.backend);
  f.attr("/", "kokkos_version", info.kokkos_version);
  f.attr("/", "threads", static_cast<std::int64_t>(info.threads));
  f.attr("/", "device", info.device);
  f.attr("/", "architecture", info.architecture);
  f.attr("/", "scene", scene.source);
  f.attr("/", "units", std::string("reduced: length d (sphere diameter), mass m, time tau = sqrt(d/g)"));
  f.attr("/", "end_reason", hp.end_reason);
  f.group("/parameters");
  const std::pair<const char*, double> params[] = {{"width", h.width},
                                                   {"height", h.height},
                                                   {"depth", h.depth},
                                                   {"opening", h.opening},
                                                   {"diameter", h.diameter},
                                                   {"density", h.density},
                                                   {"mu_wall", h.mu_wall},
                                                   {"mu_side", h.mu_side},
                                                   {"band_height", h.band_height},
                                                   {"band_mu", h.band_mu},
                                                   {"base_spacing", h.base_spacing},
                                                   {"settle_ke", h.settle_ke},
                                                   {"settle_max_time", h.settle_max_time},
                                                   {"outlet_drop", h.outlet_drop},
                                                   {"clog_time", h.clog_time},
                                                   {"drain_max_time", h.drain_max_time},
                                                   {"field_cell", h.field_cell},
                                                   {"field_height", h.field_height},
                                                   {"exit_bin", h.exit_bin},
                                                   {"steady_from", h.steady_from},
                                                   {"steady_to", h.steady_to},
                                                   {"steady_after", h.steady_after},
                                                   {"dt", dt},
                                                   {"skin", scene.neighbor.skin},
                                                   {"kn", scene.contact.kn},
                                                   {"kt", scene.contact.kt},
                                                   {"gamma_n", scene.contact.gamma_n},
                                                   {"gamma_t", scene.contact.gamma_t},
                                                   {"mu", scene.contact.mu},
                                                   {"gravity_y", scene.gravity[1]},
                                                   {"physical_diameter_m", scene.physical.diameter_m},
                                                   {"physical_density_g_cm3", scene.physical.density_g_cm3},
                                                   {"physical_g_m_s2", scene.physical.g_m_s2}};
  for (const auto& [k, v] : params) f.attr("/parameters", k, v);
  f.attr("/parameters", "orifice", std::string(orifice_name(h.orifice)));
  f.attr("/parameters", "contact_law", std::string(contact_law_name(scene.contact.law)));
  f.attr("/parameters", "fill", h.fill);
  f.attr("/parameters", "seed", static_cast<std::int64_t>(scene.run.seed));
  f.attr("/parameters", "sample_every", h.sample_every);
  f.attr("/parameters", "packing_every", h.packing_every);
  f.attr("/parameters", "track_every", h.track_every);
  f.attr("/parameters", "field_every", h.field_every);
  f.attr("/parameters", "stress_every", h.stress_every);
  f.attr("/parameters", "stress_slab", h.stress_slab);
}

// run.h5 measurement groups: N(t), flow, packing, exit profile, field, centre
// line and stress.
void write_run_measurements(h5::File& f, const Scene& scene, const HopperProgress& hp, const HopperResults& r,
                            const kernels::HopperProbe& pr, const kernels::StressProbe& spr) {
  const HopperConfig& h = *scene.hopper;
  const FlowFit& fit = r.fit;
  const FieldResult& field = r.field;
  f.group("/timeseries");
  f.attr("/timeseries", "description",
         std::string("N(t): mobile spheres in the system; t from the start of the drain"));
  f.write("/timeseries/t", hp.t);
  f.write("/timeseries/N", hp.n);
  f.write("/timeseries/fill_fraction", r.fill_fraction);
  f.write("/timeseries/dNdt", r.dndt);
  f.group("/flow");
  f.attr("/flow", "rate", fit.rate);
  f.attr("/flow", "rate_err", fit.rate_err);
  f.attr("/flow", "rate_g_per_s", rate_g_per_s(fit.rate, scene.physical));
  f.attr("/flow", "rate_err_g_per_s", rate_g_per_s(fit.rate_err, scene.physical));
  f.attr("/flow", "t_begin", fit.t_begin);
  f.attr("/flow", "t_end", fit.t_end);
  f.attr("/flow", "points", static_cast<std::int64_t>(fit.points));
  f.attr("/flow", "rate_err_ols", fit.rate_err_ols);
  f.attr("/flow", "batches", static_cast<std::int64_t>(fit.batches));
  f.attr("/flow", "rel_err_target", h.flow_rate_rel_err);
  f.attr("/flow", "units", std::string("particles/tau"));
  f.group("/packing");
  f.write("/packing/t", hp.pack_t);
  f.write("/packing/phi", hp.pack_phi);
  f.attr("/packing", "mean", r.phi_mean);
  f.attr("/packing", "std", r.phi_std);
  f.write("/packing/phi_above", hp.pack_phi_above);
  f.attr("/packing", "mean_above", r.phi_above_mean);
  f.attr("/packing", "std_above", r.phi_above_std);
  f.attr("/packing", "bulk", hp.bulk_packing);
  f.attr("/packing", "description",
         std::string("phi: the opening box -d/2 <= y < d/2 (level with the base spheres); phi_above: the box "
                     "d/2 <= y < 3d/2 on the base's top; both a wide, the opening's") +
             (h.orifice == Orifice::Circle ? " (the orifice: discs of its diameter D)" : ""));
  f.group("/exit");
  f.write("/exit/x", r.exit_x);
  f.write("/exit/h", r.exit_h);
  f.write("/exit/count", r.exit_n);
  f.write("/exit/h_sd", r.exit_h_sd);
  f.write("/exit/speed", r.exit_v);
  f.attr("/exit", "mean_speed", r.exit_speed);
  f.attr("/exit", "mean_speed_centre", r.exit_speed_centre);
  f.write("/exit/samples_x", hp.exit_sample_x);
  f.write("/exit/samples_h", hp.exit_sample_h);
  f.attr("/exit", "samples_dropped", hp.exit_samples_dropped);
  f.attr("/exit", "samples_max", h.exit_samples);
  f.attr("/exit", "description",
         std::string(
             h.orifice == Orifice::Circle
                 ? "h = v^2/2g of spheres in the opening disc, by x = the distance from the orifice's axis; "
                 : "h = v^2/2g of spheres in the opening box, by x from the opening centre; ") +
             "samples_x, samples_h: every sphere in the box at every flow sample (h_sd: their standard "
             "deviation per bin)");
  f.group("/field");
  f.attr("/field", "cell", pr.cell);
  f.attr("/field", "nx", static_cast<std::int64_t>(pr.field_nx));
  f.attr("/field", "ny", static_cast<std::int64_t>(pr.field_ny));
  f.attr("/field", "bulk_speed", field.bulk_speed);
  f.attr("/field", "band_in_pile", static_cast<std::int64_t>(field.band_in_pile));
  f.attr("/field", "band_occupancy", field.band_occupancy);
  f.attr("/field", "samples", hp.flow_samples);
  f.write("/field/vx", field.vx, pr.field_nx);
  f.write("/field/vy", field.vy, pr.field_nx);
  f.write("/field/speed", field.speed, pr.field_nx);
  f.write("/field/count", field.count, pr.field_nx);
  f.write("/field/curve_x", field.curve_x);
  f.write("/field/curve10_y", field.curve10);
  f.write("/field/curve50_y", field.curve50);
  f.group("/centreline");
  f.write("/centreline/y", r.centre_y);
  f.write("/centreline/vy", r.centre_vy);
  f.write("/centreline/ay", r.centre_ay);
  f.write("/centreline/count", r.centre_n);
  if (h.track_every > 0) {  // 0: off, neither computed nor written
    f.write("/centreline/ay_lagrangian", r.centre_ay_lag);
    f.write("/centreline/count_lagrangian", r.centre_n_lag);
    f.attr("/centreline", "track_interval", static_cast<double>(h.track_every) * scene.run.dt);
    f.attr("/centreline", "track_samples", hp.track_samples);
  }
  f.attr("/centreline", "description",
         std::string("|x - width/2| < 1/2, 1x1 cells: ay = vy dvy/dy of the cell means (Eulerian); "
                     "ay_lagrangian = the mean (y(t+T) - 2 y(t) + y(t-T)) / T^2 of spheres tracked by id, "
                     "binned by y(t), T = track_interval (the seed paper's finite differences)"));
  if (r.stress_on) write_stress(f, spr, hp, r.stress);
}

// run.h5 /settle and /final_state (sorted by id); output.final_data gets the
// same end state as a LAMMPS data file.
void write_run_end_state(h5::File& f, const fs::path& out, const Scene& scene, const Engine& engine,
                         int replica, const HopperProgress& hp, const HopperResults& r) {
  const HopperConfig& h = *scene.hopper;
  f.group("/settle");
  f.attr("/settle", "time", r.settle_time);
  f.attr("/settle", "reached", static_cast<std::int64_t>(hp.settle_reached));
  f.attr("/settle", "ke_per_particle", hp.settle_ke);
  f.attr("/settle", "reason", hp.settle_reason);
  f.attr("/settle", "quench", static_cast<std::int64_t>(h.settle_quench));
  f.attr("/settle", "base", static_cast<std::int64_t>(h.settle_base && h.pile.empty()));
  f.attr("/settle", "pile", h.pile);
  f.write("/settle/t", hp.settle_t);
  f.write("/settle/ke_per_particle", hp.settle_ke_series);
  const HostParticles s = engine.snapshot(replica);
  std::vector<std::size_t> order(s.size());
  for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return s.id[a] < s.id[b]; });
  std::vector<std::int64_t> id, type;
  std::vector<double> radius, x, v, w;
  for (std::size_t k : order) {
    id.push_back(s.id[k]);
    type.push_back(s.type[k]);
    radius.push_back(s.radius[k]);
    x.insert(x.end(), s.x[k].begin(), s.x[k].end());
    v.insert(v.end(), s.v[k].begin(), s.v[k].end());
    w.insert(w.end(), s.omega[k].begin(), s.omega[k].end());
  }
  f.group("/final_state");
  f.write("/final_state/id", id);
  f.write("/final_state/type", type);
  f.write("/final_state/radius", radius);
  f.write("/final_state/x", x, 3);
  f.write("/final_state/v", v, 3);
  f.write("/final_state/omega", w, 3);
  // output.final_data: the same end state (base included) as a LAMMPS data file.
  if (!scene.output.final_data.empty()) write_lammps_data((out / scene.output.final_data).string(), s);
}

}  // namespace

// The free surface of the sample just taken, from its per-slab masses.
double sample_surface(const kernels::StressProbe& pr, const StressAcc& a) {
  const std::vector<std::int64_t> moments = to_host(a.moments);
  std::vector<double> mass(static_cast<std::size_t>(pr.slabs));
  for (int k = 0; k < pr.slabs; ++k)
    mass[k] = static_cast<double>(moments[static_cast<std::size_t>(k) * kernels::kSlabMoments]);
  return surface_height(mass, pr.y0, pr.h);
}

double bulk_packing(const HostParticles& s, const HopperConfig& h) {
  const double d = h.diameter;
  std::vector<double> ys;
  for (std::size_t i = 0; i < s.size(); ++i)
    if (s.type[i] == kMobileType) ys.push_back(s.x[i][1]);
  if (ys.size() < 50) return NAN;
  // The free surface: the height below which 98% of the centres lie (a few
  // spheres rest loose on top of a settled pile); the box stays 2 d below it, 4 d
  // above the base (whose flat layer orders the spheres next to it), 2 d from the
  // side walls and, where the hopper is deep enough, from the front and back.
  std::sort(ys.begin(), ys.end());
  const double surface = ys[static_cast<std::size_t>(0.98 * (ys.size() - 1))];
  const double y_lo = 4 * d, y_hi = surface - 2 * d;
  const double x_lo = 2 * d, x_hi = h.width - 2 * d;
  const bool deep = h.depth > 6 * d;
  const double z_lo = deep ? 2 * d : 0.0, z_hi = deep ? h.depth - 2 * d : h.depth;
  if (!(y_hi > y_lo + d) || !(x_hi > x_lo)) return NAN;
  double volume = 0;
  for (std::size_t i = 0; i < s.size(); ++i) {
    const auto& c = s.x[i];
    if (s.type[i] != kMobileType || c[0] < x_lo || c[0] >= x_hi || c[2] < z_lo || c[2] >= z_hi) continue;
    const double r = s.radius[i];
    const double u0 = std::max(y_lo - c[1], -r), u1 = std::min(y_hi - c[1], r);
    if (u1 > u0) volume += kPi * (r * r * (u1 - u0) - (u1 * u1 * u1 - u0 * u0 * u0) / 3.0);
  }
  return volume / ((x_hi - x_lo) * (y_hi - y_lo) * (z_hi - z_lo));
}

// The standard deviation of h in each exit bin over the exit samples (NaN where
// a bin has fewer than two), the spread that kdem plot draws as bars.
std::vector<double> exit_bin_sd(const kernels::HopperProbe& pr, const std::vector<double>& x,
                                const std::vector<double>& h) {
  const auto bins = static_cast<std::size_t>(pr.exit_bins);
  const double from = pr.circle ? 0.0 : pr.half_open;  // the samples' x from the centre, or the radius
  std::vector<double> n(bins, 0.0), sum(bins, 0.0), sum2(bins, 0.0), sd(bins, std::nan(""));
  for (std::size_t k = 0; k < x.size(); ++k) {
    const auto b = std::min(bins - 1, static_cast<std::size_t>(std::max(0.0, (x[k] + from) / pr.exit_bin)));
    n[b] += 1;
    sum[b] += h[k];
    sum2[b] += h[k] * h[k];
  }
  for (std::size_t b = 0; b < bins; ++b)
    if (n[b] >= 2) sd[b] = std::sqrt(std::max(0.0, (sum2[b] - sum[b] * sum[b] / n[b]) / (n[b] - 1)));
  return sd;
}

HopperResults hopper_results(const Scene& scene, const Engine& engine, int replica, const HopperProgress& hp,
                             const kernels::HopperProbe& pr, const kernels::StressProbe& spr,
                             const std::vector<std::vector<std::int64_t>>& acc) {
  const HopperConfig& h = *scene.hopper;
  HopperResults r;
  r.fit = fit_flow_rate(hp.t, hp.n, static_cast<double>(hp.n0), h.steady_from, h.steady_to,
                        static_cast<int>(h.flow_rate_batches), h.steady_after);
  packing_stats(hp.pack_phi, r.phi_mean, r.phi_std);
  packing_stats(hp.pack_phi_above, r.phi_above_mean, r.phi_above_std);
  r.dndt = central_derivative(hp.t, hp.n);
  r.fill_fraction.resize(hp.n.size());
  for (std::size_t i = 0; i < r.fill_fraction.size(); ++i)
    r.fill_fraction[i] = hp.n0 > 0 ? hp.n[i] / static_cast<double>(hp.n0) : 0.0;
  for (int b = 0; b < pr.exit_bins; ++b) {
    r.exit_x.push_back(pr.circle ? (b + 0.5) * pr.exit_bin : -pr.half_open + (b + 0.5) * pr.exit_bin);
    r.exit_h.push_back(fixed_mean(acc[kAccExitH][b], acc[kAccExitCount][b]));
    r.exit_n.push_back(static_cast<double>(acc[kAccExitCount][b]));
  }
  r.exit_h_sd = exit_bin_sd(pr, hp.exit_sample_x, hp.exit_sample_h);
  exit_speeds(acc, h.diameter, r);
  r.field = analyse_field(pr, h.opening, acc[kAccFieldCount], acc[kAccFieldVx], acc[kAccFieldVy]);
  centreline(pr, acc, r);
  r.stress_on = h.stress_every > 0;
  if (r.stress_on) r.stress = analyse_stress(h, spr, hp, acc);
  r.particles_now = engine.particle_count(replica);
  r.mobile_left = r.particles_now - hp.base_count;
  r.settle_time = hp.settle_steps * scene.run.dt;
  return r;
}

// OUT/run.h5 (a sealed file).
void write_run_h5(const fs::path& out, const Scene& scene, const RuntimeInfo& info, const Engine& engine,
                  int replica, const HopperProgress& hp, const HopperResults& r,
                  const kernels::HopperProbe& pr, const kernels::StressProbe& spr) {
  h5::write_sealed((out / "run.h5").string(), [&](h5::File& f) {
    write_run_parameters(f, scene, info, hp);
    write_run_measurements(f, scene, hp, r, pr, spr);
    write_run_end_state(f, out, scene, engine, replica, hp, r);
  });
}

// OUT/summary.json; what could not be measured is null, never 0.
void write_hopper_summary(const fs::path& out, const Scene& scene, const TimestepEstimate& est,
                          const RuntimeInfo& info, const Engine& engine, int replica, std::int64_t steps,
                          const HopperProgress& hp, const HopperResults& r, double wall_seconds,
                          double particle_steps) {
  const HopperConfig& h = *scene.hopper;
  const FlowFit& fit = r.fit;
  nlohmann::json j = summary_header(info, scene, "hopper");
  j["contact_time"] = est.contact_time;
  j["stable_dt"] = est.stable_dt;
  j["opening"] = h.opening;
  j["orifice"] = orifice_name(h.orifice);
  j["mu_wall"] = h.mu_wall;
  j["steps"] = steps;
  j["particles"] = r.particles_now;
  j["particles_inserted"] = hp.inserted;
  j["particles_initial"] = hp.n0;
  j["particles_left"] = r.mobile_left;
  j["settle_time"] = r.settle_time;
  j["settle_reached"] = hp.settle_reached;
  j["settle_ke_per_particle"] = hp.settle_ke;
  j["settle_reason"] = hp.settle_reason;
  j["settle_quench"] = h.settle_quench;
  j["pile"] = h.pile.empty() ? nlohmann::json(nullptr) : nlohmann::json(h.pile);
  auto num = [](double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); };
  j["flow_rate"] = fit.rate;
  j["flow_rate_err"] = num(fit.rate_err);
  j["flow_rate_rel_err"] = num(fit.rate > 0 ? fit.rate_err / fit.rate : NAN);
  j["flow_rate_err_ols"] = fit.rate_err_ols;
  j["flow_rate_batches"] = fit.batches;
  j["flow_rate_g_per_s"] = rate_g_per_s(fit.rate, scene.physical);
  j["flow_rate_err_g_per_s"] = num(rate_g_per_s(fit.rate_err, scene.physical));
  j["flow_fit_points"] = fit.points;
  j["flow_fit_window"] = {fit.t_begin, fit.t_end};
  j["steady_window_time"] = fit.t_end - fit.t_begin;
  j["packing_fraction_outlet"] = num(r.phi_mean);
  j["packing_fraction_outlet_std"] = num(r.phi_std);
  j["packing_samples"] = hp.pack_phi.size();
  j["packing_fraction_above"] = num(r.phi_above_mean);
  j["bulk_packing"] = num(hp.bulk_packing);
  j["packing_fraction_above_std"] = num(r.phi_above_std);
  j["exit_speed"] = num(r.exit_speed);
  j["exit_speed_centre"] = num(r.exit_speed_centre);
  j["clogged"] = hp.end_reason == "clogged";
  j["end_reason"] = hp.end_reason;
  if (r.stress_on) {
    j["stress_samples"] = hp.stress_samples;
    j["janssen_S"] = num(r.stress.fit.S);
    j["janssen_S_err"] = num(r.stress.fit.S_err);
    j["janssen_lambda"] = num(r.stress.fit.lambda);
    j["janssen_lambda_err"] = num(r.stress.fit.lambda_err);
    j["janssen_fit_points"] = r.stress.fit.points;
    j["janssen_converged"] = r.stress.fit.ok;
  }
  j["drain_time"] = hp.t.empty() ? 0.0 : hp.t.back();
  j["wall_seconds"] = wall_seconds;
  j["particle_steps_per_second"] = wall_seconds > 0 ? particle_steps / wall_seconds : 0.0;
  j["list_builds"] = engine.list_builds(replica);  // its own, alone or in a batch
  std::vector<std::string> diagnostics = {"flow_rate"};
  if (h.packing_every > 0) diagnostics.push_back("packing_fraction");
  if (h.field_every > 0) {
    diagnostics.push_back("exit_profile");
    diagnostics.push_back("velocity_field");
    diagnostics.push_back("centreline_acceleration");
  }
  if (h.track_every > 0) diagnostics.push_back("centreline_tracked");
  if (r.stress_on) diagnostics.push_back("stress");
  if (!scene.output.dump.empty()) diagnostics.push_back("dump");
  j["features"] = features_json(engine, diagnostics, replica);
  add_memory_report(j, engine, static_cast<int>(hp.n0 + hp.base_count));
  write_file_atomic((out / "summary.json").string(), j.dump(2) + "\n");
}

}  // namespace hopper_detail
}  // namespace kdem
