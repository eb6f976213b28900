// `kdem study`: resumable replica runs (shared piles first) and the study's
// analysis. The spec is read by src/study/study_spec.cpp.
#include "kdem/study.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>
#include <tuple>

#include "kdem/analysis.hpp"
#include "kdem/fits.hpp"
#include "kdem/h5.hpp"
#include "kdem/hopper.hpp"
#include "kdem/io.hpp"
#include "kdem/run.hpp"
#include "kdem/scripts.hpp"
#include "study/study_names.hpp"

namespace fs = std::filesystem;

namespace kdem {

using namespace detail;  // src/study/study_names.hpp

namespace {

nlohmann::json replica_record(const StudyReplica& rep, const std::string& status, const std::string& error) {
  nlohmann::json j;
  j["name"] = rep.name;
  j["index"] = rep.index;
  j["status"] = status;
  nlohmann::json settings = nlohmann::json::object();
  for (const auto& [k, v] : rep.settings) settings[k] = v;
  j["settings"] = settings;
  j["overrides"] = rep.overrides;
  j["base_text"] = rep.scene.text;
  if (!error.empty()) j["error"] = error;
  return j;
}

// "done" when replica.json says so for exactly these overrides and the same
// base scene text (an edited base file runs its replicas again).
bool replica_finished(const StudyReplica& rep) {
  const fs::path file = fs::path(rep.scene.output.dir) / "replica.json";
  if (!fs::exists(file)) return false;
  try {
    std::ifstream in(file);
    const nlohmann::json j = nlohmann::json::parse(in);
    return j.at("status") == "done" && j.at("overrides") == nlohmann::json(rep.overrides) &&
           j.value("base_text", std::string()) == rep.scene.text &&
           fs::exists(fs::path(rep.scene.output.dir) / "summary.json") &&
           fs::exists(fs::path(rep.scene.output.dir) / "run.h5");
  } catch (const std::exception&) {
    return false;
  }
}

// What pile.json records: settled (status "done", with settled.h5 there).
bool pile_recorded_done(const StudyPile& pile) {
  const fs::path dir = pile.scene.output.dir;
  try {
    std::ifstream in(dir / "pile.json");
    if (!in) return false;
    const nlohmann::json j = nlohmann::json::parse(in);
    return j.at("status") == "done" && fs::exists(dir / "settled.h5");
  } catch (const std::exception&) {
    return false;
  }
}

// A pile is done when pile.json says so and its settled.h5 agrees with the
// pile's scene on every key a pile depends on (pile_mismatch): editing the
// study's drain or measurement keys keeps the piles; editing the base scene's
// geometry, contact law or settle rule settles them again.
bool pile_finished(const StudyPile& pile) {
  return pile_recorded_done(pile) &&
         pile_mismatch(pile.scene, (fs::path(pile.scene.output.dir) / "settled.h5").string()).empty();
}

// Piles settled with keys the study no longer has (an edited base scene) settle
// again, and what their members drained is stale: their records and
// checkpoints go before the study counts what is finished.
void forget_stale_piles(const Study& st) {
  for (const StudyPile& pile : st.piles) {
    if (!pile_recorded_done(pile)) continue;
    const fs::path dir = pile.scene.output.dir;
    const std::string why = pile_mismatch(pile.scene, (dir / "settled.h5").string());
    if (why.empty()) continue;
    std::fprintf(stderr, "[study] pile %s settles again (%s/settled.h5: %s); its %zu replicas drain again\n",
                 pile.name.c_str(), dir.string().c_str(), why.c_str(), pile.members.size());
    std::error_code ec;
    fs::remove(dir / "pile.json", ec);
    for (const int m : pile.members) {
      const fs::path rdir = st.replicas[static_cast<std::size_t>(m)].scene.output.dir;
      fs::remove(rdir / "replica.json", ec);
      fs::remove(rdir / "checkpoint.h5", ec);
    }
  }
}

// Settles the study's unfinished piles one after another (with checkpoints, so an
// interrupted one continues). Returns 130 when interrupted; a failed pile is
// recorded in its pile.json and fails its members.
int settle_piles(const Study& st, std::vector<char>& pile_ok) {
  pile_ok.assign(st.piles.size(), 0);
  for (std::size_t k = 0; k < st.piles.size(); ++k) {
    const StudyPile& pile = st.piles[k];
    if (pile_finished(pile)) {
      pile_ok[k] = 1;
      continue;
    }
    const fs::path dir = pile.scene.output.dir;
    std::fprintf(stderr, "[study] pile %s (%zu replicas drain it)\n", pile.name.c_str(), pile.members.size());
    std::string error;
    int code = 0;
    try {
      code = fs::exists(dir / "checkpoint.h5") ? run_hopper(scene_from_checkpoint(dir.string()), true)
                                               : run_hopper(pile.scene, false);
    } catch (const InputError&) {
      throw;
    } catch (const std::exception& e) {
      error = e.what();
    }
    if (code == 130) return 130;
    nlohmann::json j;
    j["name"] = pile.name;
    j["status"] = error.empty() ? "done" : "failed";
    j["overrides"] = pile.overrides;
    j["members"] = pile.members;
    if (!error.empty()) {
      j["error"] = error;
      std::fprintf(stderr, "[study] pile %s failed: %s\n", pile.name.c_str(), error.c_str());
    }
    std::error_code ec;
    fs::create_directories(dir, ec);
    write_file_atomic((dir / "pile.json").string(), j.dump(2) + "\n");
    pile_ok[k] = error.empty() ? 1 : 0;
  }
  return 0;
}

// What the study's replicas and piles cost as run (their summaries'
// wall_seconds and particle-steps), against the plan's estimate.
nlohmann::json actual_cost(const Study& st) {
  double ps = 0, wall = 0;
  int counted = 0;
  auto add = [&](const std::string& dir) {
    try {
      std::ifstream in(fs::path(dir) / "summary.json");
      if (!in) return;
      const nlohmann::json j = nlohmann::json::parse(in);
      const double w = j.value("wall_seconds", 0.0);
      ps += w * j.value("particle_steps_per_second", 0.0);
      wall += w;
      ++counted;
    } catch (const std::exception&) {
    }
  };
  for (const StudyPile& p : st.piles) add(p.scene.output.dir);
  for (const StudyReplica& r : st.replicas) add(r.scene.output.dir);
  return {{"particle_steps", ps}, {"wall_seconds", wall}, {"runs_counted", counted}};
}

// Device bytes per particle assumed when sizing batches: hopper summaries report
// memory_bytes_per_particle of about 1200 for 200-sphere hoppers (the fixed-size
// bin arrays weigh in) and less for larger ones; a batch adds two ints per
// particle. The margin covers list capacity growth during the run.
constexpr double kBatchBytesPerParticle = 1536.0;

// Particles of a replica at set-up, at most: the fill before overlap deletion
// plus the base spheres.
double replica_particles_bound(const Scene& scene) {
  const HopperConfig& h = *scene.hopper;
  return static_cast<double>(h.fill) + h.width / h.base_spacing + 2.0;
}

// One `kdem study` run of the unfinished replicas: piles first, then the
// replicas alone (checkpoints) or in batches of equal dt and skin; it records
// each replica's outcome as it ends and what the run cost (execution.json).
class StudyRunner {
 public:
  explicit StudyRunner(const Study& st) : st_(st), start_(std::chrono::steady_clock::now()) {}

