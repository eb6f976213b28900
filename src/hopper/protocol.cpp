// The hopper protocol around the engine: settle on a temporary floor, drain
// through the opening, measure on the device, stop by the drain rules, and the
// drivers that run one hopper (with checkpoints) or a batch of them.
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>

#include "core/run_summary.hpp"
#include "hopper/detail.hpp"
#include "kdem/errors.hpp"
#include "kdem/memory.hpp"
#include "kdem/progress.hpp"
#include "kdem/snapshot.hpp"

namespace fs = std::filesystem;

namespace kdem {

using namespace hopper_detail;

namespace {

// Mobile spheres resting in or just above the opening (|x - xc| < a/2, or
// within D/2 of the orifice's axis; -r <= y < 2d, speed below 0.1 sqrt(g d)): when the outflow has stopped,
// these are an arch (a clog); without them the hopper has drained down to its stagnant zones. A sphere
// falling through the opening is not resting.
int spheres_over_opening(const HostParticles& s, const HopperConfig& h, const kernels::HopperProbe& probe,
                         double g) {
  const double slow = 0.1 * std::sqrt(g * h.diameter);
  int count = 0;
  for (std::size_t i = 0; i < s.size(); ++i) {
    const double speed2 = s.v[i][0] * s.v[i][0] + s.v[i][1] * s.v[i][1] + s.v[i][2] * s.v[i][2];
    double across;
    if (s.type[i] == kMobileType && kernels::over_outlet(probe, s.x[i][0], s.x[i][2], across) &&
        s.x[i][1] >= -0.5 * h.diameter && s.x[i][1] < 2 * h.diameter && speed2 < slow * slow)
      ++count;
  }
  return count;
}

WallSet hopper_walls(const HopperConfig& h, const ContactParams& contact, bool with_floor) {
  WallSet ws;
  WallParams side;
  side.axis = 0;
  side.has_lo = side.has_hi = true;
  side.lo = 0.0;
  side.hi = h.width;
  side.contact = contact;
  side.contact.mu = h.mu_side;
  ws.wall[ws.count++] = side;
  WallParams face;
  face.axis = 2;
  face.has_lo = face.has_hi = true;
  face.lo = 0.0;
  face.hi = h.depth;
  face.contact = contact;
  face.contact.mu = h.mu_wall;
  if (h.band_height > 0) {
    face.has_band = true;
    face.band_below_y = h.band_height;
    face.band_mu = h.band_mu;
  }
  ws.wall[ws.count++] = face;
  if (with_floor) {  // the temporary plane on top of the base: y = r
    WallParams floor;
    floor.axis = 1;
    floor.has_lo = true;
    floor.lo = 0.5 * h.diameter;
    floor.contact = contact;
    ws.wall[ws.count++] = floor;
  }
  return ws;
}

kernels::HopperProbe make_probe(const HopperConfig& h, double g) {
  kernels::HopperProbe p;
  p.xc = 0.5 * h.width;
  p.zc = 0.5 * h.depth;
  p.half_open = 0.5 * h.opening;
  p.circle = h.orifice == Orifice::Circle ? 1 : 0;
  p.box_lo_y = -0.5 * h.diameter;
  p.box_hi_y = 0.5 * h.diameter;
  p.above_lo_y = 0.5 * h.diameter;  // the base spheres' top
  p.above_hi_y = 1.5 * h.diameter;
  p.exit_bin = h.exit_bin;
  const double across = p.circle ? p.half_open : h.opening;  // the exit profile's extent
  p.exit_bins = std::max(1, static_cast<int>(std::ceil(across / h.exit_bin - 1e-9)));
  p.cell = h.field_cell;
  p.field_nx = std::max(1, static_cast<int>(std::ceil(h.width / h.field_cell - 1e-9)));
  p.field_ny = std::max(1, static_cast<int>(std::ceil(h.field_height / h.field_cell - 1e-9)));
  p.centre_ny = std::max(1, static_cast<int>(std::ceil(h.field_height - 1e-9)));
  p.g = g;
  return p;
}

kernels::StressProbe make_stress_probe(const HopperConfig& h) {
  kernels::StressProbe p;
  p.y0 = 0.0;  // the base
  p.h = h.stress_slab;
  p.slabs = std::max(1, static_cast<int>(std::ceil(h.height / h.stress_slab - 1e-9)));
  p.area = h.width * h.depth;
  return p;
}

// One hopper's protocol on one replica of an engine: fill, settle -> drain ->
// done with its own thresholds, walls and outlet, its measurements on its own
// particle range, its outputs. The single run (a batch of one, run_hopper) and
// every member of a batch (run_hopper_batch) go through this one code path, so
// a batch member's results are its single run's.
class HopperReplica {
 public:
  HopperReplica(const Scene& scene_in, const RuntimeInfo& info) : scene_(scene_in), info_(info) {
    const HopperConfig& h = *scene_.hopper;
    std::fprintf(stderr, "kdem %s | backend %s | Kokkos %s | %d thread(s) | hopper a=%g mu_W=%g seed=%llu\n",
                 info.kdem_version.c_str(), info.backend.c_str(), info.kokkos_version.c_str(), info.threads,
                 h.opening, h.mu_wall, static_cast<unsigned long long>(scene_.run.seed));
    out_ = scene_.output.dir;
    std::error_code ec;
    fs::create_directories(out_, ec);
    if (ec) throw InputError("output.dir '" + out_.string() + "' cannot be created: " + ec.message());
    est_ = hopper_timestep_estimate(scene_, g_);
    apply_timestep_policy(scene_, est_);
    dt_ = scene_.run.dt;
    std::fprintf(stderr,
                 "[dt] %.4g (%s contact time %.4g at impact speed %.3g: t_c/%.0f; stable limit %.3g)\n", dt_,
                 normal_law_name(est_.law), est_.contact_time, est_.impact_speed, est_.contact_time / dt_,
                 est_.stable_dt);
    probe_ = make_probe(h, g_);
    acc_.allocate(probe_);
    allocate_exit_samples(h);
    stress_probe_ = make_stress_probe(h);
    stress_acc_.allocate(stress_probe_);
    settle_cap_ = static_cast<std::int64_t>(std::ceil(h.settle_max_time / dt_));
    // The fill starts at rest, so its kinetic energy is small at first: settling
    // cannot end before a sphere from the top of the box could have reached the floor.
    fall_steps_ = static_cast<std::int64_t>(
        std::ceil(std::sqrt(2.0 * std::max(0.0, h.height - 1.5 * h.diameter) / g_) / dt_));
    settle_window_steps_ = static_cast<std::int64_t>(std::ceil(h.settle_window / dt_));
    clog_steps_ = static_cast<std::int64_t>(std::ceil(h.clog_time / dt_));
    drain_cap_ = static_cast<std::int64_t>(std::ceil(h.drain_max_time / dt_));
  }
  HopperReplica(const HopperReplica&) = delete;
  HopperReplica& operator=(const HopperReplica&) = delete;

