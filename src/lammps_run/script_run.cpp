#include <algorithm>
#include <array>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "core/run_summary.hpp"
#include "kdem/engine.hpp"
#include "kdem/errors.hpp"
#include "kdem/io.hpp"
#include "kdem/lammps_input.hpp"
#include "kdem/lammps_run.hpp"
#include "kdem/progress.hpp"
#include "kdem/run.hpp"
#include "kdem/scene.hpp"
#include "kdem/stability.hpp"
#include "lammps_run/script_checkpoint.hpp"

namespace fs = std::filesystem;

namespace kdem::lammps {

namespace {

// The thermo column heads LAMMPS prints for the keywords kdem writes (c_ID and
// v_NAME head their columns as written).
std::string thermo_head(const std::string& keyword) {
  static const std::map<std::string, std::string> heads = {
      {"step", "Step"},     {"elapsed", "Elapsed"}, {"elaplong", "Elaplong"}, {"dt", "Dt"},
      {"time", "Time"},     {"atoms", "Atoms"},     {"ke", "KinEng"},         {"pe", "PotEng"},
      {"etotal", "TotEng"}, {"cpu", "CPU"},         {"vol", "Volume"}};
  const auto it = heads.find(keyword);
  return it == heads.end() ? keyword : it->second;
}

bool integer_keyword(const std::string& k) {
  return k == "step" || k == "elapsed" || k == "elaplong" || k == "atoms";
}

// One script's run: a simulation per `clear` (the first, and one after each
// clear), each with its own engine.
class ScriptRun {
 public:
  ScriptRun(const fs::path& script, const ScriptOptions& options, ScriptOutput& output)
      : script_(script),
        script_crc_(script_crc(script)),
        options_(options),
        output_(output),
        builder_(script.parent_path()) {}
  // A resumed run: the commands replay up to the checkpoint's run (script_checkpoint.hpp).
  void replay(ScriptCheckpoint checkpoint) {
    resume_ = std::move(checkpoint);
    replaying_ = true;
  }

  void command(const Command& c) {
    if (c.words[0] == "run") return run(c);
    if (c.words[0] == "clear") return clear(c);
    if (c.words[0] == "write_data") return write_data(c);
    builder_.command(c, *interpreter_);
    print_notices();
  }
  double thermo_keyword(const std::string& keyword) const;
  // A thermo keyword a formula of the script reads: journalled for a checkpoint,
  // or while replaying, the value it had.
  double formula_keyword(const std::string& keyword);
  // The summary: status "ok", "failed" or "interrupted".
  void finish(const std::string& status, const std::string& error = {});
  void set_interpreter(Interpreter& interpreter) { interpreter_ = &interpreter; }
  bool replaying() const { return replaying_; }

 private:
  struct Column {
    std::string keyword;
    std::optional<SceneBuilder::EngineValue> value;  // unset: v_NAME
  };
  void resolve_columns();
  double thermo_column(const Column& column) const;
  double thermo_ke() const;
  double engine_value(const SceneBuilder::EngineValue& value, bool column) const;
  double group_sum(const SceneBuilder::EngineValue& value) const;
  void run(const Command& c);
  void clear(const Command& c);
  void write_data(const Command& c);
  HostParticles initial_particles(const Command& c);
  void print_notices() { lammps::print_notices(builder_, output_); }
  // The particles with their LAMMPS types (a group splits kdem's: scene_groups.cpp).
  HostParticles lammps_typed(HostParticles p) const {
    if (builder_.splits_types())
      for (int& t : p.type) t = builder_.lammps_type(t);
    return p;
  }
  // The files of the simulation after the k-th clear carry "-k+1" (atoms-2.data,
  // summary-2.json), so that no simulation overwrites another's.
  std::string simulation_file(const std::string& name) const;
  void start(const Command& c);
  void apply_changes(const Command& run);
  void check_outlet(const Command& run, const HostParticles& atoms);
  WallSet current_walls() const;
  bool replay_run(const Command& c, std::size_t ordinal, long steps);
  void resume_engine();
  void step_run(long steps, std::size_t ordinal);
  void check_outlet_count(const SceneBuilder::Outlet& outlet, std::int64_t& removed) const;
  void check_box() const;
  void write_checkpoint();
  void write_thermo_line();
  void set_lost_box(Engine& engine) const;
  void warn_lost_atoms();
  void dump_if_due();
  void sync_dumps();
  const SceneBuilder::Dump* builder_dump(const std::string& id) const;
  std::string dump_path(const SceneBuilder::Dump& dump) const {
    return fs::absolute(output_.resolve(dump.file)).lexically_normal().string();
  }