  // 0 when every replica ran (or failed on its own), 130 when interrupted.
  int run(const std::vector<const StudyReplica*>& todo) {
    std::vector<char> pile_ok;
    bool piles_needed = false;
    for (const StudyReplica* rep : todo) piles_needed = piles_needed || rep->pile >= 0;
    if (piles_needed && settle_piles(st_, pile_ok) == 130) return interrupted();
    // Replicas with a checkpoint (interrupted in a sequential run) run alone; the
    // others run in batches that share dt and skin and either fill their hoppers
    // or drain piles (a batch restores each replica's pile).
    std::vector<const StudyReplica*> fresh;
    for (const StudyReplica* rep : todo) {
      if (rep->pile >= 0 && !pile_ok[rep->pile]) {
        record(*rep, "its pile " + st_.piles[rep->pile].name + " failed (see its pile.json)");
        continue;
      }
      if (st_.batch_size != 1 && !fs::exists(fs::path(rep->scene.output.dir) / "checkpoint.h5")) {
        fresh.push_back(rep);
        continue;
      }
      if (run_alone(*rep) == 130) return interrupted();
    }
    for (const auto& [key, members] : batch_groups(fresh))
      for (const auto& batch : split_batches(members)) {
        const int code = batch.size() == 1 ? run_alone(*batch.front())  // a single run keeps its checkpoints
                                           : run_batch(batch, std::get<0>(key));
        if (code == 130) return interrupted();
      }
    return 0;
  }

