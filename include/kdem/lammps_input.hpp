// The command language of LAMMPS input scripts, as `kdem lammps` (issue 27) reads
// it: lines with `&` continuations and `#` comments, quoted words, `$x`, `${name}`
// and `$(expression)` substitution, variables (index, loop, string, equal),
// (and internal), `next`, `label`, `jump`, `if`, `print`, `include`, `echo`, `log`. Every other command goes
// to the caller's handler, which runs it or refuses it. Host code without Kokkos; checked against Debian's
// lmp on the same scripts (tests/test_lammps_input.cpp).
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <memory>
#include <ostream>
#include <set>
#include <string>
#include <vector>

#include "kdem/errors.hpp"

namespace kdem::lammps {

// One command of a script: where it is, and its words (quotes removed).
struct Command {
  std::string file;
  int line = 0;
  std::vector<std::string> words;
  std::string text;  // the line as split into words: comment stripped, variables substituted
  std::string where() const { return file + ":" + std::to_string(line); }
};

// A variable: index and loop walk through their values (`next`), string holds
// text, equal holds a formula evaluated each time it is read, internal a number
// that a command sets (create_atoms ... set x NAME).
struct Variable {
  enum class Style { Index, Loop, String, Equal, Internal } style = Style::Index;
  std::vector<std::string> values;  // index: the values; loop: first and last; string, equal, internal
                                    // (the number as %.17g: exact): one
  long position = 0;                // index and loop: the current value
  int pad = 0;                      // loop ... pad: the digits of the last value
};

// Reads a value of the simulation for a formula: a thermo keyword (`step`,
// `atoms`, `ke`, ...), a compute (`c_ID`) or a group function as written
// (`count(GROUP)`, `count(GROUP,REGION)`, `mass(...)`); throws InputError where
// the caller has none.
using ThermoKeyword = std::function<double(const std::string& keyword)>;

// An equal-style formula with LAMMPS' precedence (unary - and ! above ^, ^
// above * / %, then + -, comparisons, == !=, &&, || and |^, all left to right),
// its math functions and v_NAME references.
double evaluate_formula(const std::string& formula, const std::map<std::string, Variable>& variables,
                        const ThermoKeyword& thermo);

// Where a script's text goes, as LAMMPS sends it: the screen, and the log file
// while one is open (lmp's -log, the `log` command). A file named relative goes
// into `files_dir` (the run's output folder) when one is set. A dry output (the
// checks before a run) opens no file and writes nothing.
class ScriptOutput {
 public:
  explicit ScriptOutput(std::ostream& screen, std::filesystem::path files_dir = {}, bool dry = false);
  // The log from now on, the one open before closed (InputError if it cannot be opened).
  void open_log(const std::string& file, bool append);
  void close_log();
  // One line, to the screen and the log as asked (the log only while open).
  void line(const std::string& text, bool to_screen = true, bool to_log = true);
  // `print ... file/append F`: one line added to F (truncated first unless append).
  void write_file_line(const std::string& file, const std::string& text, bool append);
  std::filesystem::path resolve(const std::string& file) const;
  bool dry() const { return dry_; }
  std::ostream& screen() { return *screen_; }

  // A resumed script's commands before its checkpoint (replaying): nothing goes
  // to the screen or to a file, but the log's name is kept for resume().
  void set_replaying(bool replaying) { replaying_ = replaying; }
  // Every file written so far (logs, print files) and its length now, the log
  // flushed first: what a checkpoint records.
  std::map<std::string, std::int64_t> file_lengths();
  // Where a replay reaches its checkpoint: each file cut back to its length then
  // (a shorter one was emptied again since, as the script will again), the log
  // open again to append; a file under the output folder that `present` (the
  // files there at the checkpoint) lacks was made after it, so the first line
  // the script adds to it starts it afresh.
  void resume(const std::map<std::string, std::int64_t>& lengths, const std::vector<std::string>& present);

 private:
  bool fresh_since_checkpoint(const std::filesystem::path& path);

