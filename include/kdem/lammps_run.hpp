// `kdem lammps IN`: a LAMMPS granular script of the family run on kdem's engine,
// every `run` continuing the one engine (kernels, dump and step count), with
// LAMMPS' thermo output and thermo keywords read from the engine in formulas,
// so a settle-until-quiet loop runs as written (docs/lammps.md).
#pragma once

#include <filesystem>
#include <ostream>

#include "kdem/lammps_scene.hpp"

namespace kdem::lammps {

// Checks the script (every command it can reach, then a dry pass with its runs
// skipped), then runs it: thermo lines and prints to `screen`, the dump and
// summary.json in options.out_dir. InputError before the first step for what the
// checks find; later, at the command, for what only the real pass reaches;
// SimulationError as `kdem run` has it (the frames written stay).
void run_script(const std::filesystem::path& script, const ScriptOptions& options, std::ostream& screen);

}  // namespace kdem::lammps
