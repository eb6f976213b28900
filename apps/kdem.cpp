// The kdem executable.
//   kdem run [SCENE.toml] [--set section.key=value ...]   (no scene: the default hopper)
//   kdem run --resume OUT                                  (continue from OUT/checkpoint.h5)
//   kdem plot OUT                                          (PNG figures of a hopper run)
//   kdem accuracy [FILE.toml] [--set section.key=value ...] (work-precision report)
//   kdem version
#include <CLI/CLI.hpp>
#include <Kokkos_Core.hpp>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include "kdem/accuracy.hpp"
#include "kdem/engine.hpp"
#include "kdem/hopper.hpp"
#include "kdem/run.hpp"
#include "kdem/scene.hpp"
#include "kdem/study.hpp"

#ifndef KDEM_PLOT_SCRIPT
#define KDEM_PLOT_SCRIPT ""
#endif
#ifndef KDEM_ACCURACY_PLOT_SCRIPT
#define KDEM_ACCURACY_PLOT_SCRIPT ""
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

// Runs one of the plotting scripts on an output folder with the Python found at
// build time (or $KDEM_PYTHON); returns the script's exit status.
int run_python_script(const char* script_path, const std::string& out_dir) {
  namespace fs = std::filesystem;
  // The plotting script lives beside the binary when installed, else in the source tree.
  fs::path script = fs::path(script_path);
  if (!fs::exists(script)) throw kdem::InputError("plot script not found at " + script.string());
  const char* python = std::getenv("KDEM_PYTHON");  // override the interpreter found at build time
  const std::string cmd = shell_quote(python && *python ? python : KDEM_PYTHON) + " " +
                          shell_quote(script.string()) + " " + shell_quote(out_dir);
  const int status = std::system(cmd.c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : 1;
}

int run_plot(const std::string& out_dir) {
  namespace fs = std::filesystem;
  if (!fs::exists(fs::path(out_dir) / "run.h5"))
    throw kdem::InputError("kdem plot " + out_dir + ": no run.h5 there (run a hopper scene first)");
  return run_python_script(KDEM_PLOT_SCRIPT, out_dir);
}

// The report's tables first, then the figure: without Python or matplotlib the
// CSV, markdown and JSON are kept and the exit status says the PNG is missing.
int run_accuracy(const std::string& file, const std::vector<std::string>& overrides) {
  const kdem::AccuracyConfig config = kdem::load_accuracy(file, overrides);
  const kdem::AccuracyReport report = kdem::compute_accuracy(config);
  kdem::write_accuracy_report(config, report);
  const std::string& out = config.scene.output.dir;
  std::fprintf(stderr, "kdem accuracy: %zu rows -> %s/accuracy.csv, %s/accuracy.md, %s/summary.json\n",
               report.rows.size(), out.c_str(), out.c_str(), out.c_str());
  if (run_python_script(KDEM_ACCURACY_PLOT_SCRIPT, out) != 0) {
    std::fprintf(stderr,
                 "kdem accuracy: %s/accuracy.png NOT written: the plot needs Python 3 with matplotlib "
                 "(interpreter %s; set KDEM_PYTHON to another); the CSV, markdown and JSON are complete\n",
                 out.c_str(), std::getenv("KDEM_PYTHON") ? std::getenv("KDEM_PYTHON") : KDEM_PYTHON);
    return 1;
  }
  std::fprintf(stderr, "kdem accuracy: %s/accuracy.png\n", out.c_str());
  return 0;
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
  std::string accuracy_path;
  std::vector<std::string> accuracy_overrides;
  auto* accuracy = app.add_subcommand(
      "accuracy", "work-precision report: error and run time against dt (no file: the default study)");
  accuracy->add_option("file", accuracy_path, "accuracy file (TOML with an [accuracy] section)");
  accuracy->add_option("--set", accuracy_overrides, "override a key: section.key=value (repeatable)");
  std::string study_path;
  std::vector<std::string> study_overrides;
  auto* study = app.add_subcommand("study", "run a sweep of hoppers (resumable) and fit the study's laws");
  study->add_option("file", study_path, "study file (TOML: [study], [scene], [sweep], [output])")->required();
  study->add_option(
      "--set", study_overrides,
      "override a key: study.*, sweep.section.key=[...], output.dir, or a base-scene section.key");
  bool study_plan = false;
  study->add_flag("--plan", study_plan,
                  "print the cost plan (replicas, piles, particle-steps, wall time on this build) and exit");
  auto* version = app.add_subcommand("version", "print version, backend and threads");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  try {
    if (*version) {
      const auto info = kdem::runtime_info();
      std::printf("kdem %s\nbackend %s\nkokkos %s\nthreads %d\n", info.kdem_version.c_str(),
                  info.backend.c_str(), info.kokkos_version.c_str(), info.threads);
      return 0;
    }
    if (*plot) return run_plot(plot_dir);
    if (*study && study_plan) return kdem::plan_study(kdem::load_study(study_path, study_overrides));
    if (*study) return kdem::run_study(kdem::load_study(study_path, study_overrides));
    if (*accuracy) return run_accuracy(accuracy_path, accuracy_overrides);
    if (*run) {
      if (!resume_dir.empty()) {
        if (!scene_path.empty() || !overrides.empty())
          throw kdem::InputError("--resume takes no scene or --set: the checkpoint holds the scene");
        return kdem::run_hopper(kdem::scene_from_checkpoint(resume_dir), true);
      }
      const kdem::Scene scene =
          scene_path.empty()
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
