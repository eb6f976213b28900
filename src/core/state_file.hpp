// An engine's state (EngineState) in an HDF5 file: the particles, their forces,
// flags and shear histories, and the step, so that a run continues from the file
// bit for bit. The hopper's checkpoints and piles and a LAMMPS script's
// checkpoints hold it.
#pragma once

#include "kdem/engine.hpp"
#include "kdem/h5.hpp"

namespace kdem {

// The state at the file's root (attributes step, list_builds, particles_removed)
// and under /state.
void write_engine_state(h5::File& file, const EngineState& state);
// The state write_engine_state wrote; std::runtime_error when its arrays
// disagree in length (the engine would index past a short one).
EngineState read_engine_state(const h5::File& file);

}  // namespace kdem
