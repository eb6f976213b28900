// The commands of a LAMMPS granular script of the parity family (read_data,
// groups, gran/hertz/history, nve/sphere, gravity, freeze, wall/gran, an
// evaporating outlet, a dump, one run), collected into the kdem scene they
// describe (TOML text for kdem's own strict reader). Anything else, or a keyword
// kdem does not have, is an InputError naming the file, line and command.
// Host code without Kokkos (issue 27, work in progress).
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <map>
#include <optional>
#include <ostream>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "kdem/io.hpp"
#include "kdem/lammps_atoms.hpp"
#include "kdem/lammps_input.hpp"

namespace kdem::lammps {

class SceneBuilder {
 public:
  explicit SceneBuilder(std::filesystem::path script_dir) : dir_(std::move(script_dir)) {}
  // One command of the family (everything but the language's own), with the
  // interpreter's variables (create_atoms ... var and set read and set them).
  void command(const Command& c, Interpreter& interpreter);
  // The scene of what the commands so far set up, running `steps` steps with its
  // outputs in out_dir. InputError when something it needs is missing.
  std::string scene_toml(long steps, const std::string& out_dir) const;
  static const std::set<std::string>& commands();
  // What the commands so far did not do that LAMMPS would (output only), each
  // once: handed over and forgotten.
  std::vector<std::string> take_notices() { return std::exchange(notices_, {}); }

  // From the first run on, a command may change only what a running engine can:
  // a wall removed (unfix), the outlet, thermo output; anything else is refused.
  // `run` is the first run's command (its notice: thermo output not written).
  void begin_runs(const Command& run);
  // Whether atoms of `type` are integrated (fix nve/sphere) and not frozen: kdem
  // integrates every type it does not freeze, so check_script refuses a type that
  // is neither (LAMMPS would leave it in place, its mass still in its contacts).
  bool moves(int type) const;
  bool frozen(int type) const { return frozen_types_.count(type) > 0; }
  // Why kdem would not move atoms of `type` as LAMMPS does under the gravity and
  // wall fixes and the neighbour exclusions ("" when it would): kdem applies the
  // fixes to every moving atom and never moves a frozen one, LAMMPS to their
  // groups, and to a frozen atom that fix nve/sphere integrates when they come
  // after the freeze; kdem excludes no contact of a moving atom.
  std::string force_gap(int type) const;
  // The IDs of the wall fixes, in the order of the scene's [[walls]].
  std::vector<std::string> wall_ids() const;
  // fix ID GROUP evaporate 1 N REGION SEED: kdem's outlet, which removes every
  // mobile atom below the region's top face at the step it gets there.
  struct Outlet {
    std::string id, where;  // the fix and its command's file and line
    std::string below_y;    // the region's top face, as written
    std::set<int> types;    // its group's (empty: all)
    long max_per_step = 0;  // N: LAMMPS deletes at most N a step, chosen at random
  };
  const std::optional<Outlet>& outlet() const { return outlet_; }
  const std::array<double, 3>& gravity() const { return gravity_; }
  // Why kdem's outlet would not remove what LAMMPS' evaporate does with these
  // atoms ("" when it would): the fix's group leaves out a moving type (kdem's
  // outlet takes every mobile atom), or holds a frozen atom inside the region
  // (LAMMPS deletes it; kdem's frozen atoms stay, and never move).
  std::string outlet_gap(const HostParticles& atoms) const;
  // dump ID GROUP custom N FILE COLUMNS... with its dump_modify: LAMMPS' text
  // dump (lammps/dump.cpp writes its frames).
  struct Dump {
    std::string id, file;
    long every = 0;
    std::set<int> types;               // its group's (empty: all)
    std::vector<std::string> columns;  // of dump_columns()
    std::string float_format = "%g";   // LAMMPS' default; dump_modify format float
    bool sorted = false;               // dump_modify sort id (kdem sorts by id either way)
    std::string where;                 // its command's file and line
    bool noted = false;                // note_unsorted_dumps has said so
    // Whether it has a force or torque column (fx fy fz tqx tqy tqz).
    bool loads() const;
  };
  // A notice for each dump without sort id not noted yet (kdem sorts its rows).
  void note_unsorted_dumps();
  // The dumps defined now, in the order they were (undump removes one).
  const std::vector<Dump>& dumps() const { return dumps_; }
  static const std::vector<std::string>& dump_columns();