  fs::path script_;
  std::uint32_t script_crc_;  // of its text when it started (a checkpoint's)
  ScriptOptions options_;
  ScriptOutput& output_;
  Interpreter* interpreter_ = nullptr;  // its variables, for v_NAME columns and create_atoms var
  SceneBuilder builder_;
  std::optional<Scene> scene_;
  std::unique_ptr<Engine> engine_;
  // The dumps open now, as the builder's (sync_dumps), with their last frame's step.
  struct OpenDump {
    std::string id;
    long every = 1;  // its interval (dump_modify cannot change it)
    DumpWriter writer;
    std::int64_t last = -1;
  };
  std::vector<std::unique_ptr<OpenDump>> dumps_;
  std::vector<std::string> wall_ids_;  // the walls at the first run, in the engine's order
  WallSet walls_;                      // and their parameters
  std::int64_t run_start_ = 0;
  std::chrono::steady_clock::time_point run_clock_;  // the run's start, for thermo cpu
  std::int64_t lost_seen_ = 0;                       // atoms lost by the last thermo line
  bool lost_warned_ = false;                         // thermo_modify lost warn warns once
  long runs_ = 0;
  int simulation_ = 1;
  int particles_at_setup_ = 0;
  int dof_atoms_ = 0;                          // the atoms thermo_temp counts its dof of (the run's start)
  std::vector<Column> columns_;                // the run's thermo columns
  bool in_line_ = false;                       // a thermo line is being written
  mutable std::optional<double> line_ke_;      // and its ke, read once
  ScriptJournal journal_;                      // what a checkpoint records
  bool replaying_ = false;                     // a resumed run before its checkpoint's run
  ScriptCheckpoint resume_;                    // the checkpoint it resumes from
  std::int64_t replay_step_ = 0;               // the step the replayed runs reached
  std::string outlet_checked_;                 // the fix evaporate check_outlet passed (where + ID)
  std::array<double, 3> box_lo_{}, box_hi_{};  // the simulation's box (create_box or the data file's)
};

// A value a formula names (Interpreter's ThermoKeyword): LAMMPS has none
// before the first run, nor elapsed and elaplong between runs.
double ScriptRun::thermo_keyword(const std::string& k) const {
  if (!engine_ && !SceneBuilder::thermo_keywords().count(k)) {
    const SceneBuilder::EngineValue value = builder_.engine_value(k);
    using Kind = SceneBuilder::EngineValue::Kind;
    if (value.kind == Kind::Count || value.kind == Kind::Mass) return builder_.atoms_sum(value);
  }
  if (!engine_)
    throw InputError((SceneBuilder::thermo_keywords().count(k) ? "thermo keyword " : "") + k +
                     " before the first run (kdem has no engine to read it from yet)");
  if (k == "elapsed" || k == "elaplong" || k == "cpu")
    throw InputError("thermo keyword " + k + " cannot be used between runs (nor can it in LAMMPS)");
  return engine_value(builder_.engine_value(k), false);
}

// The run's thermo columns, resolved once (a run changes no compute or group).
void ScriptRun::resolve_columns() {
  columns_.clear();
  for (const std::string& k : builder_.thermo().columns) {
    Column column{k, std::nullopt};
    if (k.rfind("v_", 0) != 0) column.value = builder_.engine_value(k);
    columns_.push_back(std::move(column));
  }
}

// A thermo column's value now: v_NAME, or an engine value.
double ScriptRun::thermo_column(const Column& column) const {
  if (column.value) return engine_value(*column.value, true);
  const auto& variables = interpreter_->variables();
  return evaluate_formula(variables.at(column.keyword.substr(2)).values.at(0), variables,
                          [this](const std::string& k) { return thermo_keyword(k); });
}

// LAMMPS' thermo ke: its temperature times dof/2, so the translational
// 1/2 m v^2 when the dof 3N - 3 is positive, else 0, with N the atoms at the
// run's start (compute_modify thermo_temp dynamic/dof yes: the atoms now); read
// once per thermo line.
double ScriptRun::thermo_ke() const {
  if (line_ke_) return *line_ke_;
  const int n = builder_.thermo_temp_dynamic() ? engine_->total_particles() : dof_atoms_;
  const double ke = 3 * n - 3 > 0 ? engine_->energy(0, true, false, {}) : 0.0;
  if (in_line_) line_ke_ = ke;
  return ke;
}

// An engine value now. ke and a compute's energy (extensive) are per atom in a
// thermo column with norm yes (the lj default), and ke is in a formula too; a
// compute in a formula is the sum.
double ScriptRun::engine_value(const SceneBuilder::EngineValue& value, bool column) const {
  using Kind = SceneBuilder::EngineValue::Kind;
  const std::int64_t step = engine_->current_step();
  const int atoms = engine_->total_particles();
  const std::string& k = value.text;
  const double per_atom = builder_.thermo_norm() && atoms > 0 ? 1.0 / atoms : 1.0;
  const std::vector<int> types(value.types.begin(), value.types.end());
  switch (value.kind) {
    case Kind::Translational:
      return engine_->energy(0, true, false, types) * (column ? per_atom : 1.0);
    case Kind::Rotational:
      return engine_->energy(0, false, true, types) * (column ? per_atom : 1.0);
    case Kind::Count:
    case Kind::Mass:
      return group_sum(value);
    case Kind::Keyword:
      break;
  }
  if (k == "step") return static_cast<double>(step);
  // elaplong counts from the run's start step too: LAMMPS' beginstep, which only
  // run's start keyword (not read by kdem) moves away from the first step.
  if (k == "elapsed" || k == "elaplong") return static_cast<double>(step - run_start_);
  if (k == "dt") return scene_->run.dt;
  if (k == "time") return static_cast<double>(step) * scene_->run.dt;
  if (k == "atoms") return atoms;
  if (k == "vol")  // the box: kdem's faces are fixed, so it is create_box's (or the data file's)
    return (box_hi_[0] - box_lo_[0]) * (box_hi_[1] - box_lo_[1]) * (box_hi_[2] - box_lo_[2]);
  if (k == "cpu") {  // kdem's own seconds since the run began, 0 on its first line (as LAMMPS')
    if (step == run_start_) return 0.0;
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - run_clock_).count();
  }
  if (k == "pe") return 0.0;      // gran/hertz/history and wall/gran tally no energy
  return thermo_ke() * per_atom;  // ke, and etotal = ke + pe
}

// count() or mass() of a group (and region): from the atoms on the host, read
// only when a formula or column asks.
double ScriptRun::group_sum(const SceneBuilder::EngineValue& value) const {
  const HostParticles p = engine_->snapshot(0);
  double sum = 0.0;
  for (std::size_t i = 0; i < p.size(); ++i) {
    if (!value.types.empty() && !value.types.count(p.type[i])) continue;
    if (value.region && !block_match(*value.region, p.x[i])) continue;
    sum += value.kind == SceneBuilder::EngineValue::Kind::Count ? 1.0 : p.mass[i];
  }
  return sum;
}

void ScriptRun::run(const Command& c) {
  const std::int64_t now = replaying_ ? replay_step_ : engine_ ? engine_->current_step() : 0;
  const long steps = run_steps(c, now);
  builder_.check_thermo_columns(c, interpreter_->variables());
  builder_.note_unsorted_dumps();
  print_notices();
  resolve_columns();
  run_clock_ = std::chrono::steady_clock::now();         // LAMMPS' timer starts before the run's set-up
  if (engine_) dof_atoms_ = engine_->total_particles();  // thermo_temp's dof, counted at the run's init
  if (!engine_)
    start(c);
  else
    apply_changes(c);
  run_start_ = now;
  ++runs_;
  const std::size_t ordinal = journal_.runs.size();
  journal_.runs.push_back({c.where(), now, now + steps, dof_atoms_});
  if (replaying_) {
    if (replay_run(c, ordinal, steps)) return;  // a run the checkpoint's run follows
    resume_engine();
  } else {
    const SceneBuilder::Thermo& thermo = builder_.thermo();
    if (thermo.custom) {
      std::string head;
      for (const std::string& k : thermo.columns) head += thermo_head(k) + " ";
      output_.line(head);
    }
    dump_if_due();
    write_thermo_line();
  }
  step_run(steps, ordinal);
}

// The run's steps from where the engine stands (a resumed run's checkpoint).
void ScriptRun::step_run(long steps, std::size_t ordinal) {
  const SceneBuilder::Thermo& thermo = builder_.thermo();
  const long first = static_cast<long>(engine_->current_step() - run_start_);
  // A run shorter than the progress interval ends before its first line would.
  std::optional<Progress> progress;
  if (options_.progress_every > 0 && steps >= options_.progress_every) {
    progress.emplace("run " + std::to_string(ordinal + 1), steps, options_.progress_every);
    progress->begin_at(first);
  }
  const auto& outlet = builder_.outlet();
  std::int64_t removed = engine_->particles_removed(0);
  std::int64_t builds = engine_->stats().list_builds;
  check_box();
  for (long s = first; s < steps; ++s) {
    engine_->step();
    if (outlet) check_outlet_count(*outlet, removed);
    if (engine_->stats().list_builds != builds) {
      builds = engine_->stats().list_builds;
      check_box();
    }
    dump_if_due();
    const std::int64_t now = engine_->current_step();
    if ((thermo.every > 0 && now % thermo.every == 0) || s + 1 == steps) write_thermo_line();
    if (progress && progress->wants_update(s + 1))
      progress->update(s + 1, static_cast<double>(now) * scene_->run.dt, engine_->total_particles(),
                       engine_->energy(0, true, false, {}));
    if (stop_signal() != 0) {
      if (progress) progress->finish();
      write_checkpoint();
      throw Interrupted("stopped by signal " + std::to_string(stop_signal()) + " at step " +
                        std::to_string(now) + " (run " + std::to_string(ordinal + 1) + ", " +
                        journal_.runs.back().where +
                        "); checkpoint written. Continue with: kdem lammps --resume " + options_.out_dir);
    }
    if (options_.checkpoint_every > 0 && now % options_.checkpoint_every == 0) write_checkpoint();
  }
  if (progress) progress->finish();
  engine_->check();
}

// LAMMPS' evaporate deletes at most N atoms a step, chosen at random; kdem's
// outlet every one that got below it. A step that took more than N stops the
// run (`removed`: the count before the step, then after it).
void ScriptRun::check_outlet_count(const SceneBuilder::Outlet& outlet, std::int64_t& removed) const {
  const std::int64_t now = engine_->particles_removed(0);
  const std::int64_t taken = now - removed;
  removed = now;
  if (taken <= outlet.max_per_step) return;
  throw SimulationError("fix " + outlet.id + " (" + outlet.where + "): " + std::to_string(taken) +
                        " atoms entered its region at step " + std::to_string(engine_->current_step()) +
                        ", more than its N = " + std::to_string(outlet.max_per_step) +
                        ": LAMMPS deletes at most N a step, chosen at random, kdem's outlet every one; "
                        "give N at least the atoms that can enter in a step (the atom count always is)");
}

// LAMMPS loses an atom whose centre has left the box through a fixed (f) face at
// its next neighbour-list build (then, with thermo_modify lost error, the default,
// an error at the next thermo line). With lost ignore or warn the engine deletes
// it at that build (its lost box); with error kdem stops the run at the list
// build whose bounds show one outside: [lo, hi) as LAMMPS' exchange has it.
void ScriptRun::check_box() const {
  if (builder_.thermo().lost != "error") return;  // the engine deleted them (its lost box)
  const std::array<double, 6>& b = engine_->bounds_at_build();
  bool inside = true;
  for (int d = 0; d < 3; ++d) inside = inside && b[d] >= box_lo_[d] && b[3 + d] < box_hi_[d];
  if (inside) return;
  const HostParticles p = engine_->snapshot(0);
  for (std::size_t i = 0; i < p.size(); ++i)
    for (int d = 0; d < 3; ++d) {
      if (p.x[i][d] >= box_lo_[d] && p.x[i][d] < box_hi_[d]) continue;
      char where[200];
      std::snprintf(where, sizeof where, "%c = %.17g, the box's %.17g to %.17g", "xyz"[d], p.x[i][d],
                    box_lo_[d], box_hi_[d]);
      throw SimulationError(
          "atom " + std::to_string(p.id[i]) + " is outside the box (" + where + ") at step " +
          std::to_string(engine_->current_step()) +
          ": LAMMPS loses an atom that leaves a fixed (f) boundary at its next neighbour-list build, and "
          "with thermo_modify lost error (the default) stops at the next thermo line; kdem stops here. "
          "Make the box hold the atoms (a larger box, walls, or an outlet region inside it), or give "
          "thermo_modify lost ignore|warn to delete them as LAMMPS does");
    }
}

// A run while replaying, checked against the checkpoint's journal: true when it
// is one before the checkpoint's (nothing to step: its last step is the next
// run's first), false at the checkpoint's own run.
bool ScriptRun::replay_run(const Command& c, std::size_t ordinal, long steps) {
  const auto& runs = resume_.journal.runs;
  const ScriptJournal::RunRecord& now = journal_.runs.back();
  const ScriptJournal::RunRecord& then = runs.at(ordinal);
  if (now.where != then.where || now.start != then.start || now.end != then.end)
    throw InputError(c.where() + ": run " + std::to_string(ordinal + 1) +
                     " of the script is not the one the " + "checkpoint recorded (" + then.where +
                     ", steps " + std::to_string(then.start) + " to " + std::to_string(then.end) + "; now " +
                     std::to_string(now.start) + " to " + std::to_string(now.start + steps) +
                     "): a file it reads or a -var changed since; run it " +
                     "again from the start, without --resume");
  if (ordinal + 1 < runs.size()) {
    replay_step_ = then.end;
    return true;
  }
  return false;
}

// The checkpoint's run reached: the engine from its state (with the walls and
// the outlet the commands have left), the files cut back to the checkpoint,
// and the output live again.
void ScriptRun::resume_engine() {
  if (journal_.thermo_values.size() != resume_.journal.thermo_values.size())
    throw InputError(journal_.runs.back().where + ": the script read " +
                     std::to_string(journal_.thermo_values.size()) +
                     " thermo values before this run, the checkpoint recorded " +
                     std::to_string(resume_.journal.thermo_values.size()) +
                     ": it no longer runs as it did; run it again from the start, without --resume");
  const EngineState& st = resume_.state;
  auto engine =
      std::make_unique<Engine>(engine_options(*scene_), st.particles, scene_->particles.frozen_types);
  if (runs_ > 1) {  // a later run of the simulation: apply_changes' walls, gravity and outlet
    engine->set_walls(0, current_walls());
    engine->set_gravity(0, builder_.gravity());
    set_lost_box(*engine);
    const auto& outlet = builder_.outlet();
    engine->set_outlet(0, outlet.has_value(), outlet ? std::stod(outlet->below_y) : 0.0);
  }
  engine->restore_state(st);
  engine_ = std::move(engine);
  lost_seen_ = engine_->particles_lost(0);  // those the run before the checkpoint reported
  dof_atoms_ = static_cast<int>(resume_.journal.runs.back().atoms);
  journal_.runs.back().atoms = dof_atoms_;  // the replay's engine did not step to count them
  box_lo_ = st.particles.box_lo;
  box_hi_ = st.particles.box_hi;
  output_.resume(resume_.journal.file_lengths, resume_.journal.files_present);
  const auto& lengths = resume_.journal.file_lengths;
  for (auto& open : dumps_) {
    const std::string path = dump_path(*builder_dump(open->id));
    open->writer.open_at(path, lengths.count(path) ? lengths.at(path) : 0);
    const auto last = resume_.journal.last_dumps.find(open->id);
    open->last = last == resume_.journal.last_dumps.end() ? -1 : last->second;
  }
  replaying_ = false;
  std::fprintf(stderr, "kdem: resumed at step %lld (run %zu, %s)\n", static_cast<long long>(st.step),
               journal_.runs.size(), journal_.runs.back().where.c_str());
}

// OUT/checkpoint.h5: the engine now and the journal a resumed run replays.
void ScriptRun::write_checkpoint() {
  ScriptCheckpoint c;
  c.script = script_;
  c.folder = fs::current_path();
  c.script_crc = script_crc_;
  c.options = options_;
  c.journal = journal_;
  c.journal.file_lengths = output_.file_lengths();
  for (const auto& open : dumps_) {
    c.journal.file_lengths[open->writer.path()] = open->writer.length();
    c.journal.last_dumps[open->id] = open->last;
  }
  c.journal.files_present = files_under(options_.out_dir);
  c.state = engine_->save_state();
  write_script_checkpoint(options_.out_dir, c);
}

double ScriptRun::formula_keyword(const std::string& keyword) {
  if (replaying_) {
    const auto& values = resume_.journal.thermo_values;
    const std::size_t next = journal_.thermo_values.size();  // the values replayed so far
    if (next >= values.size())
      throw InputError("the script reads more thermo values before its checkpoint's run than it did (" +
                       keyword +
                       "): it no longer runs as it did; run it again from the start, without --resume");
    journal_.thermo_values.push_back(values[next]);
    return values[next];
  }
  const double v = thermo_keyword(keyword);
  journal_.thermo_values.push_back(v);
  return v;
}

// The atoms as the commands so far left them: the scene they set up (its data
// file, or the atoms they made, written), then the velocity commands.
HostParticles ScriptRun::initial_particles(const Command& c) {
  try {
    if (builder_.creates_atoms()) write_atoms(builder_, options_.out_dir);
    scene_ = load_scene_text(builder_.scene_toml(1, options_.out_dir), script_.string(), {});
  } catch (const InputError& e) {
    throw InputError(c.where() + ": " + c.words[0] + (c.words.size() > 1 ? " " + c.words[1] : "") + ": " +
                     e.what());
  }
  HostParticles particles = read_lammps_data(scene_->particles.data);
  apply_velocities(builder_.velocity_changes(), particles);
  return particles;
}

// write_data FILE: the atoms now (after a run, the engine's), as LAMMPS' data
// file of atom_style sphere: rows sorted by id, round-trip decimals.
void ScriptRun::write_data(const Command& c) {
  check_write_data(c);
  if (replaying_) return;  // written before the checkpoint
  const HostParticles particles = engine_ ? engine_->snapshot(0) : initial_particles(c);
  if (!engine_) scene_.reset();  // the first run reads the scene again, as it then stands
  write_lammps_data(output_.resolve(c.words[1]).string(), lammps_typed(particles));
}

// The first run: the scene the commands set up, the engine, the dump.
void ScriptRun::start(const Command& c) {
  const HostParticles particles = initial_particles(c);
  box_lo_ = particles.box_lo;
  box_hi_ = particles.box_hi;
  outlet_checked_.clear();
  check_outlet(c, particles);
  apply_timestep_policy(*scene_, scene_timestep(*scene_, particles));
  engine_ = std::make_unique<Engine>(engine_options(*scene_), particles, scene_->particles.frozen_types);
  try {
    engine_->setup();
  } catch (const InputError& e) {
    throw InputError(scene_->particles.data + ": " + e.what());
  }
  particles_at_setup_ = static_cast<int>(particles.size());
  dof_atoms_ = particles_at_setup_;
  std::error_code ec;
  fs::create_directories(scene_->output.dir, ec);
  if (ec)
    throw InputError(c.where() + ": the output folder '" + scene_->output.dir +
                     "' cannot be created: " + ec.message());
  sync_dumps();
  wall_ids_ = builder_.wall_ids();
  walls_ = engine_options(*scene_).walls;
  builder_.begin_runs(c);
  print_notices();
}

// The outlet as the commands left it against the atoms (SceneBuilder::
// outlet_gap), once per fix evaporate: the dry pass checked the path it took
// (check_script), the run may take another.
void ScriptRun::check_outlet(const Command& run, const HostParticles& atoms) {
  const auto& outlet = builder_.outlet();
  if (!outlet) return;
  const std::string gap = builder_.outlet_gap(atoms);
  if (!gap.empty()) throw InputError(run.where() + ": run " + run.words[1] + ": " + gap);
  outlet_checked_ = outlet->where + outlet->id;
}

// A later run: the walls unfixed since the first run go (a wall with neither
// plane never touches, and finish_forces resets its history, as unfix drops
// LAMMPS' wall history); gravity and the outlet as the commands left them; then
// LAMMPS' run set-up (Engine::setup_next_run).
void ScriptRun::apply_changes(const Command& run) {
  engine_->set_walls(0, current_walls());
  engine_->set_gravity(0, builder_.gravity());
  set_lost_box(*engine_);
  const auto& outlet = builder_.outlet();
  engine_->set_outlet(0, outlet.has_value(), outlet ? std::stod(outlet->below_y) : 0.0);
  if (outlet && outlet->where + outlet->id != outlet_checked_) check_outlet(run, engine_->snapshot(0));
  sync_dumps();
  engine_->setup_next_run();
}

// The first run's walls less those unfixed since.
WallSet ScriptRun::current_walls() const {
  const std::vector<std::string> now = builder_.wall_ids();
  WallSet walls = walls_;
  for (std::size_t w = 0; w < wall_ids_.size(); ++w)
    if (std::find(now.begin(), now.end(), wall_ids_[w]) == now.end()) {
      walls.wall[w].has_lo = false;
      walls.wall[w].has_hi = false;
    }
  return walls;
}

// The dumps as the commands left them: an undumped one closed (its frames
// stay), a new one opened (while replaying, opened by resume_engine instead).
void ScriptRun::sync_dumps() {
  const auto& defined = builder_.dumps();
  dumps_.erase(std::remove_if(dumps_.begin(), dumps_.end(),
                              [&](const std::unique_ptr<OpenDump>& open) { return !builder_dump(open->id); }),
               dumps_.end());
  for (const SceneBuilder::Dump& d : defined) {
    bool open = false;
    for (const auto& o : dumps_) open = open || o->id == d.id;
    if (open) continue;
    auto o = std::make_unique<OpenDump>();
    o->id = d.id;
    o->every = d.every;
    if (!replaying_) o->writer.open(dump_path(d));
    dumps_.push_back(std::move(o));
  }
}

const SceneBuilder::Dump* ScriptRun::builder_dump(const std::string& id) const {
  for (const SceneBuilder::Dump& d : builder_.dumps())
    if (d.id == id) return &d;
  return nullptr;
}

// Frames at the multiples of each dump's every, each step once (LAMMPS writes
// none twice when a run starts where the last one ended).
void ScriptRun::dump_if_due() {
  const std::int64_t now = engine_->current_step();
  std::optional<HostParticles> particles;
  std::optional<HostForces> forces;
  for (auto& open : dumps_) {
    if (now % open->every != 0 || now == open->last) continue;
    const SceneBuilder::Dump& d = *builder_dump(open->id);
    if (!particles) {
      engine_->check();  // no frame from a state that the next step would reject
      particles = engine_->snapshot(0);
    }
    if (d.loads() && !forces) forces = engine_->forces(0);
    open->writer.write_text(lammps_dump_frame(d, now, *particles, forces ? &*forces : nullptr, builder_));
    open->last = now;
  }
}

// thermo_modify lost as the commands left it: ignore and warn delete the atoms
// that leave the box through its (fixed) faces at the next list build.
void ScriptRun::set_lost_box(Engine& engine) const {
  const bool deletes = builder_.thermo().lost != "error";
  engine.set_lost_box(0, deletes ? 7 : 0, box_lo_, box_hi_);
}

// LAMMPS' lost check at a thermo line (thermo.cpp lost_check): with lost warn,
// the first line after atoms were lost warns once.
void ScriptRun::warn_lost_atoms() {
  const std::int64_t lost = engine_->particles_lost(0);
  if (lost == lost_seen_) return;
  if (builder_.thermo().lost == "warn" && !lost_warned_) {
    const long long now = engine_->total_particles();
    output_.line("WARNING: Lost atoms: original " + std::to_string(now + lost - lost_seen_) + " current " +
                 std::to_string(now));
    lost_warned_ = true;
  }
  lost_seen_ = lost;
}

void ScriptRun::write_thermo_line() {
  const SceneBuilder::Thermo& thermo = builder_.thermo();
  if (!thermo.custom) return;
  warn_lost_atoms();
  std::string line;
  char field[64];
  in_line_ = true;
  for (const Column& column : columns_) {
    const double v = thermo_column(column);
    if (integer_keyword(column.keyword))
      std::snprintf(field, sizeof field, "%8lld ", static_cast<long long>(v));
    else
      std::snprintf(field, sizeof field, (thermo.float_format + " ").c_str(), v);
    line += field;
  }
  in_line_ = false;
  line_ke_.reset();  // the engine moves on
  output_.line(line);
  if (thermo.flush) output_.screen().flush();
}

void ScriptRun::finish(const std::string& status, const std::string& error) {
  dumps_.clear();                      // closed, their frames written
  if (!engine_ || replaying_) return;  // a replayed simulation's summary was written when it ended
  nlohmann::json summary = summary_header(runtime_info(), *scene_, "lammps script");
  summary["script"] = script_.string();
  summary["runs"] = runs_;
  summary["steps"] = engine_->current_step();
  summary["particles_initial"] = particles_at_setup_;
  summary["particles"] = engine_->total_particles();
  summary["particles_removed"] = engine_->stats().particles_removed;
  summary["particles_lost"] = engine_->particles_lost(0);
  summary["features"] = features_json(*engine_, {"thermo"});
  add_memory_report(summary, *engine_, particles_at_setup_);
  summary["status"] = status;
  if (!error.empty()) summary["error"] = error;
  write_file_atomic((fs::path(scene_->output.dir) / simulation_file("summary.json")).string(),
                    summary.dump(2) + "\n");
}

std::string ScriptRun::simulation_file(const std::string& name) const {
  if (simulation_ == 1) return name;
  const fs::path path(name);
  return path.stem().string() + "-" + std::to_string(simulation_) + path.extension().string();
}

// clear: LAMMPS deletes the atoms and every setting but the variables (and the
// log and echo). The simulation so far is finished (its dump closed, its
// summary written) and the commands after it set up a new one.
void ScriptRun::clear(const Command& c) {
  if (c.words.size() != 1) throw InputError(c.where() + ": clear takes no arguments");
  finish("ok");
  if (engine_) ++simulation_;
  engine_.reset();
  scene_.reset();
  wall_ids_.clear();
  walls_ = {};
  run_start_ = 0;
  lost_seen_ = 0;
  lost_warned_ = false;
  replay_step_ = 0;  // a new simulation's steps start at 0
  runs_ = 0;
  particles_at_setup_ = 0;
  builder_ = SceneBuilder(script_.parent_path());
  builder_.set_atoms_file(simulation_file(SceneBuilder::kAtomsFile));
}

}  // namespace