  // |gravity| and the timestep estimate of a hopper scene (spheres falling
  // through the box height hit at up to sqrt(2 g H)).
  static TimestepEstimate hopper_timestep_estimate(const Scene& scene, double& g) {
    const HopperConfig& h = *scene.hopper;
    g = std::sqrt(scene.gravity[0] * scene.gravity[0] + scene.gravity[1] * scene.gravity[1] +
                  scene.gravity[2] * scene.gravity[2]);
    if (!(g > 0)) throw InputError(scene.source + ": a hopper needs gravity ([gravity] g must be non-zero)");
    const double sphere_mass = h.density * M_PI * h.diameter * h.diameter * h.diameter / 6.0;
    return estimate_timestep(scene.contact, 0.5 * sphere_mass, 0.25 * h.diameter,
                             scene.run.max_speed > 0 ? scene.run.max_speed : std::sqrt(2.0 * g * h.height),
                             scene.run.dt_fraction);
  }

  const Scene& scene() const { return scene_; }
  const HopperProgress& progress() const { return hp_; }
  double dt() const { return dt_; }
  std::int64_t settle_cap() const { return settle_cap_; }
  bool done() const { return hp_.phase == Phase::Done; }

  // A fresh run: the filled hopper (also written as OUT/initial.data) as the
  // engine's scene for the settle phase.
  ReplicaSpec fill() {
    const HopperConfig& h = *scene_.hopper;
    const HopperBuild b = h.settle_base ? build_hopper(h, scene_.run.seed) : build_pile(h, scene_.run.seed);
    hp_.base_count = b.base_count;
    hp_.inserted = b.inserted;
    std::fprintf(stderr, "[fill] %d spheres inserted, %zu kept after overlap deletion, %d base spheres\n",
                 b.inserted, b.particles.size() - b.base_count, b.base_count);
    // The filled hopper as a LAMMPS data file: the same scene can be run in LAMMPS.
    write_lammps_data((out_ / "initial.data").string(), b.particles);
    remove_checkpoints(out_.string());
    return {settle_options(), b.particles, std::vector<int>{kBaseType}};
  }

  // A drain from hopper.pile: the pile's settle record, and the pile with this
  // scene's base as the state to restore (into an engine made with
  // settle_options()); then attach() and start_pile_drain().
  EngineState pile_start() {
    const EngineState pile = read_pile(scene_, hp_);
    int base = 0;
    EngineState st = pile_with_base(*scene_.hopper, pile, base);
    hp_.base_count = base;
    std::fprintf(stderr, "[pile] %s: %zu settled spheres, settle %s after %.4g tau; %d base spheres put in\n",
                 scene_.hopper->pile.c_str(), pile.particles.size(), hp_.settle_reason.c_str(),
                 hp_.settle_steps * dt_, base);
    return st;
  }

  // Settling without the base has ended (phase Pile): writes OUT/settled.h5 from
  // the engine's state. With settle_only the run is done; otherwise returns the
  // pile with the base, to restore into a new engine before start_pile_drain().
  EngineState settled(const EngineState& pile) {
    write_pile(out_, scene_, hp_, pile);
    std::fprintf(stderr, "%s[settle] %s: %s after %.4g tau: mean KE per sphere %.3g; pile written to %s\n",
                 progress_ && isatty(fileno(stderr)) ? "\n" : "", out_.c_str(), hp_.settle_reason.c_str(),
                 hp_.settle_steps * dt_, hp_.settle_ke, (out_ / "settled.h5").c_str());
    if (scene_.hopper->settle_only) {
      hp_.phase = Phase::Done;
      hp_.end_reason = "settled";
      return {};
    }
    int base = 0;
    EngineState st = pile_with_base(*scene_.hopper, pile, base);
    hp_.base_count = base;
    return st;
  }

  bool pile_ready() const { return hp_.phase == Phase::Pile; }
  void start_pile_drain() { start_drain(step()); }

  // A resumed run: progress, accumulators and series record from OUT's latest
  // sound checkpoint, and the engine state to restore (into an engine made with
  // settle_options()).
  EngineState read_resume() {
    std::vector<std::vector<std::int64_t>> acc_host;
    EngineState st;
    const fs::path file = choose_checkpoint(out_);
    try {
      st = read_checkpoint(file, hp_, acc_host, series_record_);
    } catch (const std::runtime_error& e) {
      throw InputError(file.string() + " is not a readable kdem checkpoint (" + e.what() +
                       "); start the run again without --resume");
    }
    set_damaged_checkpoints_aside(out_);
    const auto views = acc_list(acc_, stress_acc_);
    for (std::size_t k = 0; k < views.size(); ++k) from_host(views[k], acc_host[k]);
    resumed_ = true;
    return st;
  }

