// `kdem run`: drives one scene from its file to its outputs.
#pragma once

#include <nlohmann/json.hpp>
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

// summary.json's "features" object: the scene's feature set as the engine derived
// it (which kernel variants ran, what state is stored) and the diagnostics the run
// computes; of replica `replica` on a batch (its own, as its single run derives them).
nlohmann::json features_json(const Engine& engine, const std::vector<std::string>& diagnostics,
                             int replica = 0);

// summary.json's memory_bytes (the engine's device views at their capacities at
// the end of the run) and memory_bytes_per_particle (over the particles at set-up).
void add_memory_report(nlohmann::json& summary, const Engine& engine, int particles_at_setup);

// Runs the scene; writes the dump (if asked) and OUT/summary.json. Throws
// InputError / SimulationError; on a SimulationError the frames already written
// stay, and summary.json records the failure.
void run_scene(const Scene& scene);

}  // namespace kdem