  // execution.json: how the replicas ran, the plan against the actual cost.
  void write_execution(const nlohmann::json& plan, std::size_t replicas_run) const {
    const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
    nlohmann::json execution;
    execution["batch_size"] = st_.batch_size;
    execution["batch_memory_mb"] = st_.batch_memory_mb;
    execution["replicas_run"] = replicas_run;
    execution["replicas_alone"] = sequential_;
    execution["piles"] = st_.piles.size();
    execution["plan"] = plan;
    execution["actual"] = actual_cost(st_);
    if (!plan.is_null())
      std::fprintf(
          stderr, "[study] cost: planned %.3g particle-steps (%.2f h), actual %.3g particle-steps (%.2f h)\n",
          plan["particle_steps"].get<double>(), plan["wall_seconds"].get<double>() / 3600.0,
          execution["actual"]["particle_steps"].get<double>(),
          execution["actual"]["wall_seconds"].get<double>() / 3600.0);
    execution["share_settle"] = st_.share_settle;
    execution["batches"] = batches_;
    execution["batch_particle_steps_per_second"] = batch_wall_ > 0 ? batch_steps_ / batch_wall_ : 0.0;
    execution["wall_seconds"] = wall;
    write_file_atomic((fs::path(st_.out_dir) / "execution.json").string(), execution.dump(2) + "\n");
    std::fprintf(stderr, "[study] ran %zu replicas in %.1f s (%zu batches, %d alone, %d failed); analysing\n",
                 replicas_run, wall, batches_.size(), sequential_, failed_);
  }

 private:
  using BatchKey = std::tuple<double, double, bool>;  // dt, neighbour skin, drains a pile

  int interrupted() const {
    std::fprintf(stderr,
                 "[study] interrupted; finished replicas are kept. Continue with the same command.\n");
    return 130;
  }

  void record(const StudyReplica& rep, const std::string& error) {
    if (!error.empty()) {
      ++failed_;
      std::fprintf(stderr, "[study] replica %s failed: %s\n", rep.name.c_str(), error.c_str());
    }
    const fs::path dir = rep.scene.output.dir;
    std::error_code dir_ec;
    fs::create_directories(dir, dir_ec);
    write_file_atomic((dir / "replica.json").string(),
                      replica_record(rep, error.empty() ? "done" : "failed", error).dump(2) + "\n");
  }

  // One replica alone through run_hopper (checkpoints, resume); 130 when interrupted.
  int run_alone(const StudyReplica& rep) {
    ++sequential_;
    std::string what;
    for (const auto& [key, v] : rep.settings)
      what += (what.empty() ? "" : ", ") + short_name(key) + " " + unquote(v);
    std::fprintf(stderr, "[study] replica %s (%s)\n", rep.name.c_str(), what.c_str());
    const fs::path dir = rep.scene.output.dir;
    const bool resume = fs::exists(dir / "checkpoint.h5");
    int code = 0;
    std::string error;
    try {
      code = resume ? run_hopper(scene_from_checkpoint(dir.string()), true) : run_hopper(rep.scene, false);
    } catch (const InputError&) {
      throw;
    } catch (const std::exception& e) {  // a replica that failed does not stop the study
      error = e.what();
    }
    if (code == 130) return 130;
    record(rep, error);
    return 0;
  }

  // The fresh replicas grouped by (dt, skin, from a pile), in order of first appearance.
  static std::vector<std::pair<BatchKey, std::vector<const StudyReplica*>>> batch_groups(
      const std::vector<const StudyReplica*>& fresh) {
    std::vector<std::pair<BatchKey, std::vector<const StudyReplica*>>> groups;
    for (const StudyReplica* rep : fresh) {
      const BatchKey key{hopper_timestep(rep->scene), rep->scene.neighbor.skin, rep->pile >= 0};
      auto it = std::find_if(groups.begin(), groups.end(), [&](const auto& g) { return g.first == key; });
      if (it == groups.end())
        groups.push_back({key, {rep}});
      else
        it->second.push_back(rep);
    }
    return groups;
  }