  // The settle phase's scene; a resumed engine keeps the settle wall columns too.
  EngineOptions settle_options() const {
    EngineOptions opt = engine_options(scene_);
    opt.walls = hopper_walls(*scene_.hopper, scene_.contact, /*with_floor=*/true);
    opt.outlet = false;
    return opt;
  }

  // Binds the replica to replica r of a set-up (or restored) engine and opens
  // its snapshot outputs; `progress` (may be null) is the single run's line.
  // `step_offset`: the replica's step at the engine's step 0 (a batch restored
  // from piles starts at 0, each replica at its pile's step).
  void attach(Engine& engine, int r, Progress* progress, std::int64_t step_offset = 0) {
    engine_ = &engine;
    r_ = r;
    progress_ = progress;
    step_offset_ = step_offset;
    if (hp_.phase == Phase::Drain) {
      open_outlet();
      prepare_tracking();
    }
    if (series_) return;  // a new engine for the drain from the pile: outputs stay open
    series_ = std::make_unique<ParticleSeries>(
        out_, scene_.output.dump.empty() ? fs::path() : out_ / scene_.output.dump,
        scene_.output.snapshots_h5);
    if (resumed_)
      series_->resume(series_record_, step());
    else
      series_->start();
    if (!resumed_ && step() == 0) write_snapshot(0);
  }

  int particles() const { return engine_->particle_count(r_); }
  // This replica's step: its engine's, plus where the replica started (attach()).
  std::int64_t step() const { return engine_->current_step() + step_offset_; }

  // Before each engine step: the particle-steps this replica is about to take.
  void before_step() { particle_steps_ += particles(); }

  // After each engine step: the protocol's step (phase changes, samples, end).
  void after_step() {
    const HopperConfig& h = *scene_.hopper;
    const std::int64_t step = this->step();
    if (hp_.phase == Phase::Settle) {
      hp_.settle_steps = step;
      if (step % h.settle_check_every == 0 || step >= settle_cap_) settle_check(step);
    } else if (hp_.phase == Phase::Drain) {
      drain_step(step);
    }
    if (step % scene_.output.dump_every == 0) write_snapshot(step);  // dump_every > 0: the parser
  }

  void checkpoint() {
    if (track_.stamp.extent(0) > 0) {  // the ring travels in the progress record
      hp_.track_x = ring_to_host(track_.x);
      hp_.track_y = ring_to_host(track_.y);
      hp_.track_z = ring_to_host(track_.z);  // empty for the slot
      hp_.track_stamp = ring_to_host(track_.stamp);
    }
    write_checkpoint(out_, scene_, *engine_, hp_, acc_, stress_acc_, series_->record());
  }

  template <class View>
  static std::vector<typename View::value_type> ring_to_host(const View& v) {
    auto h = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), v);
    return std::vector<typename View::value_type>(h.data(), h.data() + h.size());
  }
  template <class View>
  static void ring_from_host(const View& v, const std::vector<typename View::value_type>& data) {
    auto h = Kokkos::create_mirror_view(v);
    std::copy(data.begin(), data.end(), h.data());
    Kokkos::deep_copy(v, h);
  }

  // The ring of tracked positions, allocated for the replica's ids when the drain
  // starts (or a drain is resumed, from the checkpoint's copy), outside the steps.
  // A resumed engine may hold fewer ids than the drain started with (the sphere
  // of the largest id may have left), so the ring keeps the checkpoint's rows.
  void prepare_tracking() {
    if (scene_.hopper->track_every <= 0 || track_.stamp.extent(0) > 0) return;
    const std::size_t saved = hp_.track_x.size() / 3;
    const int present = engine_->id_slots(r_);
    if (saved > 0 && (hp_.track_x.size() % 3 != 0 || saved < static_cast<std::size_t>(present)))
      throw InputError(out_.string() + ": the checkpoint's tracked positions are for " +
                       std::to_string(saved) + " ids, the particles have ids up to " +
                       std::to_string(present - 1) + "; start the run again without --resume");
    const bool with_z = scene_.hopper->orifice == Orifice::Circle;
    if (saved > 0 && with_z && hp_.track_z.size() != hp_.track_x.size())
      throw InputError(out_.string() +
                       ": the checkpoint holds no tracked z for the orifice's centre line; start "
                       "the run again without --resume");
    track_.allocate(saved > 0 ? static_cast<int>(saved) : present, with_z);
    if (saved == 0) return;
    ring_from_host(track_.x, hp_.track_x);
    ring_from_host(track_.y, hp_.track_y);
    if (with_z) ring_from_host(track_.z, hp_.track_z);
    ring_from_host(track_.stamp, hp_.track_stamp);
  }

  // One sample of the tracked positions (kernels::track_centre_line).
  void track_sample(int begin, int end) {
    const HopperConfig& h = *scene_.hopper;
    kernels::track_centre_line<ExecSpace>(engine_->execution_space(), engine_->device_particles(), begin, end,
                                          static_cast<int>(engine_->id_offset(r_)), probe_, track_, acc_,
                                          hp_.track_samples, h.track_every * dt_);
    hp_.track_samples += 1;
  }

