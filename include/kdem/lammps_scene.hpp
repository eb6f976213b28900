// The commands of a LAMMPS granular script of the parity family (read_data,
// groups, gran/hertz/history, nve/sphere, gravity, freeze, wall/gran, an
// evaporating outlet, a dump, one run), collected into the kdem scene they
// describe (TOML text for kdem's own strict reader). Anything else, or a keyword
// kdem does not have, is an InputError naming the file, line and command.
// Host code without Kokkos (issue 27, work in progress).
#pragma once

#include <array>
#include <filesystem>
#include <map>
#include <optional>
#include <ostream>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "kdem/lammps_input.hpp"

namespace kdem::lammps {

class SceneBuilder {
 public:
  explicit SceneBuilder(std::filesystem::path script_dir) : dir_(std::move(script_dir)) {}
  // One command of the family (everything but the language's own).
  void command(const Command& c);
  // The scene of what the commands so far set up, running `steps` steps with its
  // outputs in out_dir. InputError when something it needs is missing.
  std::string scene_toml(long steps, const std::string& out_dir) const;
  static const std::set<std::string>& commands();
  // What the commands so far did not do that LAMMPS would (output only), each
  // once: handed over and forgotten.
  std::vector<std::string> take_notices() { return std::exchange(notices_, {}); }

 private:
  struct Wall {
    char plane = 'x';
    std::string lo, hi;  // "" for NULL
    std::string kn, kt, gamma_n, gamma_t, mu;
  };
  std::set<int> group_types(const Command& c, const std::string& group) const;
  void pair_style(const Command& c);
  void fix(const Command& c);
  void dump(const Command& c);

  std::filesystem::path dir_;
  std::string data_file_;
  std::map<std::string, std::set<int>> groups_;
  std::set<int> frozen_types_;
  std::optional<std::array<std::string, 5>> pair_;  // kn kt gamma_n gamma_t mu
  bool pair_coeff_ = false;
  std::string dt_ = "0.005";  // LAMMPS' lj default
  std::string skin_ = "0.3";  // LAMMPS' lj default
  std::array<double, 3> gravity_{0, 0, 0};
  std::vector<Wall> walls_;
  std::map<std::string, std::array<std::string, 6>> regions_;
  std::optional<std::string> outlet_below_y_;
  bool integrated_ = false;
  std::string dump_file_;
  long dump_every_ = 0;
  std::vector<std::string> notices_;
};

// How `kdem lammps` reads a script: lmp's -var values, the scene's output folder,
// and a bound on the lines run (Interpreter::limit_lines; -1: none).
struct ScriptOptions {
  std::vector<std::pair<std::string, std::vector<std::string>>> variables;
  std::string out_dir = "lammps-out";
  long line_limit = -1;
};

// The kdem scene (TOML text) of a script of the family: every command it can
// reach checked first, then the script run by the command language (its print
// lines and the builder's notices to `screen`) up to its one `run N`, which sets
// the scene's steps.
// InputError (file, line, command) for anything outside the family, a command
// after the run, or no run at all.
std::string script_scene(const std::filesystem::path& script, const ScriptOptions& options,
                         std::ostream& screen);

}  // namespace kdem::lammps
