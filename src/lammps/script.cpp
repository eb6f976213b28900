#include <string>

#include "kdem/errors.hpp"
#include "kdem/lammps_input.hpp"
#include "kdem/lammps_scene.hpp"

namespace kdem::lammps {

std::string script_scene(const std::filesystem::path& script, const ScriptOptions& options,
                         std::ostream& screen) {
  std::set<std::string> known = SceneBuilder::commands();
  known.insert("run");
  Interpreter::check_commands(script, known);
  SceneBuilder builder(script.parent_path());
  std::string scene;
  const auto handle = [&](const Command& c) {
    if (!scene.empty())
      throw InputError(c.where() + ": " + c.words[0] +
                       " after the run: kdem lammps runs a script up to its one run (so far)");
    if (c.words[0] != "run") {
      builder.command(c);
      for (const std::string& notice : builder.take_notices())
        screen << "kdem lammps: NOTE: " << notice << "\n";
      return;
    }
    if (c.words.size() != 2 || c.words[1].empty() || c.words[1].size() > 12 ||
        c.words[1].find_first_not_of("0123456789") != std::string::npos)
      throw InputError(c.where() + ": kdem lammps takes run N (no upto, start, stop, pre, post, every yet)");
    try {  // what the run lacks is the run's error
      scene = builder.scene_toml(std::stol(c.words[1]), options.out_dir);
    } catch (const InputError& e) {
      throw InputError(c.where() + ": run " + c.words[1] + ": " + e.what());
    }
  };
  const auto thermo = [](const std::string& k) -> double {
    throw InputError("thermo keyword " + k + ": kdem lammps does not evaluate thermo keywords yet");
  };
  Interpreter interpreter(screen, handle, thermo);
  interpreter.limit_lines(options.line_limit);
  for (const auto& [name, values] : options.variables) interpreter.define_command_line_variable(name, values);
  interpreter.run_file(script);
  if (scene.empty()) throw InputError(script.string() + ": the script has no run");
  return scene;
}

}  // namespace kdem::lammps
