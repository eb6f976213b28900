// The kdem executable.
//   kdem run [SCENE.toml] [--set section.key=value ...]   (no scene: the default hopper)
//   kdem run --resume OUT                                  (continue from OUT/checkpoint.h5)
//   kdem plot OUT                                          (PNG figures of a hopper run)
//   kdem accuracy [FILE.toml] [--set section.key=value ...] (work-precision report)
//   kdem study STUDY.toml [--plan] [--set key=value ...]   (a sweep of hoppers and its fits)
//        [--shard K/N | --analyse]                         (a job array's shard; its analysis)
//   mpirun -np R kdem study STUDY.toml                     (the study over R ranks: docs/cluster.md)
//   kdem version
// Arguments that start with --kokkos- go to Kokkos; every other one to kdem.
#include <CLI/CLI.hpp>
#include <Kokkos_Core.hpp>
#include <algorithm>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <deque>
#include <filesystem>
#include <iostream>
#include <memory>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "kdem/accuracy.hpp"
#include "kdem/cluster.hpp"
#include "kdem/compat.hpp"
#include "kdem/engine.hpp"
#include "kdem/hopper.hpp"
#include "kdem/lammps_run.hpp"
#include "kdem/lammps_scene.hpp"
#include "kdem/run.hpp"
#include "kdem/scene.hpp"
#include "kdem/scripts.hpp"
#include "kdem/study.hpp"

