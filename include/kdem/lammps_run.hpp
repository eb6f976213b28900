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
// options.checkpoint_every > 0: OUT/checkpoint.h5 at the multiples of that step,
// and always when SIGINT or SIGTERM stops a run (Interrupted, after the step).
void run_script(const std::filesystem::path& script, const ScriptOptions& options, std::ostream& screen);

// `kdem lammps --resume OUT`: the script of OUT/checkpoint.h5, with the command
// line it ran with, from the checkpoint on. The script is replayed from its first
// line (nothing stepped, nothing written) to the checkpoint's run, its runs and
// thermo values checked against the checkpoint's journal, so a resumed script's
// screen, log, prints and dump from the checkpoint on are those of an unbroken
// run. InputError when the checkpoint is missing or damaged, or the script no
// longer runs as it did (its text, a -var or a file it reads changed).
void resume_script(const std::filesystem::path& out_dir, std::ostream& screen);

}  // namespace kdem::lammps
