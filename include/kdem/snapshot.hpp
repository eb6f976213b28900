// Particle snapshots: LAMMPS text dump frames (OVITO) and HDF5 files with an XDMF
// index (ParaView).
#pragma once

#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "kdem/io.hpp"

namespace kdem {

// A LAMMPS dump frame's header, as its dump_custom.cpp writes it: the step, the
// atom count, p's box in %-1.16e, then "ITEM: ATOMS " and the column names.
std::string dump_frame_header(std::int64_t step, std::size_t atoms, const HostParticles& box,
                              const std::string& columns);

// Formats one LAMMPS dump frame (rows sorted by id, %.17g; the box as LAMMPS' %-1.16e).
std::string format_dump_frame(std::int64_t step, const HostParticles& p);

// What a checkpoint records of a run's particle series, so that a resumed run can
// check that the files it appends to are still the ones it wrote.
struct SeriesRecord {
  std::int64_t dump_bytes = 0;  // the dump file's length and CRC-32
  std::uint32_t dump_crc = 0;
  std::vector<std::int64_t> snapshot_steps;  // each snapshot file's step and CRC-32
  std::vector<std::uint32_t> snapshot_crcs;
};

// A run's particle series: a LAMMPS text dump (OVITO), appended one whole frame
// at a time, and OUT/snapshots/step_<N>.h5 per snapshot (sealed files) with
// OUT/snapshots.xdmf (ParaView), an index rewritten atomically after each one.
class ParticleSeries {
 public:
  // `dump`: the dump file's path (empty: none); `snapshots_h5`: HDF5 snapshots on.
  ParticleSeries(std::filesystem::path out_dir, std::filesystem::path dump, bool snapshots_h5);
  bool enabled() const { return !dump_path_.empty() || snapshots_h5_; }
  // A fresh run: an empty dump file (snapshots are written as they come).
  void start();
  // A resumed run at `step`: checks that the dump and the snapshots are those
  // `record` describes (InputError naming the file that differs), cuts the dump to
  // its recorded length and removes the snapshots after `step`.
  void resume(const SeriesRecord& record, std::int64_t step);
  void write(std::int64_t step, double time, const HostParticles& p);
  const SeriesRecord& record() const { return record_; }
  void close();  // the dump file closed (it stays as written)

 private:
  std::filesystem::path out_, dump_path_;
  bool snapshots_h5_;
  std::unique_ptr<std::FILE, int (*)(std::FILE*)> dump_{nullptr, std::fclose};
  SeriesRecord record_;
  std::vector<double> snapshot_times_;
  std::vector<std::size_t> snapshot_particles_;
  void resume_dump(const SeriesRecord& record);
  void resume_snapshots(const SeriesRecord& record, std::int64_t step);
  void write_snapshot(std::int64_t step, double time, const HostParticles& p);
  void write_index() const;
};

}  // namespace kdem
