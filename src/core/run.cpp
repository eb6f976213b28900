#include "kdem/run.hpp"

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <type_traits>

#include "build_config.hpp"  // KDEM_VERSION, KDEM_HOST_ARCH
#include "core/run_summary.hpp"
#include "kdem/compat.hpp"
#include "kdem/engine.hpp"
#include "kdem/io.hpp"
#include "kdem/progress.hpp"
#include "kdem/stability.hpp"

namespace fs = std::filesystem;

namespace kdem {

namespace {

// The first "model name" of /proc/cpuinfo (empty where there is none).
std::string cpu_model_name() {
  std::ifstream in("/proc/cpuinfo");
  for (std::string line; std::getline(in, line);)
    if (line.rfind("model name", 0) == 0) {
      const std::size_t colon = line.find(':');
      if (colon != std::string::npos && colon + 2 <= line.size()) return line.substr(colon + 2);
    }
  return "";
}

// The device the execution space runs on: the GPU's name (compat.hpp), else the
// CPU's model name.
std::string device_name() {
  if (!std::is_same<ExecSpace::memory_space, Kokkos::HostSpace>::value) {  // a GPU backend
    const std::string gpu = compat::gpu_name();
    if (!gpu.empty()) return gpu;
  }
  const std::string cpu = cpu_model_name();
  return cpu.empty() ? "host CPU" : cpu;
}

// The GPU architecture Kokkos compiled device code for (Kokkos 3.4 and 4.x names).
const char* kokkos_gpu_arch() {
#if defined(KOKKOS_ARCH_HOPPER90)
  return "HOPPER90 (sm_90)";
#elif defined(KOKKOS_ARCH_ADA89)
  return "ADA89 (sm_89)";
#elif defined(KOKKOS_ARCH_AMPERE86)
  return "AMPERE86 (sm_86)";
#elif defined(KOKKOS_ARCH_AMPERE80)
  return "AMPERE80 (sm_80)";
#elif defined(KOKKOS_ARCH_TURING75)
  return "TURING75 (sm_75)";
#elif defined(KOKKOS_ARCH_VOLTA70)
  return "VOLTA70 (sm_70)";
#elif defined(KOKKOS_ENABLE_HIP)
  return "AMD " KDEM_DEVICE_ARCHS;
#elif defined(KOKKOS_ENABLE_CUDA)
  return "the Kokkos default GPU architecture";
#else
  return nullptr;
#endif
}

}  // namespace

RuntimeInfo build_info() {
  RuntimeInfo info;
  info.kdem_version = KDEM_VERSION;
  info.backend = ExecSpace::name();
  info.kokkos_version = compat::kokkos_version_string();
  info.threads = 0;
  info.host_backend = Kokkos::SpaceAccessibility<Kokkos::HostSpace, MemSpace>::accessible;
  info.architecture = std::string("host ") + KDEM_HOST_ARCH;
  if (const char* gpu = kokkos_gpu_arch()) info.architecture += std::string(", device ") + gpu;
  return info;
}

RuntimeInfo runtime_info() {
  RuntimeInfo info = build_info();
  info.threads = compat::concurrency<ExecSpace>();
  info.device = device_name();
  return info;
}

nlohmann::json features_json(const Engine& engine, const std::vector<std::string>& diagnostics, int replica) {
  const EngineFeatures f = engine.features(replica);
  const char* variant = f.pair_friction ? "pair+wall friction, rotation"
                        : f.rotation    ? "frictionless pairs, frictional walls, rotation"
                                        : "frictionless, no rotation";
  return nlohmann::json{{"specialized_kernels", f.specialized},
                        {"precision", precision_name(f.precision)},
                        {"kernel_variant", variant},
                        {"pair_friction", f.pair_friction},
                        {"pair_history", f.pair_friction},
                        {"rotation", f.rotation},
                        {"wall_friction", f.wall_friction},
                        {"wall_history_walls", f.frictional_walls},
                        {"frozen_particles", f.frozen},
                        {"outlet", f.outlet},
                        {"diagnostics", diagnostics}};
}

void add_memory_report(nlohmann::json& summary, const Engine& engine, int particles_at_setup) {
  const std::size_t bytes = engine.memory_bytes();
  summary["memory_bytes"] = bytes;
  summary["memory_bytes_per_particle"] =
      particles_at_setup > 0 ? static_cast<double>(bytes) / particles_at_setup : 0.0;
}

nlohmann::json summary_header(const RuntimeInfo& info, const Scene& scene, const char* kind) {
  nlohmann::json j;
  j["kdem_version"] = info.kdem_version;
  j["backend"] = info.backend;
  j["kokkos_version"] = info.kokkos_version;
  j["threads"] = info.threads;
  j["device"] = info.device;
  j["architecture"] = info.architecture;
  j["scene"] = scene.source;
  j["kind"] = kind;
  j["seed"] = scene.run.seed;
  j["dt"] = scene.run.dt;
  return j;
}

void run_scene(const Scene& scene_in) {
  Scene scene = scene_in;
  const RuntimeInfo info = runtime_info();
  std::fprintf(stderr, "kdem %s | backend %s | Kokkos %s | %d thread(s)\n", info.kdem_version.c_str(),
               info.backend.c_str(), info.kokkos_version.c_str(), info.threads);

  const HostParticles particles = read_lammps_data(scene.particles.data);
  const TimestepEstimate est = scene_timestep(scene, particles);
  apply_timestep_policy(scene, est);
  std::fprintf(stderr, "[dt] %.4g (%s contact time %.4g at impact speed %.3g: t_c/%.0f; stable limit %.3g)\n",
               scene.run.dt, normal_law_name(est.law), est.contact_time, est.impact_speed,
               est.contact_time / scene.run.dt, est.stable_dt);
  // Set up (the first force pass and its checks) before anything is written: an
  // initial state beyond the overlap limit is bad input, and leaves no outputs.
  Engine engine(engine_options(scene), particles, scene.particles.frozen_types);
  try {
    engine.setup();
  } catch (const InputError& e) {
    throw InputError(scene.particles.data + ": " + e.what());
  }
  std::error_code ec;
  fs::create_directories(scene.output.dir, ec);
  if (ec) throw InputError("output.dir '" + scene.output.dir + "' cannot be created: " + ec.message());

  DumpWriter dump;
  const std::string dump_path =
      scene.output.dump.empty() ? "" : (fs::path(scene.output.dir) / scene.output.dump).string();
  if (!dump_path.empty()) dump.open(dump_path);

  nlohmann::json summary = summary_header(info, scene, "particles");
  summary["particles_initial"] = particles.size();
  summary["contact_law"] = contact_law_name(scene.contact.law);
  summary["contact_time"] = est.contact_time;
  summary["stable_dt"] = est.stable_dt;
  summary["impact_speed"] = est.impact_speed;
  const auto start = std::chrono::steady_clock::now();
  double particle_steps = 0.0;
  std::string failure;
  try {
    if (dump.is_open()) dump.write_frame(0, engine.snapshot(0));
    Progress progress("run", scene.run.steps, scene.run.thermo_every);
    for (std::int64_t s = 1; s <= scene.run.steps; ++s) {
      particle_steps += engine.total_particles();
      engine.step();
      if (dump.is_open() && s % scene.output.dump_every == 0) {
        engine.check();  // no frame from a state that the next step would reject
        dump.write_frame(s, engine.snapshot(0));
      }
      // The kinetic energy on thermo steps and on the last one (which always
      // reports): a short run's only line shows it too.
      if (progress.wants_update(s))
        progress.update(
            s, s * scene.run.dt, engine.total_particles(),
            s % scene.run.thermo_every == 0 || s == scene.run.steps ? engine.kinetic_energy(0) : 0.0);
    }
    progress.finish();
    engine.check();
  } catch (const SimulationError& e) {
    failure = e.what();
  }
  dump.close();
  if (!scene.output.final_data.empty() && failure.empty())
    write_lammps_data((fs::path(scene.output.dir) / scene.output.final_data).string(), engine.snapshot(0));
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();

  summary["steps"] = engine.current_step();
  summary["steps_requested"] = scene.run.steps;
  summary["particles"] = engine.total_particles();
  summary["particles_removed"] = engine.stats().particles_removed;
  summary["particles_lost"] = engine.particles_lost(0);
  summary["list_builds"] = engine.stats().list_builds;
  summary["wall_seconds"] = wall;
  summary["particle_steps_per_second"] = wall > 0 ? particle_steps / wall : 0.0;
  std::vector<std::string> diagnostics = {"kinetic_energy"};  // thermo_every > 0 (the parser)
  if (!dump_path.empty()) diagnostics.push_back("dump");
  summary["features"] = features_json(engine, diagnostics);
  add_memory_report(summary, engine, static_cast<int>(particles.size()));
  summary["status"] = failure.empty() ? "ok" : "failed";
  if (!failure.empty()) summary["error"] = failure;
  write_file_atomic((fs::path(scene.output.dir) / "summary.json").string(), summary.dump(2) + "\n");
  std::fprintf(stderr, "kdem: %lld steps, %d particles, %.3f s, %.4g particle-steps/s -> %s\n",
               static_cast<long long>(engine.current_step()), engine.total_particles(), wall,
               wall > 0 ? particle_steps / wall : 0.0, scene.output.dir.c_str());
  if (!failure.empty()) throw SimulationError(failure);
}

}  // namespace kdem
