// What every summary.json starts with, shared by `kdem run` on particles
// (src/core/run.cpp) and on hoppers (src/hopper/results.cpp). Private: nlohmann/json is not
// part of kdem's public headers.
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "kdem/engine.hpp"
#include "kdem/run.hpp"
#include "kdem/scene.hpp"

namespace kdem {

// Version, backend, threads, scene, kind, seed, dt.
nlohmann::json summary_header(const RuntimeInfo& info, const Scene& scene, const char* kind);

// summary.json's "features" object: the scene's feature set as the engine derived
// it (which kernel variants ran, what state is stored) and the diagnostics the run
// computes; of replica `replica` on a batch (its own, as its single run derives them).
nlohmann::json features_json(const Engine& engine, const std::vector<std::string>& diagnostics,
                             int replica = 0);

// summary.json's memory_bytes (the engine's device views at their capacities at
// the end of the run) and memory_bytes_per_particle (over the particles at set-up).
void add_memory_report(nlohmann::json& summary, const Engine& engine, int particles_at_setup);

}  // namespace kdem