  // velocity GROUP set ... / zero linear, in the script's order (before the
  // first run only: apply_velocities gives them to the atoms).
  struct VelocityChange {
    std::set<int> types;                       // the group's (empty: all)
    std::array<std::optional<double>, 3> set;  // set: the components given (NULL: none)
    bool sum = false;                          // set ... sum yes: added to the velocity
    bool zero_linear = false;                  // zero linear: the group's centre-of-mass velocity removed
    bool zero_angular = false;                 // zero angular: its rotation about the centre of mass removed
    // create T SEED: LAMMPS' random velocities at temperature T (dist, mom,
    // loop all|local|geom and sum as its velocity create has them).
    struct Create {
      enum class Loop { All, Local, Geom };
      double temperature = 0.0;
      std::int64_t seed = 0;
      bool gaussian = false, zero_momentum = true, zero_rotation = false;
      Loop loop = Loop::All;
    };
    std::optional<Create> create;
  };
  const std::vector<VelocityChange>& velocity_changes() const { return velocities_; }

  // Whether the script makes its atoms (create_box, create_atoms, delete_atoms,
  // set) rather than read them (read_data); then atoms_data() is the data file
  // (atom_style sphere) the scene reads, as `atoms.data` in its output folder.
  bool creates_atoms() const { return box_.has_value(); }
  std::string atoms_data() const;
  static constexpr const char* kAtomsFile = "atoms.data";
  // The name of that file in the output folder (kAtomsFile unless set: a script's
  // later simulations, after `clear`, name theirs apart).
  const std::string& atoms_file() const { return atoms_file_; }
  void set_atoms_file(std::string name) { atoms_file_ = std::move(name); }

  // Each atom's kdem type stands for its LAMMPS type and the groups it joined
  // (scene_groups.cpp): the LAMMPS type of a kdem type, which dumps and data
  // files print, and the kdem types of a LAMMPS type.
  int lammps_type(int kdem_type) const;
  std::set<int> kdem_types(int lammps_type) const;
  // "atom type T", with which of its atoms where groups split it.
  std::string type_name(int kdem_type) const;
  // Whether some LAMMPS type has more than one kdem type (output must map them).
  bool splits_types() const { return static_cast<int>(lammps_types_.size()) > atom_types_ + 1; }

  // thermo N, thermo_style custom ..., thermo_modify norm (lj: yes).
  struct Thermo {
    long every = 0;
    bool custom = false;                  // thermo_style custom: the only style kdem writes
    std::vector<std::string> columns;     // its keywords
    std::optional<bool> norm;             // thermo_modify norm; unset: yes in lj units, no in others (LAMMPS)
    std::string float_format = "%12.8g";  // LAMMPS' default; thermo_modify format float
    bool flush = false;                   // thermo_modify flush yes: the screen flushed at each line
    std::string lost = "error";           // thermo_modify lost ignore|warn|error (LAMMPS' default: error)
  };
  const Thermo& thermo() const { return thermo_; }
  bool thermo_norm() const { return thermo_.norm.value_or(units_ == "lj"); }
  // compute_modify thermo_temp dynamic/dof: thermo's ke counts the atoms now (yes)
  // or at the run's start (no, LAMMPS' default).
  bool thermo_temp_dynamic() const { return thermo_temp_dynamic_; }
  // The thermo keywords kdem evaluates, in output and in formulas.
  static const std::set<std::string>& thermo_keywords();