  // The finished run's outputs (run.h5, summary.json; the checkpoint removed)
  // and its summary on stdout. `wall` is the seconds its engine has run.
  void finish(double wall) {
    const HopperConfig& h = *scene_.hopper;
    series_->close();
    if (h.settle_only) return finish_pile(wall);
    std::vector<std::vector<std::int64_t>> acc_host;
    for (const auto& v : acc_list(acc_, stress_acc_)) acc_host.push_back(to_host(v));
    const HopperResults results = hopper_results(scene_, *engine_, r_, hp_, probe_, stress_probe_, acc_host);
    write_run_h5(out_, scene_, info_, *engine_, r_, hp_, results, probe_, stress_probe_);
    write_hopper_summary(out_, scene_, est_, info_, *engine_, r_, step(), hp_, results, wall,
                         particle_steps_);
    remove_checkpoints(out_.string());
    print_summary(results, wall);
  }

  // The run's summary on stdout, as in summary.json.
  void print_summary(const HopperResults& headline, double wall) const {
    const HopperConfig& h = *scene_.hopper;
    const FlowFit& fit = headline.fit;
    const double phi = headline.phi_mean, phi_sd = headline.phi_std;
    std::printf("hopper a = %g, mu_W = %g, seed %llu (%s)\n", h.opening, h.mu_wall,
                static_cast<unsigned long long>(scene_.run.seed), scene_.source.c_str());
    std::printf("  spheres        %lld after overlap deletion of %lld inserted\n",
                static_cast<long long>(hp_.n0), static_cast<long long>(hp_.inserted));
    std::printf("  settle         %.4g tau, mean KE per sphere %.3g (%s)%s%s\n", hp_.settle_steps * dt_,
                hp_.settle_ke, hp_.settle_reason.c_str(), h.pile.empty() ? "" : ", from pile ",
                h.pile.c_str());
    // As summary.json: what could not be measured says so (null there), never 0.
    if (fit.points < 2)
      std::printf("  flow rate      none (fewer than 2 N(t) samples in the steady window)\n");
    else
      std::printf(
          "  flow rate      W = %.4g +- %s spheres/tau = %.4g g/s (fit over t = %.4g..%.4g, %d points; "
          "error by batch means)\n",
          fit.rate, std::isfinite(fit.rate_err) ? format_g(fit.rate_err, 2).c_str() : "n/a (< 4 batches)",
          rate_g_per_s(fit.rate, scene_.physical), fit.t_begin, fit.t_end, fit.points);
    if (hp_.pack_phi.empty())
      std::printf("  packing        none (no sample in the steady window)\n");
    else
      std::printf("  packing        %.4g +- %s at the opening (%zu samples)\n", phi,
                  hp_.pack_phi.size() > 1 ? format_g(phi_sd, 2).c_str() : "n/a", hp_.pack_phi.size());
    std::printf("  end            %s after %.4g tau of drain, %lld spheres left\n", hp_.end_reason.c_str(),
                hp_.t.empty() ? 0.0 : hp_.t.back(), static_cast<long long>(particles() - hp_.base_count));
    std::printf("  run            %.1f s, %.3g particle-steps/s, %d thread(s) %s\n", wall,
                wall > 0 ? particle_steps_ / wall : 0.0, info_.threads, info_.backend.c_str());
    std::printf("  outputs        %s/summary.json, %s/run.h5 (kdem plot %s)\n", out_.c_str(), out_.c_str(),
                out_.c_str());
  }

 private:
  Scene scene_;
  RuntimeInfo info_;
  fs::path out_;
  double g_ = 0, dt_ = 0;
  TimestepEstimate est_;
  HopperProgress hp_;
  kernels::HopperProbe probe_;
  Acc acc_;
  using ExitBuf = Kokkos::View<double* [2], MemSpace>;
  ExitBuf exit_buf_;               // one flow sample's exit spheres (device)
  ExitBuf::HostMirror exit_host_;  // ... and their host copy
  kernels::StressProbe stress_probe_;
  StressAcc stress_acc_;
  kernels::TrackRing<MemSpace> track_;  // allocated at the first tracked sample (track_sample())
  std::int64_t settle_cap_ = 0, fall_steps_ = 0, settle_window_steps_ = 0, clog_steps_ = 0, drain_cap_ = 0;
  bool resumed_ = false;
  Engine* engine_ = nullptr;
  int r_ = 0;
  std::int64_t step_offset_ = 0;  // see attach()
  Progress* progress_ = nullptr;
  std::unique_ptr<ParticleSeries> series_;  // the dump and snapshots (attach())
  SeriesRecord series_record_;              // what a resumed run's checkpoint records of them
  double particle_steps_ = 0;

  // A settle_only run's summary.json: the pile in OUT/settled.h5 and its cost.
  void finish_pile(double wall) {
    nlohmann::json j = summary_header(info_, scene_, "hopper_pile");
    j["steps"] = step();
    j["particles_inserted"] = hp_.inserted;
    j["particles"] = particles();
    j["settle_time"] = hp_.settle_steps * dt_;
    j["settle_reached"] = hp_.settle_reached;
    j["settle_reason"] = hp_.settle_reason;
    j["settle_ke_per_particle"] = hp_.settle_ke;
    j["pile"] = (out_ / "settled.h5").string();
    j["wall_seconds"] = wall;
    j["particle_steps"] = particle_steps_;
    j["particle_steps_per_second"] = wall > 0 ? particle_steps_ / wall : 0.0;
    write_file_atomic((out_ / "summary.json").string(), j.dump(2) + "\n");
    remove_checkpoints(out_.string());
    std::printf("hopper pile, seed %llu (%s): %d spheres settled (%s) after %.4g tau in %.1f s -> %s\n",
                static_cast<unsigned long long>(scene_.run.seed), scene_.source.c_str(), particles(),
                hp_.settle_reason.c_str(), hp_.settle_steps * dt_, wall, (out_ / "settled.h5").c_str());
  }

