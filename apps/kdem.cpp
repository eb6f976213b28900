// The kdem executable: `kdem run SCENE.toml [--set section.key=value ...]`.
#include "kdem/engine.hpp"
#include "kdem/run.hpp"
#include "kdem/scene.hpp"

#include <CLI/CLI.hpp>
#include <Kokkos_Core.hpp>

#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

int main(int argc, char** argv) {
  // Without a binding policy Kokkos warns at start; leave threads unbound unless
  // the user chose otherwise (several kdem processes may share the cores).
  setenv("OMP_PROC_BIND", "false", 0);
  Kokkos::ScopeGuard kokkos(argc, argv);
  CLI::App app{"kdem: discrete-element simulation of granular flow (Kokkos)"};
  app.require_subcommand(1);
  std::string scene_path;
  std::vector<std::string> overrides;
  auto* run = app.add_subcommand("run", "run a scene file");
  run->add_option("scene", scene_path, "scene file (TOML)")->required();
  run->add_option("--set", overrides, "override a scene key: section.key=value (repeatable)");
  auto* version = app.add_subcommand("version", "print version, backend and threads");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  try {
    if (*version) {
      const auto info = kdem::runtime_info();
      std::printf("kdem %s\nbackend %s\nkokkos %s\nthreads %d\n", info.kdem_version.c_str(), info.backend.c_str(),
                  info.kokkos_version.c_str(), info.threads);
      return 0;
    }
    if (*run) {
      const kdem::Scene scene = kdem::load_scene(scene_path, overrides);
      kdem::run_scene(scene);
    }
  } catch (const kdem::InputError& e) {
    std::fprintf(stderr, "kdem: input error: %s\n", e.what());
    return 2;
  } catch (const kdem::SimulationError& e) {
    std::fprintf(stderr, "kdem: simulation stopped: %s\n", e.what());
    return 3;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "kdem: error: %s\n", e.what());
    return 1;
  }
  return 0;
}
