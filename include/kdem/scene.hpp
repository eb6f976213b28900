// A scene: everything one `kdem run` needs, parsed from TOML with strict key checks.
#pragma once

#include "kdem/types.hpp"

#include <array>
#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

namespace kdem {

// Bad user input: the message says what is wrong, where, and how to fix it.
class InputError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct RunConfig {
  double dt = 1e-4;
  std::int64_t steps = 0;
  std::uint64_t seed = 1;
  int thermo_every = 1000;  // log line interval (steps)
};

struct ParticlesConfig {
  std::string data;  // resolved absolute path of a LAMMPS data file
  std::vector<int> frozen_types;
};

struct OutletConfig {
  bool enabled = false;
  double below_y = 0.0;
};

struct NeighborConfig {
  double skin = 0.2;
  // Rebuild (and re-sort) the list at least every this many steps; 0 = only when
  // a particle moved more than skin/2. Forcing rebuilds is a testing aid.
  std::int64_t rebuild_every = 0;
};

struct SafetyConfig {
  // Stop when an overlap exceeds this fraction of the smaller radius.
  double max_overlap_fraction = 0.5;
};

struct OutputConfig {
  std::string dir = "out";
  std::string dump;  // empty: no dump
  std::int64_t dump_every = 1000;
  std::string final_data;  // empty: none; else a LAMMPS data file of the end state
};

struct Scene {
  std::string source;  // path of the scene file (for messages)
  RunConfig run;
  ParticlesConfig particles;
  ContactParams contact;
  std::array<double, 3> gravity{0.0, 0.0, 0.0};
  std::vector<WallParams> walls;
  OutletConfig outlet;
  NeighborConfig neighbor;
  SafetyConfig safety;
  OutputConfig output;
};

// Parses SCENE.toml, applying `section.key=value` overrides first. Throws
// InputError naming the offending key or file.
Scene load_scene(const std::string& path, const std::vector<std::string>& overrides);

}  // namespace kdem