  void write_snapshot(std::int64_t step) {
    if (!series_->enabled()) return;
    series_->write(step, step * dt_, engine_->snapshot(r_));
  }

  // Settling ends at the first check past the free-fall floor with the mean KE
  // per sphere below settle_ke (threshold), or with no new minimum of it for
  // settle_window (plateau: the pile creeps at a level this contact law does
  // not leave), or at settle_max_time (time_cap).
  void settle_check(std::int64_t step) {
    const HopperConfig& h = *scene_.hopper;
    const std::int64_t mobile = particles() - hp_.base_count;
    hp_.settle_ke = mobile > 0 ? engine_->kinetic_energy(r_) / mobile : 0.0;
    hp_.settle_t.push_back(step * dt_);
    hp_.settle_ke_series.push_back(hp_.settle_ke);
    const bool past_floor = step >= fall_steps_;
    if (past_floor && (hp_.settle_min_step < 0 || hp_.settle_ke < hp_.settle_min_ke)) {
      hp_.settle_min_ke = hp_.settle_ke;
      hp_.settle_min_step = step;
    }
    if (past_floor && hp_.settle_ke < h.settle_ke)
      hp_.settle_reason = "threshold";
    else if (past_floor && settle_window_steps_ > 0 && step - hp_.settle_min_step >= settle_window_steps_)
      hp_.settle_reason = "plateau";
    else if (step >= settle_cap_)
      hp_.settle_reason = "time_cap";
    else
      return;
    hp_.settle_reached = hp_.settle_reason != "time_cap";
    if (h.settle_base)
      start_drain(step);
    else
      hp_.phase = Phase::Pile;
  }

  void open_outlet() {
    const HopperConfig& h = *scene_.hopper;
    engine_->set_walls(r_, hopper_walls(h, scene_.contact, false));
    engine_->set_outlet(r_, true, -h.outlet_drop);
  }

  void start_drain(std::int64_t step) {
    const HopperConfig& h = *scene_.hopper;
    hp_.phase = Phase::Drain;
    hp_.drain_start = step;
    open_outlet();
    prepare_tracking();
    if (h.settle_quench) engine_->quench(r_);
    hp_.n0 = particles() - hp_.base_count;
    hp_.bulk_packing = bulk_packing(engine_->snapshot(r_), h);
    hp_.last_count = hp_.n0;
    hp_.last_removal = step;
    hp_.t.push_back(0.0);
    hp_.n.push_back(static_cast<double>(hp_.n0));
    if (progress_) progress_->set_phase("drain");
    std::fprintf(stderr,
                 "%s[settle] %s: %s after %.4g tau%s: mean KE per sphere %.3g (threshold %.3g)%s; draining "
                 "%lld spheres\n",
                 progress_ && isatty(fileno(stderr)) ? "\n" : "", out_.c_str(),
                 hp_.settle_reached ? "settled" : "NOT settled (time cap reached)", hp_.settle_steps * dt_,
                 hp_.settle_reason == "plateau" ? " (plateau: no new KE minimum for settle_window)" : "",
                 hp_.settle_ke, h.settle_ke, h.settle_quench ? ", quenched" : "",
                 static_cast<long long>(hp_.n0));
  }

  // Room for one flow sample's spheres in the opening box (x from its centre, h):
  // four times what a box of a x d x depth (a D x d x D box around the orifice)
  // holds at any packing of d spheres.
  void allocate_exit_samples(const HopperConfig& h) {
    if (h.exit_samples <= 0 || h.field_every <= 0) return;
    const double per_row = std::ceil(h.opening / h.diameter) + 2,
                 per_depth = std::ceil((h.orifice == Orifice::Circle ? h.opening : h.depth) / h.diameter) + 2;
    exit_buf_ = ExitBuf(Kokkos::view_alloc(Kokkos::WithoutInitializing, "kdem::exit_samples"),
                        static_cast<std::size_t>(4 * per_row * per_depth));
    exit_host_ = Kokkos::create_mirror_view(exit_buf_);
  }

  // This flow sample's spheres in the opening box, appended to the exit samples
  // sorted by (x, h), so that the record does not depend on memory order. Once
  // a sample would pass hopper.exit_samples, it and every later one are dropped
  // (counted), so the record is the first samples whole.
  void record_exit_samples(int begin, int end) {
    const auto& particles = engine_->device_particles();
    int n = kernels::collect_exit_samples<ExecSpace>(engine_->execution_space(), particles, begin, end,
                                                     probe_, exit_buf_);
    if (n > static_cast<int>(exit_buf_.extent(0))) {  // a denser box than allowed for: grow, collect again
      exit_buf_ = ExitBuf(Kokkos::view_alloc(Kokkos::WithoutInitializing, "kdem::exit_samples"),
                          static_cast<std::size_t>(n));
      exit_host_ = Kokkos::create_mirror_view(exit_buf_);
      n = kernels::collect_exit_samples<ExecSpace>(engine_->execution_space(), particles, begin, end, probe_,
                                                   exit_buf_);
    }
    if (n == 0) return;
    if (hp_.exit_samples_dropped > 0 || hp_.exit_sample_x.size() + static_cast<std::size_t>(n) >
                                            static_cast<std::size_t>(scene_.hopper->exit_samples)) {
      hp_.exit_samples_dropped += n;
      return;
    }
    const auto rows = std::make_pair(0, n);
    Kokkos::deep_copy(Kokkos::subview(exit_host_, rows, Kokkos::ALL),
                      Kokkos::subview(exit_buf_, rows, Kokkos::ALL));
    std::vector<std::pair<double, double>> sample(static_cast<std::size_t>(n));
    for (int k = 0; k < n; ++k) sample[static_cast<std::size_t>(k)] = {exit_host_(k, 0), exit_host_(k, 1)};
    std::sort(sample.begin(), sample.end());
    for (const auto& [ex, eh] : sample) {
      hp_.exit_sample_x.push_back(ex);
      hp_.exit_sample_h.push_back(eh);
    }
  }