namespace {

int run_plot(const std::string& out_dir) {
  namespace fs = std::filesystem;
  if (!fs::exists(fs::path(out_dir) / "run.h5"))
    throw kdem::InputError("kdem plot " + out_dir + ": no run.h5 there (run a hopper scene first)");
  if (kdem::plot_script("kdem_plot.py").empty())
    throw kdem::InputError(
        "kdem plot: tools/kdem_plot.py is neither installed beside the binary "
        "(share/kdem/tools) nor in the source tree it was built from");
  return kdem::run_plot_script("kdem_plot.py", out_dir);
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
  if (kdem::run_plot_script("kdem_accuracy_plot.py", out) != 0) {
    std::fprintf(stderr,
                 "kdem accuracy: %s/accuracy.png NOT written: the plot needs Python 3 with matplotlib "
                 "(interpreter %s; set KDEM_PYTHON to another); the CSV, markdown and JSON are complete\n",
                 out.c_str(), kdem::python_interpreter().c_str());
    return 1;
  }
  std::fprintf(stderr, "kdem accuracy: %s/accuracy.png\n", out.c_str());
  return 0;
}

// The command line split in two: Kokkos' own --kokkos-* arguments (with argv[0]),
// each in the spelling this Kokkos knows (compat.hpp), and kdem's.
// Kokkos::initialize reads --help too and prints its own help block, so it must
// never see kdem's arguments.
struct SplitArgs {
  std::deque<std::string> kokkos_storage;  // a deque: the pointers stay valid as it grows
  std::vector<char*> kokkos, kdem;
};
SplitArgs split_args(int argc, char** argv) {
  SplitArgs out;
  out.kokkos.push_back(argv[0]);
  out.kdem.push_back(argv[0]);
  for (int i = 1; i < argc; ++i) {
    if (std::string(argv[i]).rfind("--kokkos-", 0) != 0) {
      out.kdem.push_back(argv[i]);
      continue;
    }
    out.kokkos_storage.push_back(kdem::compat::kokkos_argument_spelling(argv[i]));
    out.kokkos.push_back(out.kokkos_storage.back().data());
  }
  return out;
}

// A first argument that is neither an option nor one of app's subcommands: say
// which one was meant to be a subcommand (CLI11 would only say that one is
// required).
bool unknown_subcommand(CLI::App& app, const std::vector<char*>& args) {
  if (args.size() < 2 || args[1][0] == '-') return false;
  std::string names;
  for (const CLI::App* sub : app.get_subcommands([](CLI::App*) { return true; })) {
    if (sub->get_name() == args[1]) return false;
    names += (names.empty() ? "" : ", ") + sub->get_name();
  }
  std::fprintf(stderr, "kdem: unknown subcommand '%s' (one of: %s; kdem --help lists them)\n", args[1],
               names.c_str());
  return true;
}

// What the command line asked for; the subcommand pointers say which one.
struct CommandLine {
  CLI::App* run = nullptr;
  CLI::App* plot = nullptr;
  CLI::App* accuracy = nullptr;
  CLI::App* study = nullptr;
  CLI::App* version = nullptr;
  CLI::App* lammps = nullptr;
  std::string scene_path, resume_dir, plot_dir, accuracy_path, study_path, study_shard;
  std::string lammps_script, lammps_out = "lammps-out", lammps_log, lammps_echo = "log";
  std::vector<std::vector<std::string>> lammps_vars;
  std::vector<std::string> lammps_partition;
  bool lammps_to_scene = false;
  std::string lammps_resume;
  std::int64_t lammps_checkpoint_every = 0, lammps_progress_every = 10000;
  std::vector<std::string> overrides, accuracy_overrides, study_overrides;
  bool study_plan = false, study_analyse = false;
};

void add_subcommands(CLI::App& app, CommandLine& cl) {
  app.require_subcommand(1);
  cl.run = app.add_subcommand("run", "run a scene file (no file: the default reduced hopper)");
  cl.run->add_option("scene", cl.scene_path, "scene file (TOML)");
  cl.run->add_option("--set", cl.overrides, "override a scene key: section.key=value (repeatable)");
  cl.run->add_option("--resume", cl.resume_dir, "continue the run whose checkpoint is in this output folder");
  cl.lammps =
      app.add_subcommand("lammps", "run a LAMMPS granular input script on kdem's engine (docs/lammps.md)");
  cl.lammps->add_option("script", cl.lammps_script, "the input script (none with --resume)");
  cl.lammps->add_option(
      "--checkpoint-every", cl.lammps_checkpoint_every,
      "steps between checkpoints (OUT/checkpoint.h5; default 0: only when SIGINT or SIGTERM "
      "stops the run)");
  cl.lammps->add_option(
      "--progress-every", cl.lammps_progress_every,
      "steps between progress lines on stderr when it is no terminal (default 10000; 0: none)");
  cl.lammps->add_option(
      "--resume", cl.lammps_resume,
      "continue the script whose checkpoint is in this output folder, with its command line");
  cl.lammps
      ->add_option("--var", cl.lammps_vars, "NAME VALUE ...: an index variable, as lmp's -var (also -var)")
      ->expected(2, 1000);
  cl.lammps->add_option(
      "--log", cl.lammps_log,
      "as lmp's -log: the log file, or none (default: log.lammps in the output folder; also -log)");
  cl.lammps
      ->add_option("--partition", cl.lammps_partition,
                   "as lmp's -partition: M partitions (MxP), run one after another, partition K in "
                   "OUT/partition-K with its world variables (also -partition, -p)")
      ->expected(1, 1000);
  cl.lammps->add_option("--echo", cl.lammps_echo,
                        "as lmp's -echo: none, screen, log (default) or both (also -echo)");
  cl.lammps->add_option("--out", cl.lammps_out, "the folder of the run's outputs (default lammps-out)");
  cl.lammps->add_flag("--to-scene", cl.lammps_to_scene,
                      "print the kdem scene the script's run maps to, run nothing");
  cl.plot = app.add_subcommand("plot", "write PNG figures of a hopper run's run.h5");
  cl.plot->add_option("out", cl.plot_dir, "the run's output folder")->required();
  cl.accuracy = app.add_subcommand(
      "accuracy", "work-precision report: error and run time against dt (no file: the default study)");
  cl.accuracy->add_option("file", cl.accuracy_path, "accuracy file (TOML with an [accuracy] section)");
  cl.accuracy->add_option("--set", cl.accuracy_overrides, "override a key: section.key=value (repeatable)");
  cl.study = app.add_subcommand("study", "run a sweep of hoppers (resumable) and fit the study's laws");
  cl.study->add_option("file", cl.study_path, "study file (TOML: [study], [scene], [sweep], [output])")
      ->required();
  cl.study->add_option(
      "--set", cl.study_overrides,
      "override a key: study.*, sweep.section.key=[...], output.dir, or a base-scene section.key");
  cl.study->add_flag(
      "--plan", cl.study_plan,
      "print the cost plan (replicas, piles, particle-steps, wall time on this build) and exit");
  auto* shard = cl.study->add_option("--shard", cl.study_shard,
                                     "run only shard K of N (K/N, 0 <= K < N) of the replicas, without the "
                                     "analysis (job arrays: docs/cluster.md)");
  auto* analyse = cl.study->add_flag("--analyse", cl.study_analyse,
                                     "only the analysis, once every replica (every shard) has run");
  shard->excludes(analyse);
  cl.study->get_option("--plan")->excludes(shard)->excludes(analyse);
  cl.version = app.add_subcommand("version", "print version, backend and threads");
}

// Parses kdem's arguments; returns the exit status when the process should stop
// here (help printed: 0; bad input: 2), or -1 to go on.
int parse_command_line(CLI::App& app, std::vector<char*>& args) {
  if (unknown_subcommand(app, args)) return 2;
  try {
    app.parse(static_cast<int>(args.size()), args.data());
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    app.exit(e);  // prints what was wrong
    return 2;     // bad input, like every other
  }
  return -1;
}

int run_scene_command(const CommandLine& cl) {
  if (!cl.resume_dir.empty()) {
    if (!cl.scene_path.empty() || !cl.overrides.empty())
      throw kdem::InputError("--resume takes no scene or --set: the checkpoint holds the scene");
    return kdem::run_hopper(kdem::scene_from_checkpoint(cl.resume_dir), true);
  }
  const kdem::Scene scene =
      cl.scene_path.empty()
          ? kdem::load_scene_text(kdem::kDefaultSceneToml, "<default hopper scene>", cl.overrides)
          : kdem::load_scene(cl.scene_path, cl.overrides);
  if (scene.hopper) return kdem::run_hopper(scene, false);
  kdem::run_scene(scene);
  return 0;
}

// `kdem lammps`: the script run on kdem's engine, or with --to-scene the one
// scene it maps to, printed (docs/lammps.md).
int run_lammps_command(const CommandLine& cl) {
  if (!cl.lammps_resume.empty()) {
    bool other = !cl.lammps_script.empty();
    for (const char* option : {"--to-scene", "--var", "--log", "--echo", "--out", "--checkpoint-every",
                               "--progress-every", "--partition"})
      other = other || cl.lammps->count(option) > 0;
    if (other)
      throw kdem::InputError(
          "kdem lammps --resume OUT takes no script and no other option (-var, -log, -echo, -partition, "
          "--out, "
          "--checkpoint-every, --progress-every, --to-scene): the checkpoint holds the command line the "
          "script "
          "ran with");
    kdem::lammps::resume_script(cl.lammps_resume, std::cout);
    return 0;
  }
  if (cl.lammps_script.empty())
    throw kdem::InputError("kdem lammps needs a script (kdem lammps IN), or --resume OUT");
  if (cl.lammps_checkpoint_every < 0 || cl.lammps_progress_every < 0)
    throw kdem::InputError("--checkpoint-every and --progress-every take a step count >= 0");
  kdem::lammps::ScriptOptions options;
  options.checkpoint_every = cl.lammps_checkpoint_every;
  options.progress_every = cl.lammps_progress_every;
  options.out_dir = std::filesystem::absolute(cl.lammps_out).string();
  // lmp's -log names a file from where it runs, as --out does.
  options.log_file = cl.lammps_log.empty() || cl.lammps_log == "none"
                         ? cl.lammps_log
                         : std::filesystem::absolute(cl.lammps_log).string();
  options.echo = cl.lammps_echo;
  for (const auto& v : cl.lammps_vars)
    options.variables.emplace_back(v.at(0), std::vector<std::string>(v.begin() + 1, v.end()));
  if (!cl.lammps_partition.empty()) options.partitions = kdem::lammps::partition_count(cl.lammps_partition);
  if (cl.lammps_to_scene && options.partitions > 1)
    throw kdem::InputError(
        "--to-scene maps one simulation: run it without -partition (a world variable's "
        "value by -var instead)");
  if (!cl.lammps_to_scene) {
    kdem::lammps::run_script(cl.lammps_script, options, std::cout);
    return 0;
  }
  // stdout is the scene alone: the script's prints go to stderr.
  const std::string toml = kdem::lammps::script_scene(cl.lammps_script, options, std::cerr);
  std::fputs(toml.c_str(), stdout);
  return 0;
}

int run_study_command(const CommandLine& cl, const kdem::Job& job) {
  if (cl.study_plan)
    return job.rank() == 0 ? kdem::plan_study(kdem::load_study(cl.study_path, cl.study_overrides)) : 0;
  kdem::StudyRunOptions options;
  if (!cl.study_shard.empty()) {
    const kdem::Shard shard = kdem::parse_shard(cl.study_shard);
    options.sharded = true;
    options.shard = shard.index;
    options.shards = shard.count;
  }
  options.analyse_only = cl.study_analyse;
  return kdem::run_study(kdem::load_study(cl.study_path, cl.study_overrides), job, options);
}

// `kdem version`'s lines (one "key value" each).
void print_version(const kdem::RuntimeInfo& info) {
  const std::string mpi = kdem::mpi_built() ? "yes (" + kdem::mpi_library_version() + ")" : "no";
  std::printf("kdem %s\nbackend %s\nkokkos %s\nthreads %d\ndevice %s\narchitecture %s\nmpi %s\n",
              info.kdem_version.c_str(), info.backend.c_str(), info.kokkos_version.c_str(), info.threads,
              info.device.c_str(), info.architecture.c_str(), mpi.c_str());
}

// Runs the chosen subcommand; kdem's error kinds become its exit statuses.
int dispatch(const CommandLine& cl, const kdem::Job& job) {
  try {
    if (*cl.version) {
      print_version(kdem::runtime_info());
      return 0;
    }
    if (job.size() > 1 && !*cl.study)
      throw kdem::InputError("this is rank " + std::to_string(job.rank()) + " of an MPI job of " +
                             std::to_string(job.size()) +
                             ": only `kdem study` spreads over ranks (every rank would run the same command "
                             "into the same folder); run other commands without mpirun");
    if (*cl.plot) return run_plot(cl.plot_dir);
    if (*cl.study) return run_study_command(cl, job);
    if (*cl.accuracy) return run_accuracy(cl.accuracy_path, cl.accuracy_overrides);
    if (*cl.run) return run_scene_command(cl);
    if (*cl.lammps) return run_lammps_command(cl);
  } catch (const kdem::InputError& e) {
    std::fprintf(stderr, "kdem: input error: %s\n", e.what());
    return 2;
  } catch (const kdem::SimulationError& e) {
    std::fprintf(stderr, "kdem: simulation stopped: %s\n", e.what());
    return 3;
  } catch (const kdem::OutputError& e) {
    std::fprintf(stderr, "kdem: output error: %s\n", e.what());
    return 4;
  } catch (const kdem::Interrupted& e) {
    std::fprintf(stderr, "kdem: %s\n", e.what());
    return 130;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "kdem: error: %s\n", e.what());
    return 1;
  }
  return 0;
}

}  // namespace

