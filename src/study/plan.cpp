// `kdem study --plan`: what a study will cost on this build before it runs
// (docs/study.md, "Cost plan").
#include <sched.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <map>
#include <nlohmann/json.hpp>
#include <string>

#include "kdem/hopper.hpp"
#include "kdem/io.hpp"
#include "kdem/run.hpp"
#include "kdem/study.hpp"
#include "study/status.hpp"

namespace fs = std::filesystem;

namespace kdem {
namespace {

// The flow-rate estimate W = C (a - d)^gamma (depth / 1.2) spheres per tau, with
// C and gamma the power-law fits of the seed-size study (width 48, depth 1.2,
// 5 openings, 2 seeds; docs/study.md) at its four wall frictions, interpolated
// linearly in mu_W and held beyond 0.9. It replaces one Beverloo constant
// (0.570, calibrated at mu_W = 0.3), which was 2.2x low at mu_W = 0 and 1.4x
// high at mu_W = 0.9 on that study.
struct FlowLawPoint {
  double mu_wall, C, gamma;
};
constexpr FlowLawPoint kFlowLaw[] = {
    {0.0, 0.8174, 1.66}, {0.3, 0.7463, 1.46}, {0.6, 1.064, 1.204}, {0.9, 1.078, 1.125}};
// Settling: the seed-size piles stopped on the plateau rule after 63 to 98 tau
// (mean 80) against 1.5 T_ff + 10 tau = 55 planned: the pile comes to rest at
// about 2.3 T_ff (T_ff = 30.3 tau there), then the plateau window.
constexpr double kRestAfterFreeFall = 2.3;
// Relative variance of the counted outflow per sphere (a Fano factor: 1 for
// Poisson counting): the batch-means error after time T is about
// sqrt(F / (W T)). Measured at the seed's size (docs/study.md).
constexpr double kOutflowFano = 0.3;

// The wall friction that sets W: the bulk's (mu_wall); a band at the opening
// (band_mu) is the open question the hybrid study answers, so it is not assumed.
double estimated_flow_rate(const HopperConfig& h) {
  // A circular orifice far from the walls: Beverloo's W = C rho_b sqrt(g)
  // (D - k d)^(5/2) with C = 0.58, k = 1.5 and phi_b = 0.6, in spheres per tau
  // (the tests' small silo drains at 1.1 times it).
  if (h.orifice == Orifice::Circle)
    return 0.58 * 0.6 * 6.0 / kPi *
           std::pow(std::max(h.opening - 1.5 * h.diameter, 0.5 * h.diameter) / h.diameter, 2.5);
  const double mu = std::max(0.0, h.mu_wall);
  const std::size_t n = sizeof kFlowLaw / sizeof kFlowLaw[0];
  FlowLawPoint p = kFlowLaw[n - 1];
  for (std::size_t k = 0; k + 1 < n; ++k)
    if (mu < kFlowLaw[k + 1].mu_wall) {
      const double f = (mu - kFlowLaw[k].mu_wall) / (kFlowLaw[k + 1].mu_wall - kFlowLaw[k].mu_wall);
      p = {mu, kFlowLaw[k].C + f * (kFlowLaw[k + 1].C - kFlowLaw[k].C),
           kFlowLaw[k].gamma + f * (kFlowLaw[k + 1].gamma - kFlowLaw[k].gamma)};
      break;
    }
  return p.C * std::pow(std::max(h.opening - h.diameter, 0.5), p.gamma) * (h.depth / 1.2);
}

struct Estimate {
  double settle_time = 0, drain_time = 0;  // tau
  double settle_particle_steps = 0, drain_particle_steps = 0;
  std::string settle_rule, drain_rule;
};

// Settling: the free-fall floor T_ff = sqrt(2 (H - 1.5 d) / g), then until the
// pile comes to rest at kRestAfterFreeFall T_ff; with settle_window the plateau
// is seen that much later. A threshold below 1e-4 per sphere is never reached with
// this contact law, so the settle cap is taken.
void estimate_settle(const Scene& s, double g, double mobile, double base, Estimate& e) {
  const HopperConfig& h = *s.hopper;
  const double t_ff = std::sqrt(2.0 * std::max(0.0, h.height - 1.5 * h.diameter) / g);
  double t = h.settle_max_time;
  e.settle_rule = "time_cap";
  const double rest = kRestAfterFreeFall * t_ff;
  if (h.settle_ke >= 1e-4) {
    t = rest;
    e.settle_rule = "threshold";
  }
  if (h.settle_window > 0 && rest + h.settle_window < t) {
    t = rest + h.settle_window;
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

// The calibration: 300 steps to size the repeats, then the fastest of 3 repeats
// of at least 0.25 s each (a 556-sphere hopper took 0.02 s for 300 steps, which
// one other job on the cores made 200x slower).
constexpr int kCalibrationRepeats = 3;
constexpr double kCalibrationSeconds = 0.25;

// Whether other work shares the cores while the plan calibrates: the processes
// runnable now besides this one's (/proc/loadavg, /proc/self/task), the 1-minute
// load average, the cores this process may use, and its threads.
struct MachineLoad {
  double load1 = -1;
  int others_running = -1, cores = 0, threads = 0;
  bool loaded = false, oversubscribed = false;
};
MachineLoad machine_load(int threads) {
  MachineLoad m;
  m.threads = threads;
  cpu_set_t set;
  m.cores = sched_getaffinity(0, sizeof set, &set) == 0 ? CPU_COUNT(&set) : 0;
  std::ifstream in("/proc/loadavg");  // "0.50 0.40 0.30 3/120 12345": runnable/total 4th
  std::string running;
  double l1 = 0, l5 = 0, l15 = 0;
  if (in >> l1 >> l5 >> l15 >> running) {
    m.load1 = l1;
    int own = 0;  // this process's threads that are running now (the reader among them)
    std::error_code ec;
    for (const auto& e : fs::directory_iterator("/proc/self/task", ec)) {
      std::ifstream st(e.path() / "stat");
      std::string text((std::istreambuf_iterator<char>(st)), std::istreambuf_iterator<char>());
      const auto close = text.rfind(')');
      if (close != std::string::npos && close + 2 < text.size() && text[close + 2] == 'R') ++own;
    }
    m.others_running = std::max(0, std::atoi(running.c_str()) - own);
  }
  m.oversubscribed = m.cores > 0 && threads > m.cores;
  m.loaded = m.cores > 0 && m.others_running >= std::max(1, m.cores / 2);  // the load average lags a minute
  return m;
}

// The larger load of two looks (before and after the calibration), so that a
// job that starts or stops meanwhile is seen.
MachineLoad worse(const MachineLoad& a, const MachineLoad& b) {
  return a.others_running >= b.others_running ? a : b;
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
  c.base =
      static_cast<double>(hopper_base_count(h));  // the base alone: no fill of 45,000 spheres per replica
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
  const RuntimeInfo info = runtime_info();
  const MachineLoad before = machine_load(info.threads);  // before the calibration's own threads run
  const HopperCalibration cal =
      calibrate_hopper(first, static_cast<int>(c0.mobile), 300, kCalibrationRepeats, kCalibrationSeconds);
  const MachineLoad load = worse(before, machine_load(info.threads));
  const double rate = cal.particle_steps_per_second;
  const double g = std::fabs(first.gravity[1]) > 0 ? std::fabs(first.gravity[1]) : 1.0;
  nlohmann::json j, rows = nlohmann::json::array();
  double left_ps = 0, all_ps = 0;
  int replicas_done = 0, piles_done = 0;
  // Each row also says what it runs (its settings and scene overrides, as replica.json records them).
  auto add_row = [&](const std::string& name, const std::string& kind, const Estimate& e, bool done,
                     const std::vector<std::pair<std::string, std::string>>& settings,
                     const std::vector<std::string>& overrides) {
    nlohmann::json set = nlohmann::json::object();
    for (const auto& [k, v] : settings) set[k] = v;
    const double ps = e.settle_particle_steps + e.drain_particle_steps;
    all_ps += ps;
    if (!done) left_ps += ps;
    rows.push_back({{"name", name},
                    {"kind", kind},
                    {"done", done},
                    {"settle_time", e.settle_time},
                    {"settle_rule", e.settle_rule},
                    {"drain_time", e.drain_time},
                    {"drain_rule", e.drain_rule},
                    {"particle_steps", ps},
                    {"wall_seconds", rate > 0 ? ps / rate : 0.0},
                    {"settings", set},
                    {"overrides", overrides}});
  };
  for (const StudyPile& p : st.piles) {
    const Counts c = replica_counts(p.scene, kept);
    Estimate e;
    estimate_settle(p.scene, g, c.mobile, 0.0, e);
    const bool done = detail::pile_done_or_adoptable(st, p);
    piles_done += done;
    std::vector<std::pair<std::string, std::string>> settings;
    for (const auto& kv : st.replicas[static_cast<std::size_t>(p.members.front())].settings)
      if (kv.first != "hopper.opening") settings.push_back(kv);
    add_row(p.name, "pile", e, done, settings, p.overrides);
    nlohmann::json keys = nlohmann::json::object();  // what its settled.h5 records and a drain checks
    for (const auto& [k, v] : pile_key_values(p.scene)) keys[k] = v;
    rows.back()["pile_keys"] = keys;
  }
  for (const StudyReplica& r : st.replicas) {
    const Counts c = replica_counts(r.scene, kept);
    Estimate e;
    if (r.pile < 0) estimate_settle(r.scene, g, c.mobile, c.base, e);
    estimate_drain(r.scene, c.mobile, c.base, e);
    const bool done = detail::replica_done_or_adoptable(st, r);
    replicas_done += done;
    add_row(r.name, "replica", e, done, r.settings, r.overrides);
  }
  j["replicas"] = st.replicas.size();
  j["base_text"] = first.text;
  j["piles"] = st.piles.size();
  j["share_settle"] = st.share_settle;
  j["backend"] = info.backend;
  j["threads"] = info.threads;
  j["device"] = info.device;
  j["architecture"] = info.architecture;
  j["calibration"] = {{"particles", cal.particles},
                      {"steps", cal.steps},
                      {"seconds", cal.seconds},
                      {"particle_steps_per_second", rate},
                      {"repeat_rates", cal.repeat_rates}};
  j["machine"] = {{"cores", load.cores},
                  {"threads", load.threads},
                  {"others_running", load.others_running},
                  {"load_average_1min", load.load1},
                  {"loaded", load.loaded},
                  {"oversubscribed", load.oversubscribed}};
  nlohmann::json law = nlohmann::json::array();
  for (const FlowLawPoint& p : kFlowLaw)
    law.push_back({{"mu_wall", p.mu_wall}, {"C", p.C}, {"gamma", p.gamma}});
  j["model"] = {
      {"flow_law", law}, {"rest_after_free_fall", kRestAfterFreeFall}, {"outflow_fano", kOutflowFano}};
  j["rows"] = rows;
  j["replicas_done"] = replicas_done;
  j["piles_done"] = piles_done;
  // What is left to run (rows not done), and the whole study as if nothing were.
  j["particle_steps"] = left_ps;
  j["wall_seconds"] = rate > 0 ? left_ps / rate : 0.0;
  j["particle_steps_all"] = all_ps;
  j["wall_seconds_all"] = rate > 0 ? all_ps / rate : 0.0;
  if (print) {
    std::printf("plan for study %s: %zu replicas, %zu shared piles%s\n", st.name.c_str(), st.replicas.size(),
                st.piles.size(),
                st.share_settle ? "" : " (share_settle = false: every replica settles its own)");
    std::printf("already done in %s: %d of %zu replicas, %d of %zu piles\n", st.out_dir.c_str(),
                replicas_done, st.replicas.size(), piles_done, st.piles.size());
    std::printf(
        "calibration: %d particles, fastest of %zu repeats: %lld steps in %.3g s: %.3g particle-steps/s "
        "(%s, %d thread(s))\n",
        cal.particles, cal.repeat_rates.size(), static_cast<long long>(cal.steps), cal.seconds, rate,
        info.backend.c_str(), info.threads);
    if (load.loaded)
      std::printf(
          "warning: the machine looks loaded (%d other process(es) running, load average %.2f on %d "
          "core(s)): the rate above is what is left to kdem now, and the times below are long if "
          "that load goes away\n",
          load.others_running, load.load1, load.cores);
    if (load.oversubscribed)
      std::printf("warning: %d threads on %d core(s): oversubscribed (set OMP_NUM_THREADS to at most %d)\n",
                  load.threads, load.cores, load.cores);
    std::printf("%-44s %-8s %9s %-10s %9s %-16s %11s %10s\n", "name", "kind", "settle", "rule", "drain",
                "rule", "part-steps", "wall [h]");
    for (const auto& r : rows)
      std::printf("%-44s %-8s %9.1f %-10s %9.1f %-16s %11.3g %10.3f\n", r["name"].get<std::string>().c_str(),
                  r["done"].get<bool>() ? "done" : r["kind"].get<std::string>().c_str(),
                  r["settle_time"].get<double>(), r["settle_rule"].get<std::string>().c_str(),
                  r["drain_time"].get<double>(), r["drain_rule"].get<std::string>().c_str(),
                  r["particle_steps"].get<double>(), r["wall_seconds"].get<double>() / 3600.0);
    std::printf(
        "to run: %.3g particle-steps, %.2f h on this build (the whole study: %.3g, %.2f h; "
        "estimate: docs/study.md, \"Cost plan\")\n",
        left_ps, j["wall_seconds"].get<double>() / 3600.0, all_ps,
        j["wall_seconds_all"].get<double>() / 3600.0);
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