  // The flow rate over the steady window so far has a batch-means relative error
  // below flow_rate_rel_err, and the window has lasted flow_rate_min_time.
  bool flow_rate_known() const {
    const HopperConfig& h = *scene_.hopper;
    const FlowFit fit = fit_flow_rate(hp_.t, hp_.n, static_cast<double>(hp_.n0), h.steady_from, h.steady_to,
                                      static_cast<int>(h.flow_rate_batches), h.steady_after);
    return fit.batches > 0 && fit.rate > 0 && fit.t_end - fit.t_begin >= h.flow_rate_min_time &&
           fit.rate_err < h.flow_rate_rel_err * fit.rate;
  }

  void drain_step(std::int64_t step) {
    const HopperConfig& h = *scene_.hopper;
    const std::int64_t mobile = particles() - hp_.base_count;
    const std::int64_t ds = step - hp_.drain_start;
    if (mobile < hp_.last_count) {
      hp_.last_count = mobile;
      hp_.last_removal = step;
    }
    if (ds % h.sample_every == 0) {
      hp_.t.push_back(ds * dt_);
      hp_.n.push_back(static_cast<double>(mobile));
    }
    const double frac = hp_.n0 > 0 ? static_cast<double>(mobile) / hp_.n0 : 0.0;
    if (in_steady_window(frac, ds * dt_, h.steady_from, h.steady_to, h.steady_after)) {
      const auto [begin, end] = engine_->replica_range(r_);
      if (h.field_every > 0 && ds % h.field_every == 0) {
        kernels::accumulate_flow<ExecSpace>(engine_->execution_space(), engine_->device_particles(), begin,
                                            end, probe_, acc_);
        hp_.flow_samples += 1;
        if (h.exit_samples > 0) record_exit_samples(begin, end);
      }
      if (h.track_every > 0 && ds % h.track_every == 0) track_sample(begin, end);
      if (h.packing_every > 0 && ds % h.packing_every == 0) {
        const auto& space = engine_->execution_space();
        const auto& particles = engine_->device_particles();
        const long long vol = kernels::opening_volume_fixed<ExecSpace>(space, particles, begin, end, probe_,
                                                                       probe_.box_lo_y, probe_.box_hi_y);
        const long long above = kernels::opening_volume_fixed<ExecSpace>(
            space, particles, begin, end, probe_, probe_.above_lo_y, probe_.above_hi_y);
        const double box = outlet_box_volume(h);
        hp_.pack_t.push_back(ds * dt_);
        hp_.pack_phi.push_back(static_cast<double>(vol) / kernels::kFixedScale / box);
        hp_.pack_phi_above.push_back(static_cast<double>(above) / kernels::kFixedScale / box);
      }
      if (h.stress_every > 0 && ds % h.stress_every == 0) {
        kernels::accumulate_stress<ExecSpace>(engine_->execution_space(), engine_->device_particles(), begin,
                                              end, engine_->device_pairs(), stress_probe_, stress_acc_);
        hp_.stress_surface.push_back(sample_surface(stress_probe_, stress_acc_));
        hp_.stress_samples += 1;
      }
    }
    std::string reason;
    if (mobile == 0)
      reason = "empty";
    else if (frac < h.drain_stop_fraction)
      reason = "stop_fraction";
    else if (step - hp_.last_removal >= clog_steps_)
      reason = spheres_over_opening(engine_->snapshot(r_), h, probe_, g_) > 0 ? "clogged" : "stalled";
    else if (ds >= drain_cap_)
      reason = "drain_max_time";
    else if (h.flow_rate_rel_err > 0 && ds % h.sample_every == 0 && flow_rate_known())
      reason = "flow_rate_known";
    if (!reason.empty()) {
      if (ds % h.sample_every != 0) {  // close the series at the end
        hp_.t.push_back(ds * dt_);
        hp_.n.push_back(static_cast<double>(mobile));
      }
      hp_.end_reason = reason;
      hp_.phase = Phase::Done;
    }
  }
};

}  // namespace

bool stop_requested() { return stop_signal() != 0; }

// Before any sphere is made: the fills' estimated memory against the host's.
static void check_fill_memory(const std::vector<Scene>& scenes) {
  double spheres = 0;
  for (const Scene& s : scenes) spheres += s.hopper->fill;
  const Scene& first = scenes.front();
  check_memory_for(spheres, host_available_bytes(),
                   scenes.size() == 1 ? first.source + ": hopper.fill = " + std::to_string(first.hopper->fill)
                                      : "a batch of " + std::to_string(scenes.size()) + " hoppers",
                   "this machine's free memory");
}

