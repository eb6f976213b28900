// The hopper study run: build, fill, settle, drain, measure (docs/hopper.md).
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <utility>
#include <vector>

#include "kdem/io.hpp"
#include "kdem/scene.hpp"

namespace kdem {

struct HopperBuild {
  HostParticles particles;  // frozen base (type 2) first, then the fill (type 1)
  int base_count = 0;
  int inserted = 0;  // fill spheres before overlap deletion
};

// Frozen base with a centred opening of clear width `opening`, and the random
// fill with sequential overlap deletion (reproducible from seed).
HopperBuild build_hopper(const HopperConfig& h, std::uint64_t seed);
// The frozen base spheres of the hopper (its opening cut out), without a fill.
int hopper_base_count(const HopperConfig& h);
// The same fill without the base (ids 1..kept, base_count 0): the pile of
// hopper.settle_base = false, whose base is put in when the drain starts.
HopperBuild build_pile(const HopperConfig& h, std::uint64_t seed);

// Why the settled pile at `path` (OUT/settled.h5 of a settle_only run) cannot
// drain in this scene: unreadable, not a pile, or settled with another value of
// a key the pile depends on (the geometry, fill, friction, settle rule, seed,
// dt, contact law and gravity; not the opening, drain or measurement keys).
// Empty when it can.
// `sealed_before`: the caller has checked the file's seal since it last changed
// (a study's record of it), so only its keys are read, not the whole file.
std::string pile_mismatch(const Scene& scene, const std::string& path, bool sealed_before = false);
// The keys and values of the scene that a pile settled in it records (and
// pile_mismatch compares), as "hopper.mu_wall" = 0.3.
std::vector<std::pair<std::string, double>> pile_key_values(const Scene& scene);

// Whether OUT holds a checkpoint of any generation (sound or not), and removing
// them all (a finished run, or a run started afresh).
bool has_checkpoint(const std::string& out_dir);
void remove_checkpoints(const std::string& out_dir);
// Why no checkpoint of OUT can be resumed from (empty when one can).
std::string checkpoint_problem(const std::string& out_dir);

// Runs a hopper scene (fresh, or continuing from OUT's latest sound checkpoint
// when resume is true). Writes OUT/run.h5 and OUT/summary.json.
// Returns the process exit code (0 done, 130 interrupted with a checkpoint).
int run_hopper(const Scene& scene, bool resume);

// The timestep a hopper run of this scene uses (after the scene's timestep
// policy): scenes with equal dt (and neighbour skin) can share a batch.
double hopper_timestep(const Scene& scene);

struct BatchStats {
  int replicas = 0;
  std::int64_t steps = 0;        // engine steps until the last replica finished
  std::int64_t list_builds = 0;  // the batch's (shared) neighbour list builds
  double particle_steps = 0;     // sum over steps of the particles in the engine
  double wall_seconds = 0;
};

// Runs the hopper scenes together as replicas of one engine (docs/ensembles.md):
// each fills (OUT/initial.data), settles, drains and ends on its own protocol,
// and as soon as it is done writes OUT/run.h5 and OUT/summary.json exactly as
// run_hopper(scene, false) would (datasets bit-identical; the summary's timing,
// list-build and memory figures are the batch's), then leaves the engine and
// `finished(k)` is called with its index. All scenes must have the same dt and
// neighbour skin (InputError otherwise). No checkpoints: returns 130 on
// SIGINT/SIGTERM with the unfinished replicas' outputs unwritten, 0 when all are
// done; a SimulationError of any replica stops the whole batch (it propagates).
int run_hopper_batch(const std::vector<Scene>& scenes, BatchStats* stats = nullptr,
                     const std::function<void(std::size_t)>& finished = {});

// Whether SIGINT or SIGTERM has come since the process's first hopper run
// installed its handlers (they stay for the process): a caller that runs many
// (kdem study, kdem accuracy) asks before starting the next.
bool stop_requested();

// Throughput of this build (backend, threads or GPU) on a dense pile of the
// scene's hopper: `particles` spheres on a triangular lattice (spacing 0.9995 d,
// slightly touching) above the base with the settle walls, `steps` timed steps
// after a short warm-up (docs/study.md, "Cost plan").
struct HopperCalibration {
  int particles = 0;                     // mobile + base
  std::int64_t steps = 0;                // of the fastest repeat
  double seconds = 0;                    // ... and its time
  double particle_steps_per_second = 0;  // the fastest repeat's
  std::vector<double> repeat_rates;      // every repeat's
};
// After 20 steps of warm-up, `steps` steps that size the repeats (each at least
// min_seconds long), then `repeats` repeats; the fastest is kept (repeats 0:
// the `steps` alone).
HopperCalibration calibrate_hopper(const Scene& scene, int particles, int steps, int repeats = 0,
                                   double min_seconds = 0.0);

// The scene of the run whose checkpoint is in out_dir (its text, path and
// overrides are stored in the checkpoint), with output.dir = out_dir.
Scene scene_from_checkpoint(const std::string& out_dir);

}  // namespace kdem
