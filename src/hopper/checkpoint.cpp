// Checkpoints (OUT/checkpoint.h5 and the generation before it: scene, engine
// state, progress, accumulators, series record) and settled piles (OUT/settled.h5
// of settle_only runs, drained with hopper.pile): sealed HDF5 files (h5.hpp),
// written to a temporary name and renamed, checked before they are read.
#include <sys/stat.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <map>
#include <string>

#include "core/state_file.hpp"
#include "hopper/detail.hpp"
#include "kdem/durable.hpp"
#include "kdem/h5.hpp"

namespace fs = std::filesystem;

namespace kdem {
namespace hopper_detail {

namespace {

// --- checkpoints -------------------------------------------------------------

constexpr const char* kCheckpointKind = "kdem hopper checkpoint";  // the file's /kind
// 2: sealed, with the series record; 3: with the exit samples; 4: with the exit
// speeds and the packing box above the base. A format-2 or -3 checkpoint of a run
// still settling has no drain measurements to lose, so it is read.
constexpr std::int64_t kCheckpointFormat = 4;
constexpr std::int64_t kOldestSettleFormat = 2;
// The generations, newest name first: the last, one being made the last (a kill
// between two renames leaves it), the one before.
const char* const kGenerations[] = {"checkpoint.h5", "checkpoint.new.h5", "checkpoint.prev.h5"};

const char* kAccNames[] = {"exit_count",     "exit_h",       "field_count", "field_vx",
                           "field_vy",       "centre_count", "centre_vy",   "stress_contact",
                           "stress_kinetic", "stress_mass",  "exit_speed",  "centre_lag_count",
                           "centre_lag_ay"};
constexpr std::size_t kAccNamesBeforeFormat4 = 10;  // the rest came with format 4

// The scene a state belongs to: its text, path and --set overrides.
void write_scene_record(h5::File& f, const Scene& scene) {
  f.attr("/", "scene", scene.source);
  f.attr("/", "scene_text", scene.text);
  std::string overrides;
  for (const auto& o : scene.overrides) overrides += o + "\n";
  f.attr("/", "overrides", overrides);
}

// What the settle phase leaves behind (in checkpoints and piles).
void write_settle_progress(h5::File& f, const HopperProgress& hp) {
  f.group("/progress");
  f.attr("/progress", "inserted", hp.inserted);
  f.attr("/progress", "settle_steps", hp.settle_steps);
  f.attr("/progress", "settle_reached", static_cast<std::int64_t>(hp.settle_reached));
  f.attr("/progress", "settle_ke", hp.settle_ke);
  f.attr("/progress", "settle_reason", hp.settle_reason.empty() ? std::string("-") : hp.settle_reason);
  f.attr("/progress", "settle_min_ke", hp.settle_min_ke);
  f.attr("/progress", "settle_min_step", hp.settle_min_step);
  f.write("/progress/settle_t", hp.settle_t);
  f.write("/progress/settle_ke", hp.settle_ke_series);
}

void read_settle_progress(const h5::File& f, HopperProgress& hp) {
  hp.inserted = f.attr_int("/progress", "inserted");
  hp.settle_steps = f.attr_int("/progress", "settle_steps");
  hp.settle_reached = f.attr_int("/progress", "settle_reached") != 0;
  hp.settle_ke = f.attr_double("/progress", "settle_ke");
  hp.settle_reason = f.attr_string("/progress", "settle_reason");
  if (hp.settle_reason == "-") hp.settle_reason.clear();
  hp.settle_min_ke = f.attr_double("/progress", "settle_min_ke");
  hp.settle_min_step = f.attr_int("/progress", "settle_min_step");
  hp.settle_t = f.read_double("/progress/settle_t");
  hp.settle_ke_series = f.read_double("/progress/settle_ke");
}

// --- piles (hopper.settle_base = false) ---------------------------------------

// The scene keys a settled pile depends on: it drains only in a scene that agrees
// on every one (the opening, the drain and the measurements may differ).
std::vector<std::pair<std::string, double>> pile_keys(const Scene& s) {
  const HopperConfig& h = *s.hopper;
  return {{"hopper.width", h.width},
          {"hopper.height", h.height},
          {"hopper.depth", h.depth},
          {"hopper.fill", static_cast<double>(h.fill)},
          {"hopper.diameter", h.diameter},
          {"hopper.density", h.density},
          {"hopper.mu_wall", h.mu_wall},
          {"hopper.mu_side", h.mu_side},
          {"hopper.band_height", h.band_height},
          {"hopper.band_mu", h.band_mu},
          {"hopper.settle_ke", h.settle_ke},
          {"hopper.settle_max_time", h.settle_max_time},
          {"hopper.settle_check_every", static_cast<double>(h.settle_check_every)},
          {"hopper.settle_window", h.settle_window},
          {"run.seed", static_cast<double>(s.run.seed)},
          {"run.dt", s.run.dt},
          {"contact.kn", s.contact.kn},
          {"contact.kt", s.contact.kt},
          {"contact.gamma_n", s.contact.gamma_n},
          {"contact.gamma_t", s.contact.gamma_t},
          {"contact.mu", s.contact.mu},
          {"gravity.x", s.gravity[0]},
          {"gravity.y", s.gravity[1]},
          {"gravity.z", s.gravity[2]}};
}

// The first pile key on which the pile file at `path` and the scene differ,
// written "key = pile value, this scene has value"; empty when they agree.
std::string pile_key_mismatch(const h5::File& f, const Scene& scene) {
  for (const auto& [key, v] : pile_keys(scene)) {
    const double pile_value = f.attr_double("/pile", key);
    if (pile_value != v)
      return key + " = " + std::to_string(pile_value) + ", this scene has " + std::to_string(v);
  }
  return {};
}

void write_series_record(h5::File& f, const SeriesRecord& r) {
  f.group("/series");
  f.attr("/series", "dump_bytes", r.dump_bytes);
  f.attr("/series", "dump_crc", static_cast<std::int64_t>(r.dump_crc));
  f.write("/series/snapshot_steps", r.snapshot_steps);
  f.write("/series/snapshot_crcs", std::vector<std::int64_t>(r.snapshot_crcs.begin(), r.snapshot_crcs.end()));
}

SeriesRecord read_series_record(const h5::File& f) {
  SeriesRecord r;
  r.dump_bytes = f.attr_int("/series", "dump_bytes");
  r.dump_crc = static_cast<std::uint32_t>(f.attr_int("/series", "dump_crc"));
  r.snapshot_steps = f.read_int("/series/snapshot_steps");
  const auto crcs = f.read_int("/series/snapshot_crcs");
  if (crcs.size() != r.snapshot_steps.size())
    throw std::runtime_error("/series: steps and CRCs differ in length");
  for (std::int64_t c : crcs) r.snapshot_crcs.push_back(static_cast<std::uint32_t>(c));
  return r;
}

void write_progress(h5::File& f, const HopperProgress& hp) {
  write_settle_progress(f, hp);
  f.attr("/progress", "phase", static_cast<std::int64_t>(hp.phase));
  f.attr("/progress", "base_count", hp.base_count);
  f.attr("/progress", "drain_start", hp.drain_start);
  f.attr("/progress", "n0", hp.n0);
  f.attr("/progress", "last_removal", hp.last_removal);
  f.attr("/progress", "last_count", hp.last_count);
  f.attr("/progress", "flow_samples", hp.flow_samples);
  f.attr("/progress", "stress_samples", hp.stress_samples);
  f.write("/progress/stress_surface", hp.stress_surface);
  f.write("/progress/t", hp.t);
  f.write("/progress/n", hp.n);
  f.write("/progress/pack_t", hp.pack_t);
  f.write("/progress/pack_phi", hp.pack_phi);
  f.write("/progress/pack_phi_above", hp.pack_phi_above);
  f.attr("/progress", "track_samples", hp.track_samples);
  f.attr("/progress", "bulk_packing", hp.bulk_packing);
  f.write("/progress/track_x", hp.track_x, 3);
  f.write("/progress/track_y", hp.track_y, 3);
  if (!hp.track_z.empty()) f.write("/progress/track_z", hp.track_z, 3);  // the orifice's column
  f.write("/progress/track_stamp", hp.track_stamp, 3);
  f.write("/progress/exit_sample_x", hp.exit_sample_x);
  f.write("/progress/exit_sample_h", hp.exit_sample_h);
  f.attr("/progress", "exit_samples_dropped", hp.exit_samples_dropped);
}

// The step of a sound checkpoint generation (why it cannot be used otherwise).
std::int64_t generation_step_unmemoised(const fs::path& file, std::string& why) {
  const h5::SealCheck seal = h5::check_seal(file.string());
  if (!seal.ok) return why = seal.why, -1;
  try {
    h5::File f(file.string(), h5::File::Mode::Read);
    if (f.attr_string("/", "kind") != kCheckpointKind) return why = "it is not a kdem hopper checkpoint", -1;
    const std::int64_t format = f.attr_int("/", "format");
    const bool settling = f.attr_int("/progress", "phase") == static_cast<std::int64_t>(Phase::Settle);
    if (format >= kOldestSettleFormat && format < kCheckpointFormat && !settling)
      return why = "its format is " + std::to_string(format) +
                   " (an older kdem) and it was taken while draining, without the drain measurements "
                   "this kdem records (exit samples from 3, exit speeds and the packing box above the "
                   "base from 4): the run starts again",
             -1;
    if (format < kOldestSettleFormat || format > kCheckpointFormat)
      return why = "its format is " + std::to_string(format) + ", this kdem reads " +
                   std::to_string(kCheckpointFormat) + " (and 2 to 3 while settling)",
             -1;
    return f.attr_int("/", "step");
  } catch (const std::runtime_error& e) {
    return why = e.what(), -1;
  }
}

// A resume asks about the same generations several times (the study's
// resumable, the scene, the state, the damaged ones set aside): each file is
// read whole once per process while it stays the same file. A new checkpoint
// is another inode (written, then renamed), and any write changes its times.
struct GenerationVerdict {
  std::int64_t step;
  std::string why;
};
std::int64_t generation_step(const fs::path& file, std::string& why) {
  static std::map<std::string, GenerationVerdict> verdicts;
  struct stat sb {};
  if (::stat(file.c_str(), &sb) != 0) return generation_step_unmemoised(file, why);
  char key[160];
  std::snprintf(key, sizeof key, "%llu:%llu:%lld:%lld.%09ld:%lld.%09ld",
                static_cast<unsigned long long>(sb.st_dev), static_cast<unsigned long long>(sb.st_ino),
                static_cast<long long>(sb.st_size), static_cast<long long>(sb.st_mtim.tv_sec),
                sb.st_mtim.tv_nsec, static_cast<long long>(sb.st_ctim.tv_sec), sb.st_ctim.tv_nsec);
  const std::string id = file.string() + "\n" + key;
  auto it = verdicts.find(id);
  if (it == verdicts.end()) {
    GenerationVerdict v;
    v.step = generation_step_unmemoised(file, v.why);
    it = verdicts.emplace(id, v).first;
  }
  why = it->second.why;
  return it->second.step;
}

}  // namespace

void write_checkpoint(const fs::path& out, const Scene& scene, const Engine& engine, const HopperProgress& hp,
                      const Acc& acc, const StressAcc& stress, const SeriesRecord& series) {
  const fs::path next = out / "checkpoint.new.h5";
  h5::write_sealed(
      next.string(),
      [&](h5::File& f) {
        f.attr("/", "kind", std::string(kCheckpointKind));
        f.attr("/", "format", kCheckpointFormat);
        write_scene_record(f, scene);
        write_progress(f, hp);
        const auto views = acc_list(acc, stress);
        for (std::size_t k = 0; k < views.size(); ++k)
          f.write(std::string("/acc/") + kAccNames[k], to_host(views[k]));
        write_series_record(f, series);
        write_engine_state(f, engine.save_state());
      },
      /*sync_folder=*/false);
  // The last generation becomes the previous one, the new one the last; the
  // folder is flushed once, after the three renames.
  const fs::path last = out / "checkpoint.h5";
  if (fs::exists(last)) rename_file(last.string(), (out / "checkpoint.prev.h5").string(), false);
  rename_file(next.string(), last.string());
}

fs::path choose_checkpoint(const fs::path& out, std::string* damaged) {
  fs::path best;
  std::int64_t best_step = -1;
  std::string problems;
  for (const char* name : kGenerations) {
    const fs::path file = out / name;
    if (!fs::exists(file)) continue;
    std::string why;
    const std::int64_t step = generation_step(file, why);
    if (step < 0)
      problems += "  " + file.string() + ": " + why + "\n";
    else if (step > best_step)
      best = file, best_step = step;
  }
  if (damaged) *damaged = problems;
  if (best.empty()) {
    if (problems.empty())
      throw InputError("--resume " + out.string() +
                       ": no checkpoint.h5 there (a finished run removes it; a run killed before its first "
                       "checkpoint left none: start it again)");
    throw InputError("--resume " + out.string() + ": no sound checkpoint there:\n" + problems +
                     "start the run again without --resume (it rewrites the outputs)");
  }
  return best;
}

void set_damaged_checkpoints_aside(const fs::path& out) {
  for (const char* name : kGenerations) {
    const fs::path file = out / name;
    std::string why;
    if (fs::exists(file) && generation_step(file, why) < 0)
      rename_file(file.string(), file.string() + ".damaged");
  }
}

EngineState read_checkpoint(const fs::path& file, HopperProgress& hp,
                            std::vector<std::vector<std::int64_t>>& acc, SeriesRecord& series) {
  std::string why;  // the seal, checked once per process (generation_step)
  if (generation_step(file, why) < 0) throw std::runtime_error(why);
  h5::File f(file.string(), h5::File::Mode::Read);
  read_settle_progress(f, hp);
  hp.phase = static_cast<Phase>(f.attr_int("/progress", "phase"));
  hp.base_count = f.attr_int("/progress", "base_count");
  hp.drain_start = f.attr_int("/progress", "drain_start");
  hp.n0 = f.attr_int("/progress", "n0");
  hp.last_removal = f.attr_int("/progress", "last_removal");
  hp.last_count = f.attr_int("/progress", "last_count");
  hp.flow_samples = f.attr_int("/progress", "flow_samples");
  hp.stress_samples = f.attr_int("/progress", "stress_samples");
  hp.stress_surface = f.read_double("/progress/stress_surface");
  hp.t = f.read_double("/progress/t");
  hp.n = f.read_double("/progress/n");
  hp.pack_t = f.read_double("/progress/pack_t");
  hp.pack_phi = f.read_double("/progress/pack_phi");
  const std::int64_t format = f.attr_int("/", "format");
  if (format >= 4) {
    hp.pack_phi_above = f.read_double("/progress/pack_phi_above");
    hp.track_samples = f.attr_int("/progress", "track_samples");
    hp.track_x = f.read_double("/progress/track_x");
    hp.track_y = f.read_double("/progress/track_y");
    if (f.exists("/progress/track_z")) hp.track_z = f.read_double("/progress/track_z");
    // Checkpoints of a kdem before 2026-12-25 have none: NAN (not measured).
    hp.bulk_packing =
        f.has_attr("/progress", "bulk_packing") ? f.attr_double("/progress", "bulk_packing") : NAN;
    hp.track_stamp = f.read_int("/progress/track_stamp");
    if (hp.track_y.size() != hp.track_x.size() || hp.track_stamp.size() != hp.track_x.size())
      throw std::runtime_error("/progress: the tracked positions x, y and stamps differ in length");
  }
  if (format >= 3) {
    hp.exit_sample_x = f.read_double("/progress/exit_sample_x");
    hp.exit_sample_h = f.read_double("/progress/exit_sample_h");
    hp.exit_samples_dropped = f.attr_int("/progress", "exit_samples_dropped");
    if (hp.exit_sample_x.size() != hp.exit_sample_h.size())
      throw std::runtime_error("/progress: exit samples x and h differ in length");
  }
  acc.clear();
  for (const char* name : kAccNames) {
    if (acc.size() >= kAccNamesBeforeFormat4 && format < 4) {  // settling: nothing summed yet
      acc.push_back(std::vector<std::int64_t>(acc[kAccExitCount].size(), 0));
      continue;
    }
    acc.push_back(f.read_int(std::string("/acc/") + name));
  }
  series = read_series_record(f);
  return read_engine_state(f);
}

// OUT/settled.h5: the settled pile's engine state, its settle record and the
// keys it depends on (a sealed file).
void write_pile(const fs::path& out, const Scene& scene, const HopperProgress& hp, const EngineState& st) {
  h5::write_sealed((out / "settled.h5").string(), [&](h5::File& f) {
    f.attr("/", "kind", std::string("kdem hopper pile"));
    h5::write_schema(f, h5::kPileSchema);
    write_scene_record(f, scene);
    f.group("/pile");
    for (const auto& [key, v] : pile_keys(scene)) f.attr("/pile", key, v);
    write_settle_progress(f, hp);
    write_engine_state(f, st);
  });
}

// The pile of scene.hopper->pile, checked against the scene (InputError naming
// the first key that differs).
EngineState read_pile(const Scene& scene, HopperProgress& hp) {
  const std::string& path = scene.hopper->pile;
  if (!fs::exists(path))
    throw InputError(scene.source + ": hopper.pile '" + path +
                     "' does not exist (a run with hopper.settle_base "
                     "= false writes OUT/settled.h5; paths are relative to the working directory)");
  try {
    h5::File f(path, h5::File::Mode::ReadSealed);
    if (f.attr_string("/", "kind") != "kdem hopper pile")
      throw InputError(scene.source + ": hopper.pile '" + path + "' is not a kdem settled pile");
    h5::check_schema(f, path, "settled pile", h5::kPileSchema);
    const std::string mismatch = pile_key_mismatch(f, scene);
    if (!mismatch.empty())
      throw InputError(scene.source + ": hopper.pile '" + path + "' was settled with " + mismatch +
                       ": a pile drains only in the scene it settled in (any opening, drain and "
                       "measurement keys)");
    read_settle_progress(f, hp);
    return read_engine_state(f);
  } catch (const InputError&) {
    throw;
  } catch (const std::runtime_error& e) {
    throw InputError(scene.source + ": hopper.pile '" + path + "' is not a readable kdem pile (" + e.what() +
                     ")");
  }
}

// The drain's starting state: the pile with this scene's base put in below the
// floor (ids after the pile's, no force and no history yet).
EngineState pile_with_base(const HopperConfig& h, const EngineState& pile, int& base_count) {
  EngineState st = pile;
  std::int64_t next_id = 1;
  for (std::int64_t id : pile.particles.id) next_id = std::max(next_id, id + 1);
  base_count = add_base(st.particles, h, next_id);
  const std::size_t n = st.particles.size();
  st.force.resize(n, {0.0, 0.0, 0.0});
  st.torque.resize(n, {0.0, 0.0, 0.0});
  st.flags.resize(n, kFrozen);
  st.wall_shear.resize(n * static_cast<std::size_t>(st.wall_columns), 0.0);
  return st;
}

}  // namespace hopper_detail

using namespace hopper_detail;

std::vector<std::pair<std::string, double>> pile_key_values(const Scene& scene) { return pile_keys(scene); }

std::string pile_mismatch(const Scene& scene, const std::string& path, bool sealed_before) {
  try {
    h5::File f(path, sealed_before ? h5::File::Mode::Read : h5::File::Mode::ReadSealed);
    if (f.attr_string("/", "kind") != "kdem hopper pile") return "it is not a kdem settled pile";
    h5::check_schema(f, path, "settled pile", h5::kPileSchema);
    const std::string mismatch = pile_key_mismatch(f, scene);
    return mismatch.empty() ? std::string() : "it was settled with " + mismatch;
  } catch (const InputError&) {
    throw;  // a newer kdem's pile: never settled again over it
  } catch (const std::runtime_error& e) {
    return std::string("it is not a readable kdem pile (") + e.what() + ")";
  }
}

Scene scene_from_checkpoint(const std::string& out_dir) {
  std::string damaged;
  const fs::path file = choose_checkpoint(out_dir, &damaged);
  if (!damaged.empty())
    std::fprintf(
        stderr, "[resume] damaged checkpoint(s), set aside as <name>.damaged:\n%s[resume] going on from %s\n",
        damaged.c_str(), file.c_str());
  h5::File f(file.string(), h5::File::Mode::Read);  // sound: choose_checkpoint checked its seal
  std::vector<std::string> overrides;
  std::stringstream ss(f.attr_string("/", "overrides"));
  // The run's folder is where it is now (it may have moved), said once.
  for (std::string line; std::getline(ss, line);)
    if (!line.empty() && line.rfind("output.dir=", 0) != 0) overrides.push_back(line);
  overrides.push_back("output.dir=" + toml_string(out_dir));
  return load_scene_text(f.attr_string("/", "scene_text"), f.attr_string("/", "scene"), overrides);
}

bool has_checkpoint(const std::string& out_dir) {
  for (const char* name : kGenerations)
    if (fs::exists(fs::path(out_dir) / name)) return true;
  return false;
}

void remove_checkpoints(const std::string& out_dir) {
  std::error_code ec;
  for (const char* name : kGenerations) {
    fs::remove(fs::path(out_dir) / name, ec);
    fs::remove(fs::path(out_dir) / (std::string(name) + ".tmp"), ec);
  }
}

std::string checkpoint_problem(const std::string& out_dir) {
  try {
    choose_checkpoint(out_dir);
    return {};
  } catch (const InputError& e) {
    return e.what();
  }
}

}  // namespace kdem
