// Particle snapshots: LAMMPS text dump frames (OVITO) and HDF5 files with an XDMF
// index (ParaView).
#pragma once

#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include "kdem/io.hpp"

namespace kdem {

// Formats one LAMMPS dump frame (rows sorted by id, %.17g) and appends it whole.
std::string format_dump_frame(std::int64_t step, const HostParticles& p);
void append_dump_frame(std::FILE* file, std::int64_t step, const HostParticles& p);

// OUT/snapshots/step_<N>.h5 per snapshot plus OUT/snapshots.xdmf, a temporal
// collection rewritten (atomically) after each snapshot.
class SnapshotSeries {
 public:
  SnapshotSeries(std::filesystem::path out_dir, bool enabled);
  void resume(std::int64_t step);  // forget snapshots after `step` (a resumed run rewrites them)
  void write(std::int64_t step, double time, const HostParticles& p);

 private:
  struct Entry {
    std::int64_t step;
    double time;
    std::size_t particles;
  };
  std::filesystem::path out_;
  bool enabled_;
  std::vector<Entry> entries_;
  void write_index() const;
};

}  // namespace kdem