namespace {

// The script run from its first line; with a checkpoint, replayed up to it.
void run_from_start(const fs::path& script, const ScriptOptions& options, std::ostream& screen,
                    std::optional<ScriptCheckpoint> checkpoint) {
  check_script(script, options);
  install_stop_signals();
  ScriptOutput output(screen, options.out_dir);
  ScriptRun run(script, options, output);
  if (checkpoint) {
    output.set_replaying(true);
    run.replay(std::move(*checkpoint));
  }
  if (options.log_file != "none") {
    output.open_log(options.log_file.empty() ? "log.lammps" : options.log_file, false);
    const RuntimeInfo info = runtime_info();
    output.line("kdem " + info.kdem_version + " (" + info.backend + ", " + std::to_string(info.threads) +
                    " thread(s)): kdem lammps " + script.string(),
                false, true);
  }
  Interpreter interpreter(
      output, [&](const Command& c) { run.command(c); },
      [&](const std::string& k) { return run.formula_keyword(k); });
  run.set_interpreter(interpreter);
  apply_options(interpreter, options);
  try {
    interpreter.run_file(script);
  } catch (const SimulationError& e) {
    run.finish("failed", e.what());
    throw;
  } catch (const Interrupted& e) {
    run.finish("interrupted", e.what());
    throw;
  }
  if (run.replaying())
    throw InputError(script.string() +
                     ": the script ended before the run its checkpoint was written in: it no "
                     "longer runs as it did; run it again from the start, without --resume");
  run.finish("ok");
}

// lmp's -partition M: partition K's options, its files in OUT/partition-K, its
// log named as LAMMPS names a partition's (log.lammps.K, or -log FILE's FILE.K).
ScriptOptions partition_options(const ScriptOptions& options, int k) {
  ScriptOptions o = options;
  o.partition = k;
  o.out_dir = (fs::path(options.out_dir) / ("partition-" + std::to_string(k))).string();
  const std::string suffix = "." + std::to_string(k);
  if (options.log_file != "none")
    o.log_file = (options.log_file.empty() ? "log.lammps" : options.log_file) + suffix;
  return o;
}

// OUT/partitions.json: the script, the folder it ran in, the command line and
// the partitions that have ended, rewritten whole after each.
void write_partitions(const fs::path& script, const fs::path& folder, const ScriptOptions& options,
                      const std::vector<int>& done) {
  const nlohmann::json j = {{"script", script.string()},
                            {"folder", folder.string()},
                            {"options", script_options_json(options)},
                            {"done", done}};
  write_file_atomic((fs::path(options.out_dir) / "partitions.json").string(), j.dump(2) + "\n");
}

// The partitions one after another, as LAMMPS' independent worlds: partition K's
// screen is OUT/partition-K/screen.K (LAMMPS' screen.K); `screen` (the
// universe's) says which runs. A resume skips those done, continues the one
// with a checkpoint and runs the rest from their first line.
void run_partitions(const fs::path& script, const fs::path& folder, const ScriptOptions& options,
                    std::ostream& screen, std::vector<int> done) {
  screen << "kdem lammps: running on " << options.partitions << " partitions, one after another\n";
  for (int k = 0; k < options.partitions; ++k) {
    if (std::find(done.begin(), done.end(), k) != done.end()) continue;
    const ScriptOptions o = partition_options(options, k);
    fs::create_directories(o.out_dir);
    const fs::path screen_file = fs::path(o.out_dir) / ("screen." + std::to_string(k));
    const bool resuming = fs::exists(fs::path(o.out_dir) / "checkpoint.h5");
    std::ofstream partition_screen(screen_file, resuming ? std::ios::app : std::ios::trunc);
    if (!partition_screen) throw InputError(screen_file.string() + ": cannot write the partition's screen");
    screen << "kdem lammps: partition " << k << " (" << o.out_dir << ")" << (resuming ? ", resumed" : "")
           << "\n"
           << std::flush;
    if (resuming)
      resume_script(o.out_dir, partition_screen);
    else
      run_from_start(script, o, partition_screen, std::nullopt);
    done.push_back(k);
    write_partitions(script, folder, options, done);
  }
}

}  // namespace

