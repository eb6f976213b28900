#include "kdem/io.hpp"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <numeric>
#include <sstream>
#include <unordered_map>

#include "kdem/durable.hpp"
#include "kdem/errors.hpp"
#include "kdem/memory.hpp"
#include "kdem/snapshot.hpp"  // format_dump_frame

namespace kdem {

namespace {
// LAMMPS' MY_PI (io links no module: kdem::kPi of kdem/types.hpp is the scene's).
constexpr double kPi = 3.14159265358979323846;

std::string trim_comment(const std::string& line) {
  std::string s = line.substr(0, line.find('#'));
  const auto b = s.find_first_not_of(" \t\r");
  if (b == std::string::npos) return "";
  const auto e = s.find_last_not_of(" \t\r");
  return s.substr(b, e - b + 1);
}

bool starts_with_word(const std::string& s, const char* word) { return s.rfind(word, 0) == 0; }
}  // namespace

void HostParticles::push(std::int64_t id_, int type_, double diameter, double density,
                         std::array<double, 3> pos) {
  id.push_back(id_);
  type.push_back(type_);
  radius.push_back(0.5 * diameter);
  mass.push_back(sphere_mass(diameter, density));  // kdem's spheres weigh what lmp's do
  x.push_back(pos);
  v.push_back({0, 0, 0});
  omega.push_back({0, 0, 0});
}

namespace {

// One pass over a LAMMPS data file; every error names path:line.
class DataFileReader {
 public:
  explicit DataFileReader(const std::string& path) : path_(path) {
    // A device (/dev/zero) or a pipe would be read forever: regular files only.
    std::error_code ec;
    if (!std::filesystem::is_regular_file(path, ec))
      throw InputError("data file '" + path +
                       "' is not a regular file (a data file, not a folder or a device)");
    in_.open(path);
    if (!in_) throw InputError("cannot open data file '" + path + "'");
  }

  HostParticles read() {
    HostParticles p;
    std::getline(in_, line_);  // first line is a title, always skipped
    ++lineno_;
    std::string pending = read_header(p);  // the first section keyword
    bool have_atoms = false;
    while (!pending.empty()) {
      const std::string section = pending;
      const bool atoms = starts_with_word(section, "Atoms");
      if (!atoms && !starts_with_word(section, "Velocities"))
        fail("section '" + section +
             "' is not supported (kdem reads Atoms and Velocities of atom_style sphere)");
      if (atoms) check_atom_style();
      long long rows = 0;
      pending = read_rows(p, atoms, rows);
      if (atoms) {
        if (rows != natoms_)
          fail("Atoms section has " + std::to_string(rows) + " rows but the header says " +
               std::to_string(natoms_) + " atoms");
        have_atoms = true;
      }
    }
    if (!have_atoms && natoms_ > 0) fail("no Atoms section");
    return p;
  }

 private:
  [[noreturn]] void fail(const std::string& why) const {
    throw InputError(path_ + ":" + std::to_string(lineno_) + ": " + why);
  }

  // The header's atom count and box; returns the first section keyword.
  std::string read_header(HostParticles& p) {
    bool box[3] = {false, false, false};
    std::string pending;
    while (std::getline(in_, line_)) {
      ++lineno_;
      const std::string s = trim_comment(line_);
      if (s.empty()) continue;
      std::istringstream is(s);
      if (s.find("atom types") != std::string::npos) continue;
      if (s.find("xlo xhi") != std::string::npos || s.find("ylo yhi") != std::string::npos ||
          s.find("zlo zhi") != std::string::npos) {
        const int d = s.find("xlo") != std::string::npos ? 0 : s.find("ylo") != std::string::npos ? 1 : 2;
        if (!(is >> p.box_lo[d] >> p.box_hi[d])) fail("bad box bounds line");
        box[d] = true;
        continue;
      }
      if (s.find(" atoms") != std::string::npos && std::isdigit(static_cast<unsigned char>(s[0]))) {
        if (!(is >> natoms_) || natoms_ < 0) fail("bad atom count");
        check_memory_for(static_cast<double>(natoms_), host_available_bytes(),
                         path_ + ":" + std::to_string(lineno_) + ": '" + s + "'",
                         "this machine's free memory");
        continue;
      }
      if (std::isdigit(static_cast<unsigned char>(s[0])) || s[0] == '-' || s[0] == '.') {
        // other counts (bonds, xy xz yz tilt ...) are not used by sphere scenes
        if (s.find("xy xz yz") != std::string::npos) fail("triclinic boxes are not supported");
        continue;
      }
      pending = s;
      break;
    }
    if (natoms_ < 0) fail("header has no 'N atoms' line");
    for (int d = 0; d < 3; ++d)
      if (!box[d]) fail(std::string("header has no ") + "xyz"[d] + "lo " + "xyz"[d] + "hi line");
    return pending;
  }