  std::ostream* screen_;
  std::filesystem::path files_dir_;
  bool dry_;
  bool replaying_ = false;
  bool resumed_ = false;  // resume() has run: fresh_since_checkpoint asks
  std::ofstream log_;
  std::string log_path_;             // the open log's (empty: none)
  std::set<std::string> written_;    // every file a line went to
  std::set<std::string> present_;    // resume(): the files there at the checkpoint
  std::set<std::string> restarted_;  // and those started afresh since
};

// LAMMPS' input loop over one script and the files it includes.
// Interpreter::limit_lines' bound reached: a script that may be fine, only long.
class LineLimitReached : public InputError {
 public:
  using InputError::InputError;
};

class Interpreter {
 public:
  // The caller's commands (everything but the language's own), each run in order.
  using Handler = std::function<void(const Command&)>;
  Interpreter(ScriptOutput& output, Handler handler, ThermoKeyword thermo);
  // Output to `screen` alone (no log file).
  Interpreter(std::ostream& screen, Handler handler, ThermoKeyword thermo);

  // `echo none|screen|log|both` (LAMMPS' default: log): each command line as read,
  // then as substituted where that changed it.
  void set_echo(const std::string& style, const std::string& where);

  // lmp's -partition: this interpreter runs partition `index` (0-based) of
  // `count`; world variables take its value, and `partition yes|no N` asks it.
  void set_partition(int index, int count);

  // `-var NAME VALUE ...` of the command line: an index variable that the
  // script's own `variable NAME index ...` does not replace.
  void define_command_line_variable(const std::string& name, const std::vector<std::string>& values);
  // Runs the script from its first line (InputError names file, line and command).
  void run_file(const std::filesystem::path& script);
  // Runs one command line, as `if ... then` does with its quoted commands.
  void run_line(const std::string& text, const std::string& file, int line);
  const std::map<std::string, Variable>& variables() const { return variables_; }
  // An internal-style variable's value, as a command sets it (InputError, naming
  // `where`, if NAME is not one).
  void set_internal(const std::string& name, double value, const std::string& where);
  // At most `lines` lines read from files (jumps and includes count; -1: no limit,
  // as in LAMMPS), for a caller that must end whatever the script (the fuzzer).
  void limit_lines(long lines) { line_budget_ = lines; }

  // The language's own commands.
  static const std::set<std::string>& language_commands();
  // Every command a script (and the files it includes by name) can reach, its
  // `if` branches too, checked against the language's and `known` before
  // anything runs: InputError at the first other one, with file and line.
  static void check_commands(const std::filesystem::path& script, const std::set<std::string>& known);

 private:
  static constexpr std::size_t kMaxNestedFiles = 16;
  static void check_file(const std::filesystem::path& script, const std::set<std::string>& known,
                         std::set<std::string>& checked);
  std::string nesting_error(const Command& command) const;
  double evaluate(const std::string& formula, const Command& where) const;
  std::string substitute(const std::string& text, const Command& where, bool echo = false) const;
  std::string value_of(const std::string& name, const Command& where) const;
  void run_command(const Command& command);
  void define_variable(const Command& command);
  void next_variables(const Command& command);
  void if_command(const Command& command);
  void print_command(const Command& command);
  void log_command(const Command& command);
  void partition_command(const Command& command);
  void echo_line(const std::string& text) const;

  std::unique_ptr<ScriptOutput> own_output_;  // the screen-only constructor's
  ScriptOutput& output_;
  bool echo_screen_ = false, echo_log_ = true;
  Handler handler_;
  ThermoKeyword thermo_;
  std::map<std::string, Variable> variables_;
  std::set<std::string> command_line_variables_;
  long line_budget_ = -1, lines_run_ = 0;
  int partition_ = 0, partitions_ = 1;
  bool skip_next_jump_ = false;             // a `next` ran out of values
  std::string jump_label_, jump_file_;      // a `jump` in progress: skip to this label
  std::vector<std::string> include_stack_;  // the files being read, outermost first (nesting_error)
};

}  // namespace kdem::lammps