void run_script(const fs::path& script, const ScriptOptions& options, std::ostream& screen) {
  if (options.partitions == 1) return run_from_start(script, options, screen, std::nullopt);
  fs::create_directories(options.out_dir);
  write_partitions(script, fs::current_path(), options, {});
  run_partitions(script, fs::current_path(), options, screen, {});
}

namespace {

// The script names its files, and lines name the script, as from the folder it
// ran in: a resume runs there too.
void enter_run_folder(const fs::path& folder) {
  std::error_code ec;
  fs::current_path(folder, ec);
  if (ec)
    throw InputError(folder.string() +
                     ": the folder the script ran in, which a resume runs in too: " + ec.message());
}

// A partitioned run (OUT/partitions.json) resumed: the partitions not done.
void resume_partitions(const fs::path& out_dir, std::ostream& screen) {
  ScriptOptions options;
  fs::path folder, script;
  std::vector<int> done;
  try {
    const auto j = nlohmann::json::parse(read_text_file((out_dir / "partitions.json").string()));
    options = script_options_from(j.at("options"));
    folder = j.at("folder").get<std::string>();
    script = j.at("script").get<std::string>();
    done = j.at("done").get<std::vector<int>>();
  } catch (const std::exception& e) {
    throw InputError((out_dir / "partitions.json").string() +
                     ": not a partitioned run's record: " + e.what());
  }
  options.out_dir = fs::absolute(out_dir).lexically_normal().string();  // where it lies now
  enter_run_folder(folder);
  run_partitions(script, folder, options, screen, done);
}

}  // namespace

void resume_script(const fs::path& out_dir, std::ostream& screen) {
  if (!fs::exists(out_dir / "checkpoint.h5") && fs::exists(out_dir / "partitions.json"))
    return resume_partitions(out_dir, screen);
  ScriptCheckpoint checkpoint = read_script_checkpoint(out_dir);
  const std::string folder = checkpoint.options.out_dir;  // where it lies now
  const fs::path script = checkpoint.script;
  const ScriptOptions options = checkpoint.options;
  enter_run_folder(checkpoint.folder);
  std::fprintf(stderr, "kdem: resuming %s (in %s) from %s at step %lld\n", script.c_str(),
               checkpoint.folder.c_str(), (fs::path(folder) / "checkpoint.h5").c_str(),
               static_cast<long long>(checkpoint.state.step));
  run_from_start(script, options, screen, std::move(checkpoint));
}

}  // namespace kdem::lammps