  // "Atoms # style": kdem reads atom_style sphere only.
  void check_atom_style() const {
    if (line_.find('#') == std::string::npos) return;
    const std::string style = trim_comment(line_.substr(line_.find('#') + 1));
    if (!style.empty() && style != "sphere")
      fail("Atoms section is for atom_style '" + style + "'; kdem reads atom_style sphere");
  }

  // The rows of one section up to the next keyword (returned; empty at the end).
  std::string read_rows(HostParticles& p, bool atoms, long long& rows) {
    while (std::getline(in_, line_)) {
      ++lineno_;
      const std::string s = trim_comment(line_);
      if (s.empty()) continue;
      if (std::isalpha(static_cast<unsigned char>(s[0]))) return s;
      std::istringstream is(s);
      if (atoms)
        read_atom(is, p);
      else
        read_velocity(is, p);
      ++rows;
    }
    return {};
  }

  // A number field as strtod reads it (nan and inf included, so that the checks
  // below can say what is wrong with them); false if the field is not a number.
  static bool parse_number(const std::string& field, double& v) {
    char* end = nullptr;
    v = std::strtod(field.c_str(), &end);
    return !field.empty() && end == field.c_str() + field.size();
  }

  void read_atom(std::istringstream& is, HostParticles& p) {
    std::int64_t id;
    int type;
    std::string fields[5];
    double diameter = 0, density = 0;
    std::array<double, 3> pos{};
    bool ok =
        static_cast<bool>(is >> id >> type >> fields[0] >> fields[1] >> fields[2] >> fields[3] >> fields[4]);
    ok = ok && parse_number(fields[0], diameter) && parse_number(fields[1], density);
    for (int c = 0; c < 3; ++c) ok = ok && parse_number(fields[2 + c], pos[c]);
    if (!ok) fail("Atoms row needs: id type diameter density x y z (integers, then numbers)");
    if (id <= 0 || id >= (std::int64_t(1) << 31)) fail("atom id must be in 1..2^31-1");
    if (type <= 0) fail("atom type must be positive");
    if (!(diameter > 0) || !std::isfinite(diameter))
      fail("diameter must be > 0 (kdem simulates finite spheres)");
    if (!(density > 0) || !std::isfinite(density)) fail("density must be > 0");
    for (double c : pos)
      if (!std::isfinite(c)) fail("position is not finite");
    // As LAMMPS' read_data, which loses such atoms and stops: a centre outside
    // the header's box is a mistake in the file (and a far one would make the
    // neighbour grid crawl).
    for (int d = 0; d < 3; ++d)
      if (pos[d] < p.box_lo[d] || pos[d] > p.box_hi[d])
        fail("atom id " + std::to_string(id) + " has " + "xyz"[d] + " = " + format_g(pos[d], 17) +
             ", outside the box's " + "xyz"[d] + "lo " + "xyz"[d] + "hi = " + format_g(p.box_lo[d], 17) +
             " " + format_g(p.box_hi[d], 17) + " (header): fix its coordinates or widen the box");
    if (index_.count(id)) fail("duplicate atom id " + std::to_string(id));
    index_[id] = p.size();
    p.push(id, type, diameter, density, pos);
  }

  void read_velocity(std::istringstream& is, HostParticles& p) {
    std::int64_t id;
    std::array<double, 3> v, w;
    if (!(is >> id >> v[0] >> v[1] >> v[2] >> w[0] >> w[1] >> w[2]))
      fail("Velocities row needs: id vx vy vz wx wy wz");
    auto it = index_.find(id);
    if (it == index_.end()) fail("Velocities row for unknown atom id " + std::to_string(id));
    p.v[it->second] = v;
    p.omega[it->second] = w;
  }

  std::ifstream in_;
  std::string path_, line_;  // line_: the line last read (for the Atoms style comment)
  int lineno_ = 0;
  long long natoms_ = -1;
  std::unordered_map<std::int64_t, std::size_t> index_;
};

}  // namespace

HostParticles read_lammps_data(const std::string& path) { return DataFileReader(path).read(); }

double sphere_mass(double diameter, double density) {
  const double r = 0.5 * diameter;
  return density * (4.0 * kPi / 3.0 * r * r * r);
}

std::string format_g(double v, int digits) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*g", digits, v);
  return buf;
}

