// libFuzzer target: a LAMMPS input script as `kdem lammps IN` checks it before a
// step runs (lammps::check_script: every command, then the dry pass through
// LAMMPS' command language, the family's commands and the first run's scene),
// and as `--to-scene` maps it (lammps::script_scene, then kdem's strict scene
// reader). Nothing runs on the engine. The script is in.fuzz in a private folder, the working folder while it
// is read, that also holds scene.data (two spheres), so read_data finds a file; a
// script may include or jump to in.fuzz itself. Lines run are bounded, as a script
// may loop for ever.
#include <sstream>

#include "fuzz_util.hpp"
#include "kdem/lammps_scene.hpp"
#include "kdem/scene.hpp"

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  const std::string data =
      "LAMMPS data file\n\n2 atoms\n1 atom types\n\n0 10 xlo xhi\n0 10 ylo yhi\n0 10 zlo zhi\n\n"
      "Atoms # sphere\n\n1 1 1 1 2 5 5\n2 1 1 1 5 5 5\n";
  kdem_fuzz::write_file(kdem_fuzz::scratch() / "scene.data",
                        reinterpret_cast<const std::uint8_t*>(data.data()), data.size());
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  // In the scratch folder, as lmp reads include and jump files from where it runs.
  static const std::filesystem::path cwd = std::filesystem::current_path();
  std::filesystem::current_path(kdem_fuzz::scratch());
  const std::string script = "in.fuzz";
  kdem_fuzz::write_file(script, data, size);
  kdem::lammps::ScriptOptions options;
  options.out_dir = "out";
  options.line_limit = 2000;
  std::ostringstream screen;
  try {  // what `kdem lammps IN` checks before a step runs
    kdem::lammps::check_script(script, options);
  } catch (const kdem::InputError& e) {
    kdem_fuzz::check_message(e, script);
  }
  try {  // `kdem lammps IN --to-scene`, and the scene read as kdem reads it
    const std::string toml = kdem::lammps::script_scene(script, options, screen);
    (void)kdem::load_scene_text(toml, script, {});
  } catch (const kdem::InputError& e) {
    kdem_fuzz::check_message(e, script);
  }
  std::filesystem::current_path(cwd);
  return 0;
}
