// The hopper study run: build, fill, settle, drain, measure (docs/hopper.md).
#pragma once

#include "kdem/io.hpp"
#include "kdem/scene.hpp"

#include <cstdint>
#include <string>

namespace kdem {

struct HopperBuild {
  HostParticles particles;  // frozen base (type 2) first, then the fill (type 1)
  int base_count = 0;
  int inserted = 0;         // fill spheres before overlap deletion
};

// Frozen base with a centred opening of clear width `opening`, and the random
// fill with sequential overlap deletion (reproducible from seed).
HopperBuild build_hopper(const HopperConfig& h, std::uint64_t seed);

// Runs a hopper scene (fresh, or continuing from OUT/checkpoint.h5 when
// resume is true). Writes OUT/run.h5 and OUT/summary.json.
// Returns the process exit code (0 done, 130 interrupted with a checkpoint).
int run_hopper(const Scene& scene, bool resume);

// The scene of the run whose checkpoint is in out_dir (its text, path and
// overrides are stored in the checkpoint), with output.dir = out_dir.
Scene scene_from_checkpoint(const std::string& out_dir);

}  // namespace kdem
