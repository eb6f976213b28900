// A LAMMPS script's checkpoint (OUT/checkpoint.h5, a sealed file): the engine's
// state at a step of one of its runs, and the journal a resumed run replays the
// script from. The script's commands are run again from its first line with
// nothing stepped or written: each run before the checkpoint's is skipped, its
// steps taken from the journal, and each thermo keyword a formula read then is
// given the value it had. At the checkpoint's run the engine comes back from its
// state, the files are cut back to their lengths then, and the script goes on.
#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "kdem/engine.hpp"
#include "kdem/lammps_scene.hpp"

namespace kdem::lammps {

struct ScriptJournal {
  // Each run command run, in order: where it is and its first and last step.
  // The last one is the run the checkpoint was written in.
  struct RunRecord {
    std::string where;
    std::int64_t start = 0, end = 0;
    std::int64_t atoms = 0;  // at the run's start (thermo_temp's dof counts them)
  };
  std::vector<RunRecord> runs;
  // Every thermo keyword value the script's formulas read, in order.
  std::vector<double> thermo_values;
  // The files the script had written (log, prints, dump) and their lengths.
  std::map<std::string, std::int64_t> file_lengths;
  // Every file under the output folder at the checkpoint: a file the script
  // appends to later and that is not among them was made after the checkpoint.
  std::vector<std::string> files_present;
  std::map<std::string, std::int64_t> last_dumps;  // each open dump's last frame's step (-1: none)
};

struct ScriptCheckpoint {
  std::filesystem::path script;  // as the command line named it
  std::filesystem::path folder;  // the folder kdem ran in (the script's names are from there)
  std::uint32_t script_crc = 0;  // of the script's text when it ran
  ScriptOptions options;
  ScriptJournal journal;
  EngineState state;
};

// Writes OUT/checkpoint.h5 (through a temporary name: the one before stays whole
// until the new one is complete).
void write_script_checkpoint(const std::filesystem::path& out_dir, const ScriptCheckpoint& checkpoint);
// OUT/checkpoint.h5, checked, with options.out_dir and the files under the
// output folder where OUT lies now (a copied or moved folder resumes where it
// is; files outside it keep their paths): InputError when it is missing, damaged or not a
// script's checkpoint, or when the script's text is not the one that ran.
ScriptCheckpoint read_script_checkpoint(const std::filesystem::path& out_dir);

// The command line's options as a checkpoint (and a partitioned run's
// partitions.json) records them, and back.
nlohmann::json script_options_json(const ScriptOptions& options);
ScriptOptions script_options_from(const nlohmann::json& record);

// CRC-32 of the script's text (InputError when it cannot be read).
std::uint32_t script_crc(const std::filesystem::path& script);

// The regular files under `dir` (recursively), as absolute paths.
std::vector<std::string> files_under(const std::filesystem::path& dir);

}  // namespace kdem::lammps
