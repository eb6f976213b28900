// Host-side particle data and LAMMPS-compatible file formats (data files, text dumps).
#pragma once

#include <array>
#include <cstdint>
#include <cstdio>
#include <string>
#include <vector>

namespace kdem {

// Particles on the host, one entry per sphere, in file order.
struct HostParticles {
  std::vector<std::int64_t> id;
  std::vector<int> type;
  std::vector<double> radius, mass;
  std::vector<std::array<double, 3>> x, v, omega;
  std::array<double, 3> box_lo{0, 0, 0}, box_hi{0, 0, 0};
  std::size_t size() const { return id.size(); }
  void push(std::int64_t id_, int type_, double diameter, double density, std::array<double, 3> pos);
};

// Each particle's force and torque after the last step (LAMMPS' f and torque
// after every fix's post_force), row for row as a snapshot of the same state.
struct HostForces {
  std::vector<std::array<double, 3>> force, torque;
};

// Reads a LAMMPS data file written for atom_style sphere: header counts and box,
// "Atoms" rows `id type diameter density x y z [extra columns ignored]` and optional
// "Velocities" rows `id vx vy vz wx wy wz`. Throws InputError with file:line.
HostParticles read_lammps_data(const std::string& path);

// Writes the same format (atom_style sphere), atomically (temporary file + rename).
void write_lammps_data(const std::string& path, const HostParticles& p);

// LAMMPS text dump (`ITEM: ATOMS id type x y z vx vy vz omegax omegay omegaz`), rows
// sorted by id, 17 significant digits. Each frame is written whole and flushed, so
// a run that stops keeps every complete frame.
class DumpWriter {
 public:
  DumpWriter() = default;
  DumpWriter(const DumpWriter&) = delete;
  DumpWriter& operator=(const DumpWriter&) = delete;
  ~DumpWriter();
  void open(const std::string& path);
  // A resumed run's dump: the file cut back to `length` bytes (the frames a
  // checkpoint saw), the next frame appended after them.
  void open_at(const std::string& path, std::int64_t length);
  bool is_open() const { return file_ != nullptr; }
  const std::string& path() const { return path_; }
  std::int64_t length() const;  // the bytes written so far (frames are flushed whole)
  void write_frame(std::int64_t step, const HostParticles& p);
  // A frame formatted by the caller (LAMMPS' dump custom of a script), appended whole.
  void write_text(const std::string& frame);
  void close();

 private:
  std::FILE* file_ = nullptr;
  std::string path_;
};

// LAMMPS' atom_style sphere mass, to the bit (atom_vec_sphere.cpp: the density
// times 4 pi / 3 r^3, in that order).
double sphere_mass(double diameter, double density);

// v with `digits` significant digits, as printf's %.*g writes it.
std::string format_g(double v, int digits = 6);

// Writes `text` to `path` through a temporary file and a rename, so readers never
// see a half-written file.
void write_file_atomic(const std::string& path, const std::string& text);

// The whole file as text; "" when it cannot be read (the caller's parser then
// says what is missing).
std::string read_text_file(const std::string& path);

}  // namespace kdem
