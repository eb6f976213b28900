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

// The file's name as a checkpoint records it.
static std::string key(const std::filesystem::path& path) {
  return std::filesystem::absolute(path).lexically_normal().string();
}

void ScriptOutput::open_log(const std::string& file, bool append) {
  close_log();
  if (dry_) return;
  const std::filesystem::path path = resolve(file);
  log_path_ = key(path);
  written_.insert(log_path_);
  if (replaying_) return;
  make_parent(path, "log");
  const bool fresh = append && fresh_since_checkpoint(path);
  log_.open(path, append && !fresh ? std::ios::app : std::ios::trunc);
  if (!log_) throw InputError("log " + path.string() + ": cannot open the file for writing");
}

void ScriptOutput::close_log() {
  if (log_.is_open()) log_.close();
  log_path_.clear();
}

void ScriptOutput::line(const std::string& text, bool to_screen, bool to_log) {
  if (replaying_) return;
  if (to_screen) *screen_ << text << "\n";
  // A log is read while the run goes on (tail -f), as LAMMPS flushes its own.
  if (to_log && log_.is_open()) log_ << text << std::endl;
}

void ScriptOutput::write_file_line(const std::string& file, const std::string& text, bool append) {
  if (dry_) return;
  const std::filesystem::path path = resolve(file);
  written_.insert(key(path));
  if (replaying_) return;
  make_parent(path, "print");
  const bool fresh = append && fresh_since_checkpoint(path);
  std::ofstream out(path, append && !fresh ? std::ios::app : std::ios::trunc);
  out << text << "\n";
  if (!out) throw InputError("print: cannot write " + path.string());
}

std::map<std::string, std::int64_t> ScriptOutput::file_lengths() {
  if (log_.is_open()) log_.flush();
  std::map<std::string, std::int64_t> lengths;
  for (const std::string& file : written_) {
    std::error_code ec;
    const auto size = std::filesystem::file_size(file, ec);
    if (!ec) lengths[file] = static_cast<std::int64_t>(size);
  }
  return lengths;
}

void ScriptOutput::resume(const std::map<std::string, std::int64_t>& lengths,
                          const std::vector<std::string>& present) {
  for (const auto& [file, length] : lengths) {
    std::error_code ec;
    const auto size = std::filesystem::file_size(file, ec);
    if (!ec && static_cast<std::int64_t>(size) > length) std::filesystem::resize_file(file, length, ec);
    if (ec) throw OutputError(file + ": cannot cut it back to its length at the checkpoint: " + ec.message());
  }
  for (const std::string& file : present) present_.insert(key(file));
  resumed_ = true;
  replaying_ = false;
  if (log_path_.empty()) return;
  log_.open(log_path_, std::ios::app);
  if (!log_) throw OutputError("log " + log_path_ + ": cannot open the file again to append");
}

// A file under the output folder that was not there at the checkpoint was made
// by the run stopped after it: the resumed run makes it again.
bool ScriptOutput::fresh_since_checkpoint(const std::filesystem::path& path) {
  if (!resumed_) return false;
  const std::string file = key(path);
  const std::string dir = key(files_dir_);
  if (file.rfind(dir + "/", 0) != 0 || present_.count(file) || restarted_.count(file)) return false;
  restarted_.insert(file);
  return true;
}

}  // namespace kdem::lammps
