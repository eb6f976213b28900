// Helpers shared by the test files: scratch folders, running the kdem binary and
// LAMMPS, reading LAMMPS text dumps.
#pragma once

#include <gtest/gtest.h>

#include <array>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "kdem/io.hpp"
#include "test_config.hpp"  // generated: KDEM_BINARY, KDEM_LMP, KDEM_BACKEND_STATE_DIR

namespace kdem_test {

namespace fs = std::filesystem;

// A fresh folder under the system temp folder (kdem-tests/), named after the running test.
inline fs::path scratch_dir() {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  std::string name = std::string(info->test_suite_name()) + "." + info->name();
  for (char& c : name)
    if (c == '/') c = '_';
  fs::path dir = fs::temp_directory_path() / "kdem-tests" / name;
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

inline void write_text(const fs::path& path, const std::string& text) {
  std::ofstream out(path);
  out << text;
}

inline std::string read_text(const fs::path& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

struct CommandResult {
  int exit_code;
  std::string output;  // stdout and stderr together
};

// Runs a shell command in `dir`, capturing its output.
inline CommandResult run_command(const std::string& command, const fs::path& dir) {
  const fs::path log = dir / "command.log";
  const std::string full = "cd '" + dir.string() + "' && ( " + command + " ) > '" + log.string() + "' 2>&1";
  const int status = std::system(full.c_str());
  CommandResult r;
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : 128;
  r.output = read_text(log);
  return r;
}

// `kdem run scene` with OMP_NUM_THREADS=threads (and extra arguments).
inline CommandResult run_kdem(const fs::path& dir, const std::string& args, int threads = 2) {
  return run_command("OMP_NUM_THREADS=" + std::to_string(threads) + " '" KDEM_BINARY "' " + args, dir);
}

// The head of a LAMMPS script of two simulations, `clear` between them: six
// spheres on a floor of friction ${mu} (0.02, then 0.9), pushed sideways; the
// caller adds its outputs, runs, then `next mu` and `jump SELF simulation`.
inline const std::string kTwoSimulations = R"LMP(variable mu index 0.02 0.9
label simulation
clear
units lj
atom_style sphere
boundary f f f
comm_modify vel yes
region box block 0 6.05 -2 10 0 1.2 units box
create_box 1 box
variable k loop 6
label atoms
create_atoms 1 single $(0.5+(v_k-1)*1.002) 0.52 0.6 units box
next k
jump SELF atoms
pair_style gran/hertz/history 200000 NULL 2000 NULL 0.5 0
pair_coeff * *
timestep 0.0001
fix integ all nve/sphere
fix grav all gravity 1 vector 0.3 -1 0
fix faces all wall/gran hertz/history 200000 NULL 2000 NULL 0.3 0 zplane 0 1.2
fix floor all wall/gran hertz/history 200000 NULL 2000 NULL ${mu} 0 yplane 0 NULL
)LMP";

// The lines of `text` that start with "> " (the LAMMPS test scripts mark what
// they print so).
inline std::vector<std::string> marked_lines(const std::string& text) {
  std::vector<std::string> lines;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);)
    if (line.rfind("> ", 0) == 0) lines.push_back(line);
  return lines;
}

inline bool have_lammps() { return std::string(KDEM_LMP).size() > 0 && fs::exists(KDEM_LMP); }

// `lmp -in input` (serial) or with `mpirun -np ranks`.
inline CommandResult run_lammps(const fs::path& dir, const std::string& input, int ranks = 1) {
  std::string cmd =
      ranks > 1 ? "mpirun --allow-run-as-root --oversubscribe -np " + std::to_string(ranks) + " " : "";
  cmd += std::string("'") + KDEM_LMP + "' -in " + input + " -log none -screen none";
  return run_command(cmd, dir);
}

// One dump frame: per id, the 9 columns x y z vx vy vz omegax omegay omegaz.
struct Frame {
  std::int64_t step = 0;
  std::map<std::int64_t, std::array<double, 9>> atoms;
  std::map<std::int64_t, int> type;
};

// Reads every frame of a LAMMPS text dump with columns
// id type x y z vx vy vz omegax omegay omegaz.
inline std::vector<Frame> read_dump(const fs::path& path) {
  std::ifstream in(path);
  std::vector<Frame> frames;
  std::string line;
  while (std::getline(in, line)) {
    if (line != "ITEM: TIMESTEP") continue;
    Frame f;
    std::getline(in, line);
    f.step = std::stoll(line);
    std::getline(in, line);  // ITEM: NUMBER OF ATOMS
    std::getline(in, line);
    const long n = std::stol(line);
    for (int k = 0; k < 4; ++k) std::getline(in, line);  // box
    std::getline(in, line);                              // ITEM: ATOMS ...
    for (long i = 0; i < n; ++i) {
      std::getline(in, line);
      std::istringstream is(line);
      std::int64_t id;
      int type;
      std::array<double, 9> v{};
      is >> id >> type;
      for (double& c : v) is >> c;
      f.atoms[id] = v;
      f.type[id] = type;
    }
    frames.push_back(std::move(f));
  }
  return frames;
}

// Largest |a - b| / max(scale, |b|) over all atoms and columns of two frames
// (columns 0-2 positions, 3-8 velocities and spins); -1 if the atom sets differ.
inline double max_relative_difference(const Frame& a, const Frame& b, double scale = 1.0) {
  if (a.atoms.size() != b.atoms.size()) return -1.0;
  double worst = 0.0;
  for (const auto& [id, va] : a.atoms) {
    auto it = b.atoms.find(id);
    if (it == b.atoms.end()) return -1.0;
    for (int c = 0; c < 9; ++c) {
      const double ref = std::max(scale, std::abs(it->second[c]));
      worst = std::max(worst, std::abs(va[c] - it->second[c]) / ref);
    }
  }
  return worst;
}

}  // namespace kdem_test
