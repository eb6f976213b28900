// Where a script's text goes (ScriptOutput): the screen and LAMMPS' log file.
#include <system_error>

#include "kdem/errors.hpp"
#include "kdem/lammps_input.hpp"

namespace kdem::lammps {

ScriptOutput::ScriptOutput(std::ostream& screen, std::filesystem::path files_dir, bool dry)
    : screen_(&screen), files_dir_(std::move(files_dir)), dry_(dry) {}

std::filesystem::path ScriptOutput::resolve(const std::string& file) const {
  const std::filesystem::path path(file);
  return path.is_absolute() || files_dir_.empty() ? path : files_dir_ / path;
}

// The folder of a file the script writes, made if need be (it is the output folder
// unless the name has folders of its own).
static void make_parent(const std::filesystem::path& file, const std::string& what) {
  if (!file.has_parent_path()) return;
  std::error_code ec;
  std::filesystem::create_directories(file.parent_path(), ec);
  if (ec) throw InputError(what + " " + file.string() + ": cannot make its folder: " + ec.message());
}

void ScriptOutput::open_log(const std::string& file, bool append) {
  close_log();
  if (dry_) return;
  const std::filesystem::path path = resolve(file);
  make_parent(path, "log");
  log_.open(path, append ? std::ios::app : std::ios::trunc);
  if (!log_) throw InputError("log " + path.string() + ": cannot open the file for writing");
}

void ScriptOutput::close_log() {
  if (log_.is_open()) log_.close();
}

void ScriptOutput::line(const std::string& text, bool to_screen, bool to_log) {
  if (to_screen) *screen_ << text << "\n";
  // A log is read while the run goes on (tail -f), as LAMMPS flushes its own.
  if (to_log && log_.is_open()) log_ << text << std::endl;
}

void ScriptOutput::write_file_line(const std::string& file, const std::string& text, bool append) {
  if (dry_) return;
  const std::filesystem::path path = resolve(file);
  make_parent(path, "print");
  std::ofstream out(path, append ? std::ios::app : std::ios::trunc);
  out << text << "\n";
  if (!out) throw InputError("print: cannot write " + path.string());
}

}  // namespace kdem::lammps