  // A group cut into batches of study.batch_size (0: as many as fit the memory budget).
  std::vector<std::vector<const StudyReplica*>> split_batches(
      const std::vector<const StudyReplica*>& members) const {
    std::size_t cap = static_cast<std::size_t>(st_.batch_size);
    if (cap == 0) {
      double worst = 1;
      for (const StudyReplica* rep : members) worst = std::max(worst, replica_particles_bound(rep->scene));
      const double fit =
          static_cast<double>(st_.batch_memory_mb) * 1048576.0 / (worst * kBatchBytesPerParticle);
      cap = static_cast<std::size_t>(std::max(1.0, std::floor(fit)));
    }
    std::vector<std::vector<const StudyReplica*>> out;
    for (std::size_t b0 = 0; b0 < members.size(); b0 += cap)
      out.emplace_back(members.begin() + b0, members.begin() + std::min(members.size(), b0 + cap));
    return out;
  }

  // One batch as replicas of one engine; on a simulation error its unfinished
  // replicas run again alone, so that only the failing one fails.
  int run_batch(const std::vector<const StudyReplica*>& batch, double dt) {
    std::vector<Scene> scenes;
    std::string names;
    for (const StudyReplica* rep : batch) {
      scenes.push_back(rep->scene);
      names += (names.empty() ? "" : ", ") + rep->name;
    }
    std::fprintf(stderr, "[study] batch of %zu replicas (dt %g): %s\n", batch.size(), dt, names.c_str());
    std::vector<char> finished(batch.size(), 0);
    BatchStats stats;
    int code = 0;
    std::string error;
    try {
      code = run_hopper_batch(scenes, &stats, [&](std::size_t k) {
        finished[k] = 1;
        record(*batch[k], "");
      });
    } catch (const InputError&) {
      throw;
    } catch (const std::exception& e) {
      error = e.what();
    }
    if (code == 130) return 130;
    nlohmann::json entry;
    entry["replicas"] = batch.size();
    entry["dt"] = dt;
    if (error.empty()) {
      entry["steps"] = stats.steps;
      entry["list_builds"] = stats.list_builds;
      entry["particle_steps"] = stats.particle_steps;
      entry["wall_seconds"] = stats.wall_seconds;
      entry["particle_steps_per_second"] =
          stats.wall_seconds > 0 ? stats.particle_steps / stats.wall_seconds : 0.0;
      batch_steps_ += stats.particle_steps;
      batch_wall_ += stats.wall_seconds;
      std::fprintf(stderr, "[study] batch done: %.3g particle-steps/s over %.1f s\n",
                   entry["particle_steps_per_second"].get<double>(), stats.wall_seconds);
    } else {
      entry["error"] = error;
      std::fprintf(stderr, "[study] batch failed (%s); running its unfinished replicas one after another\n",
                   error.c_str());
      for (std::size_t k = 0; k < batch.size(); ++k)
        if (!finished[k] && run_alone(*batch[k]) == 130) return 130;
    }
    batches_.push_back(entry);
    return 0;
  }

  const Study& st_;
  const std::chrono::steady_clock::time_point start_;
  int failed_ = 0, sequential_ = 0;
  nlohmann::json batches_ = nlohmann::json::array();
  double batch_steps_ = 0, batch_wall_ = 0;
};

}  // namespace

int run_study(const Study& st) {
  std::error_code ec;
  fs::create_directories(fs::path(st.out_dir) / "replicas", ec);
  if (ec) throw InputError("output.dir '" + st.out_dir + "' cannot be created: " + ec.message());
  forget_stale_piles(st);
  int done = 0;
  std::vector<const StudyReplica*> todo;
  for (const auto& rep : st.replicas) {
    if (replica_finished(rep))
      ++done;
    else
      todo.push_back(&rep);
  }
  std::fprintf(stderr, "[study] %s: %zu replicas (%zu axes), %d already finished, %zu to run -> %s\n",
               st.name.c_str(), st.replicas.size(), st.axes.size(), done, todo.size(), st.out_dir.c_str());
  // The cost plan of what is left to run, set against the actual in execution.json.
  const nlohmann::json plan = todo.empty() ? nlohmann::json(nullptr) : make_study_plan(st, false);
  if (!todo.empty())
    std::fprintf(
        stderr,
        "[study] plan: %.3g particle-steps, %.2f h on this build for all %zu replicas (kdem study --plan)\n",
        plan["particle_steps"].get<double>(), plan["wall_seconds"].get<double>() / 3600.0,
        st.replicas.size());
  StudyRunner runner(st);
  if (runner.run(todo) == 130) return 130;
  runner.write_execution(plan, todo.size());
  analyse_study(st, runtime_info());
  return 0;
}

}  // namespace kdem