int run_hopper(const Scene& scene_in, bool resume) {
  check_fill_memory({scene_in});
  const RuntimeInfo info = runtime_info();
  HopperReplica rep(scene_in, info);
  const Scene& scene = rep.scene();
  const double dt = rep.dt();
  const fs::path out = scene.output.dir;
  std::unique_ptr<Engine> engine;
  if (resume) {
    const EngineState st = rep.read_resume();
    engine = std::make_unique<Engine>(rep.settle_options(), st.particles, std::vector<int>{kBaseType});
    engine->restore_state(st);
    std::fprintf(stderr, "kdem: resuming at step %lld (%s)\n", static_cast<long long>(st.step),
                 rep.progress().phase == Phase::Settle ? "settle" : "drain");
  } else if (!scene.hopper->pile.empty()) {
    const EngineState st = rep.pile_start();
    engine = std::make_unique<Engine>(rep.settle_options(), st.particles, std::vector<int>{kBaseType});
    engine->restore_state(st);
  } else {
    const ReplicaSpec spec = rep.fill();
    engine = std::make_unique<Engine>(spec.options, spec.particles, spec.frozen_types);
    engine->setup();
  }
  const HopperProgress& hp = rep.progress();
  Progress progress("settle", 0, scene.run.thermo_every);
  // A resumed run or a drain from a pile starts at its state's step: rates and
  // ETAs count the steps of this command only.
  const std::int64_t first_step = engine->current_step();
  progress.begin_at(first_step);
  if (hp.phase == Phase::Drain) progress.set_phase("drain");
  rep.attach(*engine, 0, &progress);
  if (!resume && !scene.hopper->pile.empty()) rep.start_pile_drain();
  install_stop_signals();
  const std::int64_t checkpoint_every = scene.output.checkpoint_every;
  const auto start = std::chrono::steady_clock::now();
  while (!rep.done()) {
    rep.before_step();
    engine->step();
    rep.after_step();
    if (rep.pile_ready()) {  // settled without the base: write the pile, put the base in
      const EngineState st = rep.settled(engine->save_state());
      if (!rep.done()) {
        engine = std::make_unique<Engine>(rep.settle_options(), st.particles, std::vector<int>{kBaseType});
        engine->restore_state(st);
        rep.attach(*engine, 0, &progress);
        rep.start_pile_drain();
      }
    }
    const std::int64_t step = engine->current_step();
    if (progress.wants_update(step)) {
      double eta = -1;
      if (hp.phase == Phase::Settle) {  // an upper bound: the time to the settling cap
        const double elapsed =
            std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
        eta = elapsed / static_cast<double>(std::max<std::int64_t>(1, step - first_step)) *
              static_cast<double>(rep.settle_cap() - step);
      }
      if (hp.phase == Phase::Drain && hp.t.size() > 2) {
        const double rate = (hp.n.front() - hp.n.back()) / std::max(hp.t.back(), dt);
        const double elapsed =
            std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
        const double sim_left = rate > 0 ? hp.n.back() / rate : -1;
        if (sim_left >= 0)
          eta = elapsed / static_cast<double>(std::max<std::int64_t>(1, step - first_step)) * (sim_left / dt);
      }
      progress.update(step, step * dt, engine->total_particles() - static_cast<int>(hp.base_count),
                      step % scene.run.thermo_every == 0 ? engine->kinetic_energy(0) : 0.0, eta);
    }
    if (stop_signal() != 0) {
      progress.finish();
      rep.checkpoint();
      std::fprintf(stderr,
                   "kdem: stopped by signal %d at step %lld; checkpoint written. Continue with: kdem run "
                   "--resume %s\n",
                   stop_signal(), static_cast<long long>(step), out.c_str());
      return 130;
    }
    if (checkpoint_every > 0 && step % checkpoint_every == 0 && !rep.done()) rep.checkpoint();
  }
  progress.finish();
  engine->check();
  rep.finish(std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
  return 0;
}

HopperCalibration calibrate_hopper(const Scene& scene_in, int mobile, int steps, int repeats,
                                   double min_seconds) {
  Scene scene = scene_in;
  double g = 0;
  apply_timestep_policy(scene, HopperReplica::hopper_timestep_estimate(scene, g));
  const HopperConfig& h = *scene.hopper;
  HostParticles p;
  set_hopper_box(p, h);
  const int base = add_base(p, h, 1);
  const double d = h.diameter, s = 0.9995 * d;
  const int per_row = std::max(1, static_cast<int>((h.width - d) / s));
  for (int k = 0; k < mobile; ++k) {
    const int row = k / per_row, col = k % per_row;
    const double x = 0.5 * d + col * s + (row % 2 ? 0.5 * s : 0.0);
    const double y = d + row * s * std::sqrt(0.75);
    p.push(base + 1 + k, kMobileType, d, h.density, {std::min(x, h.width - 0.5 * d), y, 0.5 * h.depth});
  }
  EngineOptions opt = engine_options(scene);
  opt.walls = hopper_walls(h, scene.contact, /*with_floor=*/true);
  Engine engine(opt, p, std::vector<int>{kBaseType});
  engine.setup();
  for (int k = 0; k < 20; ++k) engine.step();
  HopperCalibration c;
  c.particles = engine.total_particles();
  // Only repeats of at least min_seconds count, so that a timer tick, a page
  // fault or a moment when another job yields cannot set the rate: a shorter one
  // sizes the next and is dropped. The fastest counted repeat is kept (another
  // job on the cores only ever slows a repeat). repeats 0: `steps` once.
  std::int64_t chunk = steps;
  double last_rate = 0, last_sec = 0;
  for (int attempt = 0; attempt < repeats + 6; ++attempt) {
    const auto start = std::chrono::steady_clock::now();
    for (std::int64_t k = 0; k < chunk; ++k) engine.step();
    engine.check();
    const double sec = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    last_rate = sec > 0 ? static_cast<double>(c.particles) * static_cast<double>(chunk) / sec : 0.0;
    last_sec = sec;
    if (repeats == 0 || sec >= min_seconds) {
      c.repeat_rates.push_back(last_rate);
      if (last_rate > c.particle_steps_per_second) {
        c.particle_steps_per_second = last_rate;
        c.steps = chunk;
        c.seconds = sec;
      }
      if (static_cast<int>(c.repeat_rates.size()) >= std::max(1, repeats)) break;
    } else if (sec > 0) {
      chunk = std::min<std::int64_t>(200000,
                                     static_cast<std::int64_t>(std::ceil(1.2 * chunk * min_seconds / sec)));
    }
  }
  if (c.repeat_rates.empty()) {  // every try too short (a cap of 200000 steps): the last one
    c.repeat_rates.push_back(last_rate);
    c.particle_steps_per_second = last_rate;
    c.steps = chunk;
    c.seconds = last_sec;
  }
  return c;
}

double hopper_timestep(const Scene& scene_in) {
  Scene scene = scene_in;
  double g = 0;
  apply_timestep_policy(scene, HopperReplica::hopper_timestep_estimate(scene, g));
  return scene.run.dt;
}

namespace {
// The batch's replicas and their engine: filled hoppers set up, or drains from
// piles (hopper.pile) restored, each replica at its pile's step; not a mix.
std::unique_ptr<Engine> start_batch(const std::vector<Scene>& scenes, const RuntimeInfo& info,
                                    std::vector<std::unique_ptr<HopperReplica>>& reps) {
  const bool from_piles = !scenes.front().hopper->pile.empty();
  std::vector<ReplicaSpec> specs;
  std::vector<EngineState> piles;
  for (const Scene& s : scenes) {
    reps.push_back(std::make_unique<HopperReplica>(s, info));
    const HopperReplica& first = *reps.front();
    // One timestep and one neighbour list for the batch (docs/ensembles.md).
    if (reps.back()->dt() != first.dt() || s.neighbor.skin != first.scene().neighbor.skin)
      throw InputError("run_hopper_batch: " + s.output.dir + " has dt " + std::to_string(reps.back()->dt()) +
                       " and skin " + std::to_string(s.neighbor.skin) + ", the batch's first replica dt " +
                       std::to_string(first.dt()) + " and skin " +
                       std::to_string(first.scene().neighbor.skin) +
                       ": a batch shares both (group the scenes by them)");
    if (!s.hopper->settle_base)
      throw InputError("run_hopper_batch: " + s.output.dir +
                       " settles without its base: such runs change engines between phases and "
                       "run alone (run_hopper)");
    if (s.hopper->pile.empty() == from_piles)
      throw InputError("run_hopper_batch: " + s.output.dir +
                       (from_piles ? " fills its hopper" : " drains a pile") +
                       " and the batch's first replica does not: a batch either fills or drains piles");
    if (from_piles) {
      piles.push_back(reps.back()->pile_start());
      specs.push_back({reps.back()->settle_options(), piles.back().particles, std::vector<int>{kBaseType}});
    } else {
      specs.push_back(reps.back()->fill());
    }
  }
  auto engine = std::make_unique<Engine>(specs);
  specs.clear();  // the engine holds its own copy
  if (from_piles)
    engine->restore_replicas(piles);
  else
    engine->setup();
  for (std::size_t r = 0; r < reps.size(); ++r) {
    reps[r]->attach(*engine, static_cast<int>(r), nullptr, from_piles ? piles[r].step : 0);
    if (from_piles) reps[r]->start_pile_drain();
  }
  return engine;
}
}  // namespace

int run_hopper_batch(const std::vector<Scene>& scenes, BatchStats* stats,
                     const std::function<void(std::size_t)>& finished) {
  if (scenes.empty()) return 0;
  check_fill_memory(scenes);
  const RuntimeInfo info = runtime_info();
  std::vector<std::unique_ptr<HopperReplica>> reps;
  const std::unique_ptr<Engine> batch_engine = start_batch(scenes, info, reps);
  Engine& engine = *batch_engine;
  install_stop_signals();
  const auto start = std::chrono::steady_clock::now();
  double particle_steps = 0;
  std::size_t left = reps.size();
  std::vector<char> running(reps.size(), 1);
  std::fprintf(stderr, "[batch] %zu replicas, %d particles in one engine\n", reps.size(),
               engine.total_particles());
  while (left > 0) {
    particle_steps += engine.total_particles();
    for (std::size_t r = 0; r < reps.size(); ++r)
      if (running[r]) reps[r]->before_step();
    engine.step();
    // Every replica measures this step before any leaves: retiring rebuilds the
    // list, whose force terms are then stale until the next step.
    bool any_done = false;
    for (std::size_t r = 0; r < reps.size(); ++r)
      if (running[r]) {
        reps[r]->after_step();
        any_done = any_done || reps[r]->done();
      }
    if (any_done) {
      engine.check();
      const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
      for (std::size_t r = 0; r < reps.size(); ++r)
        if (running[r] && reps[r]->done()) reps[r]->finish(wall);
      for (std::size_t r = 0; r < reps.size(); ++r) {
        if (!running[r] || !reps[r]->done()) continue;
        // Its particles leave the engine at once (a list build between steps
        // that no other replica's trajectory notices).
        engine.retire(static_cast<int>(r));
        running[r] = 0;
        --left;
        if (finished) finished(r);
      }
    }
    if (stop_signal() != 0 && left > 0) {
      // No per-replica checkpoints in a batch: the unfinished replicas have
      // written nothing but initial.data and start again from scratch.
      std::fprintf(stderr, "kdem: batch stopped by signal %d at step %lld; %zu of %zu replicas finished\n",
                   stop_signal(), static_cast<long long>(engine.current_step()), reps.size() - left,
                   reps.size());
      return 130;
    }
  }
  if (stats) {
    stats->replicas = static_cast<int>(reps.size());
    stats->steps = engine.current_step();
    stats->list_builds = engine.stats().list_builds;
    stats->particle_steps = particle_steps;
    stats->wall_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  }
  return 0;
}

}  // namespace kdem
