// A scene: everything one `kdem run` needs, parsed from TOML with strict key checks.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "kdem/errors.hpp"
#include "kdem/types.hpp"

namespace kdem {

struct RunConfig {
  double dt = 1e-4;
  bool dt_auto = false;                     // run.dt = "auto": dt_fraction of the contact time
  double dt_fraction = 0.02;                // 1/50 of the Hertz contact time (the study's choice)
  double max_speed = 0.0;                   // expected largest impact speed; 0: estimated
  bool force_dt = false;                    // run a dt above the stable limit anyway
  bool specialize_kernels = true;           // kernels specialised to the scene (false: general ones)
  Precision precision = Precision::Double;  // run.precision: "double" or "mixed"
  double time = 0.0;                        // simulated duration (tau); > 0 sets steps = ceil(time / dt)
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
  // Particles whose centre leaves the data file's box [lo, hi) are removed at the
  // next list build (LAMMPS' lost atoms, thermo_modify lost ignore or warn).
  bool lost = false;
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
  std::string final_data;             // empty: none; else a LAMMPS data file of the end state
  std::int64_t checkpoint_every = 0;  // steps between checkpoints (0: only on signals)
  bool snapshots_h5 = false;          // also write HDF5+XDMF particle snapshots at dump_every
};

// A quasi-2D hopper built, filled, settled and drained by kdem itself
// (docs/hopper.md). Lengths in sphere diameters, y vertical, z the thin depth.
// The outlet in the frozen base: a slot across the whole depth (the quasi-2D
// hopper) or a circular orifice on the vertical axis x = width/2, z = depth/2
// (a 3D silo).
enum class Orifice { Slot, Circle };
inline const char* orifice_name(Orifice o) { return o == Orifice::Circle ? "circle" : "slot"; }

struct HopperConfig {
  Orifice orifice = Orifice::Slot;
  double width = 48.0;
  double height = 460.0;
  double depth = 1.2;
  double opening = 14.0;      // slot width a, or orifice diameter D
  std::int64_t fill = 45000;  // spheres inserted before overlap deletion
  double diameter = 1.0;
  double density = 1.9098593171027443;  // 6/pi: mass 1 for d = 1
  double mu_wall = 0.3;                 // front/back planes z = 0, depth
  double mu_side = 0.3;                 // side planes x = 0, width
  double band_height = 0.0;             // friction band above the base on front/back walls (0: none)
  double band_mu = 0.3;
  double base_spacing = 0.25;       // centre spacing of the frozen base spheres
  double settle_ke = 1e-12;         // mean kinetic energy per sphere that ends settling
  double settle_max_time = 1000.0;  // cap on settling (tau); reported if reached
  std::int64_t settle_check_every = 1000;
  // Settling also ends when the mean KE per sphere has made no new minimum for
  // this long (tau): the pile is as still as this contact law lets it get (0: off).
  double settle_window = 0.0;
  bool settle_quench = false;  // zero every velocity and spin when settling ends
  // false: the base spheres are put in only when the drain starts; the pile
  // settles on the temporary floor alone, so every opening can drain it
  // (OUT/settled.h5 is written at the end of settling).
  bool settle_base = true;
  bool settle_only = false;          // stop after settling (needs settle_base = false)
  std::string pile;                  // start the drain from this settled.h5 (no fill, no settle)
  double outlet_drop = 1.0;          // spheres below y = -outlet_drop leave
  double clog_time = 20.0;           // no sphere left for this long (tau): clogged
  double drain_max_time = 1e6;       // cap on draining (tau)
  double drain_stop_fraction = 0.0;  // stop once N/N0 falls below this (0: drain fully)
  // Stop once the flow rate's batch-means relative standard error is below this
  // and the steady window has lasted flow_rate_min_time (0: off).
  double flow_rate_rel_err = 0.0;
  double flow_rate_min_time = 20.0;     // tau
  std::int64_t flow_rate_batches = 10;  // batch means over this many equal batches
  std::int64_t sample_every = 1000;     // N(t) interval (steps)
  std::int64_t packing_every = 10000;   // packing-fraction samples (steps)
  std::int64_t field_every = 100;       // velocity / exit samples (steps)
  std::int64_t track_every = 1000;      // tracked positions for the Lagrangian centre line (steps; 0: off)
  double field_cell = 1.0;              // coarse-graining cell side (0.25 or 1)
  double field_height = 60.0;           // the lower hopper: 0 <= y < field_height
  double exit_bin = 0.25;
  std::int64_t exit_samples = 1000000;  // at most this many exit samples kept (x, h per sphere; 0: none)
  double steady_from = 0.85;            // steady window: fill fraction from ... (see docs)
  double steady_to = 0.25;              // ... down to
  double steady_after = 0.0;            // or from this long (tau) into the drain (0: off)
  std::int64_t stress_every = 1000;     // slab-stress samples (steps; 0: off)
  double stress_slab = 1.0;             // slab height of the stress profile
};

// SI conversion for reports in g/s (steel spheres of 2.5 mm by default).
struct PhysicalConfig {
  double diameter_m = 2.5e-3;
  double density_g_cm3 = 7.8;
  double g_m_s2 = 9.81;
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
  std::optional<HopperConfig> hopper;  // set: a hopper scene (no particles.data)
  PhysicalConfig physical;
  std::vector<std::string> overrides;  // the --set arguments, for checkpoints
  std::string text;                    // the scene file's text, for checkpoints
};

// Parses SCENE.toml, applying `section.key=value` overrides first. Throws
// InputError naming the offending key or file.
Scene load_scene(const std::string& path, const std::vector<std::string>& overrides);
// The same from text; `source` names it in messages and anchors relative paths.
Scene load_scene_text(const std::string& text, const std::string& source,
                      const std::vector<std::string>& overrides);

// s as a TOML basic string ("..." with quotes, backslashes and control characters
// escaped), for building `--set key=value` overrides from paths and names.
std::string toml_string(const std::string& s);

// The scene `kdem run` runs without arguments: a reduced hopper (docs/hopper.md).
extern const char* const kDefaultSceneToml;

}  // namespace kdem
