// The kdem executable.
//   kdem run [SCENE.toml] [--set section.key=value ...]   (no scene: the default hopper)
//   kdem run --resume OUT                                  (continue from OUT/checkpoint.h5)
//   kdem plot OUT                                          (PNG figures of a hopper run)
//   kdem version
#include "kdem/engine.hpp"
#include "kdem/hopper.hpp"
#include "kdem/run.hpp"
#include "kdem/scene.hpp"

#include <CLI/CLI.hpp>
#include <Kokkos_Core.hpp>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#ifndef KDEM_PLOT_SCRIPT
#define KDEM_PLOT_SCRIPT ""
#endif
#ifndef KDEM_PYTHON
#define KDEM_PYTHON "python3"
#endif

namespace {

std::string shell_quote(const std::string& s) {
  std::string out = "'";
  for (char c : s) out += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return out + "'";
}

int run_plot(const std::string& out_dir) {
  namespace fs = std::filesystem;
  if (!fs::exists(fs::path(out_dir) / "run.h5"))
    throw kdem::InputError("kdem plot " + out_dir + ": no run.h5 there (run a hopper scene first)");
  // The plotting script lives beside the binary when installed, else in the source tree.
  fs::path script = fs::path(KDEM_PLOT_SCRIPT);
  if (!fs::exists(script)) throw kdem::InputError("plot script not found at " + script.string());
  const char* python = std::getenv("KDEM_PYTHON");  // override the interpreter found at build time
  const std::string cmd = shell_quote(python && *python ? python : KDEM_PYTHON) + " " +
                          shell_quote(script.string()) + " " + shell_quote(out_dir);
  const int status = std::system(cmd.c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : 1;
}

}  // namespace

int main(int argc, char** argv) {
  // Without a binding policy Kokkos warns at start; leave threads unbound unless
  // the user chose otherwise (several kdem processes may share the cores).
  setenv("OMP_PROC_BIND", "false", 0);
  Kokkos::ScopeGuard kokkos(argc, argv);
  CLI::App app{"kdem: discrete-element simulation of granular flow (Kokkos)"};
  app.require_subcommand(1);
  std::string scene_path, resume_dir, plot_dir;
  std::vector<std::string> overrides;
  auto* run = app.add_subcommand("run", "run a scene file (no file: the default reduced hopper)");
  run->add_option("scene", scene_path, "scene file (TOML)");
  run->add_option("--set", overrides, "override a scene key: section.key=value (repeatable)");
  run->add_option("--resume", resume_dir, "continue the run whose checkpoint is in this output folder");
  auto* plot = app.add_subcommand("plot", "write PNG figures of a hopper run's run.h5");
  plot->add_option("out", plot_dir, "the run's output folder")->required();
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
    if (*plot) return run_plot(plot_dir);
    if (*run) {
      if (!resume_dir.empty()) {
        if (!scene_path.empty() || !overrides.empty())
          throw kdem::InputError("--resume takes no scene or --set: the checkpoint holds the scene");
        return kdem::run_hopper(kdem::scene_from_checkpoint(resume_dir), true);
      }
      const kdem::Scene scene = scene_path.empty()
                                    ? kdem::load_scene_text(kdem::kDefaultSceneToml, "<default hopper scene>", overrides)
                                    : kdem::load_scene(scene_path, overrides);
      if (scene.hopper) return kdem::run_hopper(scene, false);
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
