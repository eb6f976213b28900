// `kdem run`: drives one scene from its file to its outputs.
#pragma once

#include <string>
#include <vector>

#include "kdem/engine.hpp"
#include "kdem/scene.hpp"

namespace kdem {

struct RuntimeInfo {
  std::string kdem_version;
  std::string backend;
  std::string kokkos_version;
  int threads = 1;
};

RuntimeInfo runtime_info();

// Runs the scene; writes the dump (if asked) and OUT/summary.json. Throws
// InputError / SimulationError; on a SimulationError the frames already written
// stay, and summary.json records the failure.
void run_scene(const Scene& scene);

}  // namespace kdem