std::string read_text_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

void write_file_atomic(const std::string& path, const std::string& text) {
  const std::string tmp = path + ".tmp";
  std::FILE* out = std::fopen(tmp.c_str(), "wb");
  if (!out) throw_output_error(tmp, "creating", errno);
  const bool written = std::fwrite(text.data(), 1, text.size(), out) == text.size() && std::fflush(out) == 0;
  const int err = errno;
  std::fclose(out);
  if (!written) {
    std::remove(tmp.c_str());
    throw_output_error(path, "writing", err);
  }
  publish_file(tmp, path);
}

void write_lammps_data(const std::string& path, const HostParticles& p) {
  std::ostringstream os;
  os.precision(17);
  int ntypes = 0;
  for (int t : p.type) ntypes = std::max(ntypes, t);
  os << "kdem data file (atom_style sphere)\n\n"
     << p.size() << " atoms\n"
     << std::max(ntypes, 1) << " atom types\n\n";
  // The box widened to every centre, as LAMMPS' shrink-wrapped boundaries do: a
  // sphere that left the box still reads back (read_lammps_data refuses atoms
  // outside the header's box).
  std::array<double, 3> lo = p.box_lo, hi = p.box_hi;
  for (const auto& x : p.x)
    for (int d = 0; d < 3; ++d) {
      lo[d] = std::min(lo[d], x[d]);
      hi[d] = std::max(hi[d], x[d]);
    }
  const char* names[3] = {"xlo xhi", "ylo yhi", "zlo zhi"};
  for (int d = 0; d < 3; ++d) os << lo[d] << " " << hi[d] << " " << names[d] << "\n";
  os << "\nAtoms # sphere\n\n";
  // Rows sorted by id: the file does not depend on the engine's memory order.
  std::vector<std::size_t> order(p.size());
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(),
                   [&](std::size_t a, std::size_t b) { return p.id[a] < p.id[b]; });
  for (std::size_t i : order) {
    const double r = p.radius[i], d = 2 * r;
    const double density = p.mass[i] / (4.0 * kPi / 3.0 * r * r * r);  // as LAMMPS' write_data
    os << p.id[i] << " " << p.type[i] << " " << d << " " << density << " " << p.x[i][0] << " " << p.x[i][1]
       << " " << p.x[i][2] << "\n";
  }
  os << "\nVelocities\n\n";
  for (std::size_t i : order)
    os << p.id[i] << " " << p.v[i][0] << " " << p.v[i][1] << " " << p.v[i][2] << " " << p.omega[i][0] << " "
       << p.omega[i][1] << " " << p.omega[i][2] << "\n";
  write_file_atomic(path, os.str());
}

DumpWriter::~DumpWriter() { close(); }

void DumpWriter::open(const std::string& path) {
  close();
  file_ = std::fopen(path.c_str(), "w");
  if (!file_) throw_output_error(path, "creating the dump file", errno);
  path_ = path;
}

void DumpWriter::open_at(const std::string& path, std::int64_t length) {
  close();
  std::error_code ec;
  const auto size = std::filesystem::file_size(path, ec);
  if (ec || static_cast<std::int64_t>(size) < length)
    throw OutputError(path + ": the dump is shorter than at the checkpoint (" + std::to_string(length) +
                      " bytes" + (ec ? "; " + ec.message() : "") +
                      "): it was changed since, so it cannot go on");
  std::filesystem::resize_file(path, static_cast<std::uintmax_t>(length), ec);
  if (ec) throw OutputError(path + ": cannot cut the dump back to its checkpoint: " + ec.message());
  file_ = std::fopen(path.c_str(), "a");
  if (!file_) throw_output_error(path, "opening the dump file to append", errno);
  path_ = path;
}

std::int64_t DumpWriter::length() const { return file_ ? static_cast<std::int64_t>(std::ftell(file_)) : 0; }

void DumpWriter::close() {
  if (file_) std::fclose(file_);
  file_ = nullptr;
}

void DumpWriter::write_frame(std::int64_t step, const HostParticles& p) {
  if (file_) write_text(format_dump_frame(step, p));
}

void DumpWriter::write_text(const std::string& frame) {
  if (!file_) return;
  if (std::fwrite(frame.data(), 1, frame.size(), file_) != frame.size() || std::fflush(file_) != 0)
    throw_output_error(path_, "appending a frame to the dump file", errno);
}

}  // namespace kdem