  // An engine value that a formula or thermo column names, as the commands so far
  // define it: a thermo keyword, c_ID of a compute (its group's translational or
  // rotational energy), or count(GROUP[,REGION]) or mass(GROUP[,REGION]).
  // InputError (naming the value) for a compute, group or region that does not exist.
  struct EngineValue {
    enum class Kind { Keyword, Translational, Rotational, Count, Mass } kind = Kind::Keyword;
    std::string text;             // as named
    std::set<int> types;          // the group's types (empty: every type)
    std::optional<Block> region;  // count and mass: the region's atoms only
  };
  EngineValue engine_value(const std::string& text) const;
  // count() or mass() before the first run: of the atoms the commands made, or
  // of the data file's, in their order (LAMMPS' group->count and group->mass).
  double atoms_sum(const EngineValue& value) const;
  // At a run: every thermo_style column is a value kdem evaluates, or v_NAME of
  // an equal-style variable.
  void check_thermo_columns(const Command& run, const std::map<std::string, Variable>& variables) const;

 private:
  struct Wall {
    std::string id;
    char plane = 'x';
    std::string lo, hi;  // "" for NULL
    std::string law;     // hertz/history, hooke/history or hooke
    std::string kn, kt, gamma_n, gamma_t, mu;
  };
  std::set<int> group_types(const Command& c, const std::string& group) const;
  void group(const Command& c);
  void group_region(const Command& c, const std::string& name, const Block& region);
  std::vector<std::set<int>*> type_sets();
  int new_kdem_type(int from, bool joins);
  int type_for_new_atoms(int lammps_type);
  void pair_style(const Command& c);
  void units(const Command& c);
  void comm_modify(const Command& c);
  void neigh_modify(const Command& c);
  void compute_modify(const Command& c);
  void gravity_fix(const Command& c);
  void fix(const Command& c);
  void fix_style(const Command& c);
  void dump(const Command& c);
  void thermo_command(const Command& c);
  void region(const Command& c);
  Block region_block(const Command& c, const std::string& id) const;
  void create_box(const Command& c);
  void create_atoms(const Command& c, Interpreter& interpreter);
  void delete_atoms(const Command& c);
  void set_atoms(const Command& c);
  void keep_atoms(const std::vector<char>& deleted, bool compress);
  void unfix(const Command& c);
  void compute(const Command& c);
  void velocity(const Command& c);
  void velocity_create(const Command& c, VelocityChange change);
  void check_while_running(const Command& c) const;
  void check_loads(const Command& c, const Dump& dump) const;

