// `kdem run`: drives one scene from its file to its outputs.
#pragma once

#include <string>
#include <vector>

#include "kdem/engine.hpp"
#include "kdem/runtime_info.hpp"
#include "kdem/scene.hpp"

namespace kdem {

// This build and process (Kokkos must be initialised).
RuntimeInfo runtime_info();
// What the binary was built for, without starting Kokkos (threads 0, device
// empty): `kdem version` on a machine where the backend cannot start.
RuntimeInfo build_info();

// Runs the scene; writes the dump (if asked) and OUT/summary.json. Throws
// InputError / SimulationError; on a SimulationError the frames already written
// stay, and summary.json records the failure.
void run_scene(const Scene& scene);

}  // namespace kdem
