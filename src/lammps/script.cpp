#include <stdlib.h>

#include <cstdint>
#include <filesystem>
#include <sstream>
#include <string>

#include "kdem/errors.hpp"
#include "kdem/io.hpp"
#include "kdem/lammps_input.hpp"
#include "kdem/lammps_scene.hpp"
#include "kdem/scene.hpp"

namespace kdem::lammps {

namespace {

// A private folder, removed with everything in it when this goes.
struct ScratchFolder {
  std::filesystem::path path;
  ScratchFolder() {
    std::string tmpl = (std::filesystem::temp_directory_path() / "kdem-lammps.XXXXXX").string();
    if (!mkdtemp(tmpl.data())) throw InputError("kdem lammps: cannot make a scratch folder in " + tmpl);
    path = tmpl;
  }
  ~ScratchFolder() {
    std::error_code ec;
    std::filesystem::remove_all(path, ec);
  }
  ScratchFolder(const ScratchFolder&) = delete;
  ScratchFolder& operator=(const ScratchFolder&) = delete;
};

// A kdem scene's outlet removes every mobile atom below it, LAMMPS' evaporate at
// most N a step: the same only with N no less than the atoms (the run of a
// script stops where a step takes more, ScriptRun::check_outlet_count; a scene
// has no such check).
void check_scene_outlet(const SceneBuilder& builder, const Scene& scene) {
  const auto& outlet = builder.outlet();
  if (!outlet) return;
  const HostParticles atoms = read_lammps_data(scene.particles.data);
  const std::string gap = builder.outlet_gap(atoms);
  if (!gap.empty()) throw InputError(gap);
  if (outlet->max_per_step < static_cast<long>(atoms.size()))
    throw InputError(
        "fix " + outlet->id + " (" + outlet->where +
        ") deletes at most N = " + std::to_string(outlet->max_per_step) + " atoms a step, fewer than the " +
        std::to_string(atoms.size()) +
        " atoms: a kdem scene's outlet removes every one below it (give N at least the atom "
        "count, or run the script with kdem lammps, which stops where a step takes more than N)");
}

}  // namespace

void apply_options(Interpreter& interpreter, const ScriptOptions& options, long line_limit) {
  interpreter.set_echo(options.echo, "-echo");
  interpreter.set_partition(options.partition, options.partitions);
  interpreter.limit_lines(options.line_limit >= 0 ? options.line_limit : line_limit);
  for (const auto& [name, values] : options.variables) interpreter.define_command_line_variable(name, values);
}

int partition_count(const std::vector<std::string>& words) {
  const auto positive = [](const std::string& text) {
    if (text.empty() || text.size() > 6 || text.find_first_not_of("0123456789") != std::string::npos)
      return 0;
    return std::stoi(text);
  };
  int count = 0;
  for (const std::string& w : words) {
    const std::size_t x = w.find('x');
    const int m = x == std::string::npos ? 1 : positive(w.substr(0, x));
    const int p = positive(x == std::string::npos ? w : w.substr(x + 1));
    if (m < 1 || p < 1 || count + m > 100000)
      throw InputError("-partition " + w + ": lmp's partitions are MxP (M partitions of P processes) or P");
    count += m;
  }
  if (count < 1) throw InputError("-partition: give MxP, e.g. -partition 4x1");
  return count;
}

void check_write_data(const Command& c) {
  if (c.words.size() < 2) throw InputError(c.where() + ": write_data takes a file name");
  for (std::size_t k = 2; k < c.words.size(); ++k)
    if (c.words[k] != "nocoeff" && c.words[k] != "nofix")
      throw InputError(
          c.where() + ": write_data keyword '" + c.words[k] +
          "' is not one kdem reads (nocoeff, nofix: kdem writes no coefficients or fixes anyway)");
}

void print_notices(SceneBuilder& builder, ScriptOutput& output) {
  for (const std::string& notice : builder.take_notices()) output.line("kdem lammps: NOTE: " + notice);
}

void write_atoms(const SceneBuilder& builder, const std::string& out_dir) {
  std::error_code ec;
  std::filesystem::create_directories(out_dir, ec);
  if (ec) throw InputError("the output folder '" + out_dir + "' cannot be created: " + ec.message());
  write_file_atomic((std::filesystem::path(out_dir) / builder.atoms_file()).string(), builder.atoms_data());
}

// run N [upto] [pre yes|no] [post yes|no]: the steps to take from `current`.
// pre and post only choose what LAMMPS prints and re-sets up; kdem's engine
// carries on the same either way.
long run_steps(const Command& c, std::int64_t current) {
  const auto& w = c.words;
  const auto refuse = [&](const std::string& why) {
    throw InputError(c.where() + ": run: " + why +
                     " (kdem takes run N [upto] [pre yes|no] [post yes|no]; no start, stop, every yet)");
  };
  if (w.size() < 2 || w[1].empty() || w[1].size() > 12 ||
      w[1].find_first_not_of("0123456789") != std::string::npos)
    refuse("N must be a whole number");
  long n = std::stol(w[1]);
  for (std::size_t k = 2; k < w.size(); ++k) {
    if (w[k] == "upto") {
      if (n < current) refuse("upto " + w[1] + " is below the current step " + std::to_string(current));
      n -= static_cast<long>(current);
    } else if ((w[k] == "pre" || w[k] == "post") && k + 1 < w.size() &&
               (w[k + 1] == "yes" || w[k + 1] == "no")) {
      ++k;
    } else {
      refuse("'" + w[k] + "' is not a keyword kdem reads");
    }
  }
  return n;
}

// The dry pass reads thermo keywords as 0; a script that loops until the engine
// says stop may loop for ever here, so the pass ends at its line limit (10^5
// lines unless options bound it), having checked what it reached.
void check_script(const std::filesystem::path& script, const ScriptOptions& options) {
  std::set<std::string> known = SceneBuilder::commands();
  known.insert({"run", "clear", "write_data"});
  Interpreter::check_commands(script, known);
  SceneBuilder builder(script.parent_path());
  std::ostringstream screen;
  ScriptOutput output(screen, {}, true);
  Interpreter* interpreter = nullptr;  // its variables: v_NAME thermo columns, create_atoms var
  bool ran = false;                    // in this simulation (since the last clear)
  HostParticles atoms;                 // its atoms at the first run (the frozen ones stay there)
  const auto check_outlet = [&](const Command& c) {
    const std::string gap = builder.outlet_gap(atoms);
    if (!gap.empty()) throw InputError(c.where() + ": " + c.words[0] + " " + c.words[1] + ": " + gap);
  };
  const auto handle = [&](const Command& c) {
    if (c.words[0] == "clear") {
      if (c.words.size() != 1) throw InputError(c.where() + ": clear takes no arguments");
      builder = SceneBuilder(script.parent_path());
      ran = false;
      return;
    }
    if (c.words[0] == "write_data") return check_write_data(c);
    if (c.words[0] != "run") {
      builder.command(c, *interpreter);
      if (ran && c.words[0] == "fix") check_outlet(c);
      return;
    }
    run_steps(c, 0);
    builder.check_thermo_columns(c, interpreter->variables());
    if (!ran) {
      try {
        // Made atoms go to a scratch folder here: the checks write nothing.
        const ScratchFolder scratch;
        const std::string dir = builder.creates_atoms() ? scratch.path.string() : options.out_dir;
        if (builder.creates_atoms()) write_atoms(builder, dir);
        const Scene scene = load_scene_text(builder.scene_toml(1, dir), script.string(), {});
        atoms = read_lammps_data(scene.particles.data);
        const std::string outlet = builder.outlet_gap(atoms);
        if (!outlet.empty()) throw InputError(outlet);
        for (int type : atoms.type) {
          if (!builder.moves(type) && !builder.frozen(type))
            throw InputError(builder.type_name(type) +
                             " is neither integrated (fix nve/sphere) nor frozen (fix freeze): LAMMPS would "
                             "leave it in place with its mass in its contacts, which kdem does not model; "
                             "integrate it or freeze it");
          const std::string gap = builder.force_gap(type);
          if (!gap.empty()) throw InputError(gap);
        }
      } catch (const InputError& e) {
        throw InputError(c.where() + ": " + c.words[0] + " " + (c.words.size() > 1 ? c.words[1] : "") + ": " +
                         e.what());
      }
    }
    ran = true;
    builder.begin_runs(c);
  };
  // Values of the engine read as 0, but what they name (a compute, a group, a
  // region) must exist.
  const auto value = [&](const std::string& k) { return builder.engine_value(k), 0.0; };
  Interpreter checking(output, handle, value);
  interpreter = &checking;
  apply_options(checking, options, 100000);
  try {
    checking.run_file(script);
  } catch (const LineLimitReached&) {
    return;
  }
}

std::string script_scene(const std::filesystem::path& script, const ScriptOptions& options,
                         std::ostream& screen) {
  std::set<std::string> known = SceneBuilder::commands();
  known.insert({"run", "clear", "write_data"});
  Interpreter::check_commands(script, known);
  SceneBuilder builder(script.parent_path());
  Interpreter* interpreter = nullptr;  // its variables, for create_atoms var
  std::string scene;
  ScriptOutput output(screen, options.out_dir, true);  // --to-scene writes no file but the atoms
  const auto handle = [&](const Command& c) {
    if (!scene.empty())
      throw InputError(c.where() + ": " + c.words[0] +
                       " after the run: a kdem scene is one run (--to-scene maps scripts of one run)");
    if (c.words[0] == "clear") {
      if (c.words.size() != 1) throw InputError(c.where() + ": clear takes no arguments");
      builder = SceneBuilder(script.parent_path());
      return;
    }
    if (c.words[0] == "write_data") {
      output.line("kdem lammps: NOTE: " + c.where() + ": write_data: --to-scene writes no data file");
      return;
    }
    if (c.words[0] == "velocity")
      throw InputError(c.where() +
                       ": velocity: a kdem scene reads its velocities from the data file "
                       "(--to-scene maps scripts whose atoms start as the data file has them)");
    if (c.words[0] != "run") {
      builder.command(c, *interpreter);
      print_notices(builder, output);
      return;
    }
    if (c.words.size() != 2) throw InputError(c.where() + ": --to-scene takes run N (no upto, pre, post)");
    const long steps = run_steps(c, 0);
    try {  // what the run lacks is the run's error
      if (builder.creates_atoms()) write_atoms(builder, options.out_dir);
      scene = builder.scene_toml(steps, options.out_dir);
      check_scene_outlet(builder, load_scene_text(scene, script.string(), {}));
    } catch (const InputError& e) {
      throw InputError(c.where() + ": run " + c.words[1] + ": " + e.what());
    }
    builder.begin_runs(c);
    print_notices(builder, output);
  };
  const auto thermo = [](const std::string& k) -> double {
    throw InputError("thermo keyword " + k + ": a kdem scene is one run, with no value to read before it");
  };
  Interpreter to_scene(output, handle, thermo);
  interpreter = &to_scene;
  apply_options(to_scene, options);
  to_scene.run_file(script);
  if (scene.empty()) throw InputError(script.string() + ": the script has no run");
  return scene;
}

}  // namespace kdem::lammps