  std::filesystem::path dir_;
  std::string data_file_;
  std::map<std::string, std::set<int>> groups_;
  std::set<int> frozen_types_;
  std::optional<std::array<std::string, 5>> pair_;  // kn kt gamma_n gamma_t mu
  std::string pair_law_;                            // hertz/history, hooke/history or hooke
  bool pair_coeff_ = false;
  std::string units_ = "lj";
  bool neighbor_multi_ = false;       // neighbor SKIN multi (comm_modify mode multi needs it)
  long neighbor_delay_ = 10;          // neigh_modify delay (LAMMPS' default)
  bool thermo_temp_dynamic_ = false;  // compute_modify thermo_temp dynamic/dof
  std::string dt_ = "0.005";          // LAMMPS' lj default
  std::string skin_ = "0.3";          // LAMMPS' lj default
  std::array<double, 3> gravity_{0, 0, 0};
  std::vector<Wall> walls_;
  std::map<std::string, std::array<std::string, 6>> regions_;  // block faces as written
  std::map<std::string, bool> region_side_in_;
  // The atoms a script makes (in LAMMPS' order, with its IDs), in the box of
  // create_box, with atom_style sphere's defaults: diameter 1, density 1.
  struct Atom {
    std::int64_t id = 0;
    int type = 1;
    double diameter = 1.0, density = 1.0;
    Point x{};
  };
  std::optional<Block> box_;
  int atom_types_ = 0;
  std::vector<int> lammps_types_;  // of each kdem type 1, 2, ... (create_box; empty with read_data)
  std::vector<Atom> atoms_;
  std::string atoms_file_ = kAtomsFile;
  std::optional<Outlet> outlet_;
  bool integrated_ = false;
  std::optional<std::set<int>> integrated_types_ = std::set<int>{};  // unset: every type (group all)
  std::vector<Dump> dumps_;
  Dump* find_dump(const Command& c, const std::string& id);
  void dump_modify(const Command& c);
  std::vector<VelocityChange> velocities_;
  std::vector<std::string> notices_;
  std::map<std::string, std::string> fixes_;  // ID -> style
  struct Compute {
    std::string style;    // ke or erotate/sphere
    std::set<int> types;  // its group's (empty: all)
  };
  std::map<std::string, Compute> computes_;
  struct ForceFix {
    std::string id;
    std::set<int> types;        // its group's (empty: all)
    bool after_freeze = false;  // defined after a fix freeze
  };
  std::vector<ForceFix> force_fixes_;  // gravity and wall/gran
  struct Excluded {
    std::string group;
    std::set<int> types;  // its types (empty: all)
  };
  std::optional<Excluded> excluded_;  // neigh_modify exclude group G G
  Thermo thermo_;
  bool running_ = false;
};

// How `kdem lammps` reads a script: lmp's -var values, the output folder (where
// every file the script names relative goes), lmp's -log (empty: log.lammps in
// the output folder; "none": no log) and -echo, and a bound on the lines run
// (Interpreter::limit_lines; -1: none).
struct ScriptOptions {
  std::vector<std::pair<std::string, std::vector<std::string>>> variables;
  std::string out_dir = "lammps-out";
  std::string log_file;
  std::string echo = "log";
  long line_limit = -1;
  std::int64_t checkpoint_every = 0;    // steps between checkpoints (0: only when a signal stops the run)
  std::int64_t progress_every = 10000;  // steps between progress lines when stderr is no terminal (0: none)
  int partitions = 1;                   // lmp's -partition: how many
  int partition = 0;                    // and which one this run is (0-based)
};

// The atoms a script made (SceneBuilder::atoms_data) as OUT_DIR/atoms_file(), the
// folder made if need be, the file written whole or not at all.
void write_atoms(const SceneBuilder& builder, const std::string& out_dir);

// One frame of `dump` at `step` (LAMMPS' dump custom text; rows sorted by id,
// LAMMPS' types): the particles of the dump's group; `forces` (row for row as p)
// for a dump with force or torque columns (Dump::loads), else unread.
std::string lammps_dump_frame(const SceneBuilder::Dump& dump, std::int64_t step, const HostParticles& p,
                              const HostForces* forces, const SceneBuilder& builder);

// The velocity commands, in order, applied to atoms in LAMMPS' order (its
// velocity set and zero linear, to the bit).
void apply_velocities(const std::vector<SceneBuilder::VelocityChange>& changes, HostParticles& particles);

// lmp's -partition words (M x P, or P: one partition of P processes, each word)
// as the number of partitions; P is LAMMPS' processes, kdem's partitions each
// run on one engine. InputError for anything else.
int partition_count(const std::vector<std::string>& words);

// The command line's -echo, -var and line bound given to an interpreter
// (line_limit where options set none; -1: no bound).
void apply_options(Interpreter& interpreter, const ScriptOptions& options, long line_limit = -1);

// write_data FILE [nocoeff] [nofix]: InputError at the command otherwise.
void check_write_data(const Command& write_data);

// The builder's notices (take_notices), each a line of the script's output.
void print_notices(SceneBuilder& builder, ScriptOutput& output);

// run N [upto] [pre yes|no] [post yes|no]: the steps it takes from step
// `current` (InputError at the command otherwise).
long run_steps(const Command& run, std::int64_t current);

// The checks `kdem lammps` makes before a step runs: every command the script can
// reach (Interpreter::check_commands), then a dry pass that reads the script with
// its runs skipped and thermo keywords as 0, so that every command's keywords
// on the path it takes are checked and the first run's scene is read by kdem's
// scene reader. InputError (file, line, command) for the first problem.
void check_script(const std::filesystem::path& script, const ScriptOptions& options);

// The kdem scene (TOML text) of a script of the family with one run
// (`kdem lammps --to-scene`): every command it can reach checked first, then the
// script run by the command language (its print lines and the builder's notices
// to `screen`) up to its `run N`, which sets the scene's steps. InputError (file,
// line, command) for anything outside the family, a command after the run, a
// thermo keyword in a formula, or no run at all.
std::string script_scene(const std::filesystem::path& script, const ScriptOptions& options,
                         std::ostream& screen);

}  // namespace kdem::lammps
