// `kdem study --plan`: what a study will cost on this build before it runs
// (docs/study.md, "Cost plan").
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <string>

#include "kdem/hopper.hpp"
#include "kdem/io.hpp"
#include "kdem/run.hpp"
#include "kdem/study.hpp"

namespace fs = std::filesystem;

namespace kdem {
namespace {

// The documented flow-rate estimate: a 2D Beverloo law W = C (a - d)^(3/2)
// (depth / 1.2) spheres per tau, C measured on the default hopper (width 48,
// depth 1.2, a = 14, mu_W = 0.3: W = 26.73 spheres/tau, 26.73 / 13^1.5 = 0.570).
// Wall friction lowers W (by up to ~30% at mu_W = 0.9 in the quick study): the
// estimate then undercounts the drain time.
constexpr double kBeverlooC = 0.570;
// Relative variance of the counted outflow per sphere (a Fano factor: 1 for
// Poisson counting): the batch-means error after time T is about
// sqrt(F / (W T)). Measured at the seed's size (docs/study.md).
constexpr double kOutflowFano = 0.3;

double estimated_flow_rate(const HopperConfig& h) {
  return kBeverlooC * std::pow(std::max(h.opening - h.diameter, 0.5), 1.5) * (h.depth / 1.2);
}

struct Estimate {
  double settle_time = 0, drain_time = 0;  // tau
  double settle_particle_steps = 0, drain_particle_steps = 0;
  std::string settle_rule, drain_rule;
};

// Settling: the free-fall floor T_ff = sqrt(2 (H - 1.5 d) / g), then about half as
// long again until the pile comes to rest; with settle_window the plateau is
// seen that much later. A threshold below 1e-4 per sphere is never reached with
// this contact law, so the settle cap is taken.
void estimate_settle(const Scene& s, double g, double mobile, double base, Estimate& e) {
  const HopperConfig& h = *s.hopper;
  const double t_ff = std::sqrt(2.0 * std::max(0.0, h.height - 1.5 * h.diameter) / g);
  double t = h.settle_max_time;
  e.settle_rule = "time_cap";
  if (h.settle_ke >= 1e-4) {
    t = 1.5 * t_ff;
    e.settle_rule = "threshold";
  }
  if (h.settle_window > 0 && 1.5 * t_ff + h.settle_window < t) {
    t = 1.5 * t_ff + h.settle_window;
    e.settle_rule = "plateau";
  }
  e.settle_time = std::min(t, h.settle_max_time);
  e.settle_particle_steps = (mobile + base) * std::ceil(e.settle_time / s.run.dt);
}

// Draining at the estimated W: into the steady window, then until the error
// target (flow_rate_rel_err) or the window's end, else to the stop fraction or
// empty (plus clog_time, the wait that ends a drain that stalls).
void estimate_drain(const Scene& s, double n0, double base, Estimate& e) {
  const HopperConfig& h = *s.hopper;
  const double w = estimated_flow_rate(h);
  double to_window = (1.0 - h.steady_from) * n0 / w;
  if (h.steady_after > 0) to_window = std::min(to_window, h.steady_after);
  const double window = (1.0 - h.steady_to) * n0 / w - to_window;
  double t = (1.0 - h.drain_stop_fraction) * n0 / w + (h.drain_stop_fraction > 0 ? 0.0 : h.clog_time);
  e.drain_rule = h.drain_stop_fraction > 0 ? "stop_fraction" : "empty or stalled";
  if (h.flow_rate_rel_err > 0) {
    const double need =
        std::max(h.flow_rate_min_time, kOutflowFano / (w * h.flow_rate_rel_err * h.flow_rate_rel_err));
    if (need < window && to_window + need < t) {
      t = to_window + need;
      e.drain_rule = "flow_rate_known";
    }
  }
  e.drain_time = std::min(t, h.drain_max_time);
  const double left = std::max(0.0, n0 - w * e.drain_time);
  e.drain_particle_steps = (0.5 * (n0 + left) + base) * std::ceil(e.drain_time / s.run.dt);
}

// Spheres kept by the fill (computed exactly, cached per fill) and base spheres.
struct Counts {
  double mobile = 0, base = 0;
};
Counts replica_counts(const Scene& s, std::map<std::string, double>& kept_cache) {
  const HopperConfig& h = *s.hopper;
  char key[256];
  std::snprintf(key, sizeof key, "%.17g %.17g %.17g %.17g %lld %llu", h.width, h.height, h.depth, h.diameter,
                static_cast<long long>(h.fill), static_cast<unsigned long long>(s.run.seed));
  auto it = kept_cache.find(key);
  if (it == kept_cache.end())
    it = kept_cache.emplace(key, static_cast<double>(build_pile(h, s.run.seed).particles.size())).first;
  Counts c;
  c.mobile = it->second;
  c.base = static_cast<double>(build_hopper(h, 1).base_count);
  return c;
}

}  // namespace

StudyCosts estimate_study_costs(const Study& st) {
  std::map<std::string, double> kept;
  const Scene& first = st.replicas.front().scene;
  const double g = std::fabs(first.gravity[1]) > 0 ? std::fabs(first.gravity[1]) : 1.0;
  StudyCosts costs;
  for (const StudyPile& p : st.piles) {
    const Counts c = replica_counts(p.scene, kept);
    Estimate e;
    estimate_settle(p.scene, g, c.mobile, 0.0, e);
    costs.pile.push_back(e.settle_particle_steps);
  }
  for (const StudyReplica& r : st.replicas) {
    const Counts c = replica_counts(r.scene, kept);
    Estimate e;
    if (r.pile < 0) estimate_settle(r.scene, g, c.mobile, c.base, e);
    estimate_drain(r.scene, c.mobile, c.base, e);
    costs.replica.push_back(e.settle_particle_steps + e.drain_particle_steps);
  }
  return costs;
}

nlohmann::json make_study_plan(const Study& st, bool print) {
  std::map<std::string, double> kept;
  const Scene& first = st.replicas.front().scene;
  const Counts c0 = replica_counts(first, kept);
  const HopperCalibration cal = calibrate_hopper(first, static_cast<int>(c0.mobile), 300);
  const RuntimeInfo info = runtime_info();
  const double rate = cal.particle_steps_per_second;
  const double g = std::fabs(first.gravity[1]) > 0 ? std::fabs(first.gravity[1]) : 1.0;
  nlohmann::json j, rows = nlohmann::json::array();
  double total_ps = 0;
  auto add_row = [&](const std::string& name, const std::string& kind, const Estimate& e) {
    const double ps = e.settle_particle_steps + e.drain_particle_steps;
    total_ps += ps;
    rows.push_back({{"name", name},
                    {"kind", kind},
                    {"settle_time", e.settle_time},
                    {"settle_rule", e.settle_rule},
                    {"drain_time", e.drain_time},
                    {"drain_rule", e.drain_rule},
                    {"particle_steps", ps},
                    {"wall_seconds", rate > 0 ? ps / rate : 0.0}});
  };
  for (const StudyPile& p : st.piles) {
    const Counts c = replica_counts(p.scene, kept);
    Estimate e;
    estimate_settle(p.scene, g, c.mobile, 0.0, e);
    add_row(p.name, "pile", e);
  }
  for (const StudyReplica& r : st.replicas) {
    const Counts c = replica_counts(r.scene, kept);
    Estimate e;
    if (r.pile < 0) estimate_settle(r.scene, g, c.mobile, c.base, e);
    estimate_drain(r.scene, c.mobile, c.base, e);
    add_row(r.name, "replica", e);
  }
  j["replicas"] = st.replicas.size();
  j["piles"] = st.piles.size();
  j["share_settle"] = st.share_settle;
  j["backend"] = info.backend;
  j["threads"] = info.threads;
  j["device"] = info.device;
  j["architecture"] = info.architecture;
  j["calibration"] = {{"particles", cal.particles},
                      {"steps", cal.steps},
                      {"seconds", cal.seconds},
                      {"particle_steps_per_second", rate}};
  j["model"] = {{"beverloo_C", kBeverlooC}, {"outflow_fano", kOutflowFano}};
  j["rows"] = rows;
  j["particle_steps"] = total_ps;
  j["wall_seconds"] = rate > 0 ? total_ps / rate : 0.0;
  if (print) {
    std::printf("plan for study %s: %zu replicas, %zu shared piles%s\n", st.name.c_str(), st.replicas.size(),
                st.piles.size(),
                st.share_settle ? "" : " (share_settle = false: every replica settles its own)");
    std::printf("calibration: %d particles, %lld steps in %.3g s: %.3g particle-steps/s (%s, %d thread(s))\n",
                cal.particles, static_cast<long long>(cal.steps), cal.seconds, rate, info.backend.c_str(),
                info.threads);
    std::printf("%-44s %-8s %9s %-10s %9s %-16s %11s %10s\n", "name", "kind", "settle", "rule", "drain",
                "rule", "part-steps", "wall [h]");
    for (const auto& r : rows)
      std::printf("%-44s %-8s %9.1f %-10s %9.1f %-16s %11.3g %10.3f\n", r["name"].get<std::string>().c_str(),
                  r["kind"].get<std::string>().c_str(), r["settle_time"].get<double>(),
                  r["settle_rule"].get<std::string>().c_str(), r["drain_time"].get<double>(),
                  r["drain_rule"].get<std::string>().c_str(), r["particle_steps"].get<double>(),
                  r["wall_seconds"].get<double>() / 3600.0);
    std::printf("total: %.3g particle-steps, %.2f h on this build (estimate: docs/study.md, \"Cost plan\")\n",
                total_ps, j["wall_seconds"].get<double>() / 3600.0);
  }
  return j;
}

int plan_study(const Study& st) {
  const nlohmann::json plan = make_study_plan(st, true);
  std::error_code ec;
  fs::create_directories(st.out_dir, ec);
  if (ec) throw InputError("output.dir '" + st.out_dir + "' cannot be created: " + ec.message());
  write_file_atomic((fs::path(st.out_dir) / "plan.json").string(), plan.dump(2) + "\n");
  return 0;
}

}  // namespace kdem