// Under an MPI job with GPUs, each rank of a node takes its own device (local
// rank modulo the devices it sees), unless the user chose one for Kokkos.
void choose_device(const kdem::Job& job, std::vector<std::string>& extra) {
  if (!job.mpi() || std::getenv("KOKKOS_DEVICE_ID")) return;
  const int devices = kdem::compat::device_count_before_initialize();
  if (devices <= 0) return;
  extra.push_back("--kokkos-device-id=" + std::to_string(job.local_rank() % devices));
  std::fprintf(stderr, "[job] rank %d (local rank %d on %s) uses device %d of %d\n", job.rank(),
               job.local_rank(), job.host().c_str(), job.local_rank() % devices, devices);
}

int main(int argc, char** argv) {
  // A write past a file-size limit (ulimit -f) fails with EFBIG, reported as an
  // output error, instead of SIGXFSZ ending the process without a word.
  std::signal(SIGXFSZ, SIG_IGN);
  // MPI first (a rank's GPU depends on its local rank), and ended last: the
  // Job outlives Kokkos.
  std::unique_ptr<kdem::Job> job;
  try {
    job = kdem::Job::start(argc, argv);
  } catch (const kdem::InputError& e) {
    std::fprintf(stderr, "kdem: input error: %s\n", e.what());
    return 2;
  }
  SplitArgs args = split_args(argc, argv);
  // lmp spells its options -var, -log, -echo and -partition (-p): `kdem lammps` takes those spellings too.
  static char var_option[] = "--var", log_option[] = "--log", echo_option[] = "--echo",
              partition_option[] = "--partition";
  if (args.kdem.size() > 1 && std::string(args.kdem[1]) == "lammps")
    for (char*& a : args.kdem) {
      if (std::string(a) == "-var") a = var_option;
      if (std::string(a) == "-log") a = log_option;
      if (std::string(a) == "-echo") a = echo_option;
      if (std::string(a) == "-partition" || std::string(a) == "-p") a = partition_option;
    }
  CLI::App app{"kdem: discrete-element simulation of granular flow (Kokkos)"};
  CommandLine cl;
  add_subcommands(app, cl);
  if (const int status = parse_command_line(app, args.kdem); status >= 0) return status;
  std::vector<std::string> device_args;
  const bool device_chosen = std::any_of(args.kokkos.begin(), args.kokkos.end(), [](const char* a) {
    return std::string(a).rfind("--kokkos-device-id", 0) == 0 ||
           std::string(a).rfind("--kokkos-num-devices", 0) == 0;
  });
  if (!device_chosen) choose_device(*job, device_args);
  for (auto& a : device_args) args.kokkos.push_back(a.data());
  // Without a binding policy Kokkos warns at start; leave threads unbound unless
  // the user chose otherwise (several kdem processes may share the cores).
  setenv("OMP_PROC_BIND", "false", 0);
  int kokkos_argc = static_cast<int>(args.kokkos.size());
  // A backend that cannot start (a CUDA build on a machine without a GPU) is an
  // error that says which backend and why, not an uncaught exception.
  std::optional<Kokkos::ScopeGuard> kokkos;
  try {
    kokkos.emplace(kokkos_argc, args.kokkos.data());
  } catch (const std::exception& e) {
    std::fprintf(stderr, "kdem: the %s backend of this build could not start: %s\n",
                 Kokkos::DefaultExecutionSpace::name(), e.what());
    // `kdem version` still says what the binary was built for (a GPU build
    // checked on a machine without its GPU), and still fails: nothing can run.
    if (*cl.version) {
      kdem::RuntimeInfo info = kdem::build_info();
      info.device = "none (the backend could not start)";
      print_version(info);
    }
    return 1;
  }
  const int status = dispatch(cl, *job);
  // A rank that fails ends the job: the others would wait for it forever.
  if (status != 0 && job->size() > 1) job->abort(status);
  return status;
}
