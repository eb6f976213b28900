// `kdem study`: resumable replica runs (shared piles first) and the study's
// analysis. Rank 0 cuts the unfinished work into units (piles, replicas alone,
// batches) that deal_units hands to the job's ranks (one process: in order);
// --shard runs a deterministic part, --analyse the analysis alone
// (docs/cluster.md). The spec is read by src/study/study_spec.cpp.
#include "kdem/study.hpp"

#include <unistd.h>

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
#include "kdem/cluster.hpp"
#include "kdem/fits.hpp"
#include "kdem/h5.hpp"
#include "kdem/hopper.hpp"
#include "kdem/io.hpp"
#include "kdem/run.hpp"
#include "kdem/scripts.hpp"
#include "study/status.hpp"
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
  // Checked once here, so that a later start compares the stamp instead of
  // reading every finished run.h5 again.
  const fs::path run = fs::path(rep.scene.output.dir) / "run.h5";
  if (status == "done" && h5::check_seal(run.string()).ok) j["run_h5"] = output_stamp(run);
  return j;
}

// Piles settled with keys the study no longer has (an edited base scene) settle
// again, and what their members drained is stale: their records and
// checkpoints go before the study counts what is finished. Only the piles
// marked in `in_scope` (a shard's own) are looked at.
void forget_stale_piles(const Study& st, const std::vector<char>& in_scope) {
  for (std::size_t k = 0; k < st.piles.size(); ++k) {
    const StudyPile& pile = st.piles[k];
    if (!in_scope[k] || !pile_recorded_done(pile)) continue;
    const fs::path dir = pile.scene.output.dir;
    const std::string why = pile_problem(pile);
    if (why.empty()) continue;
    std::fprintf(stderr, "[study] pile %s settles again (%s/settled.h5: %s); its %zu replicas drain again\n",
                 pile.name.c_str(), dir.string().c_str(), why.c_str(), pile.members.size());
    std::error_code ec;
    fs::remove(dir / "pile.json", ec);
    for (const int m : pile.members) {
      const fs::path rdir = st.replicas[static_cast<std::size_t>(m)].scene.output.dir;
      fs::remove(rdir / "replica.json", ec);
      remove_checkpoints(rdir.string());
    }
  }
}

// Whether the run in `dir` goes on from a checkpoint. One whose checkpoints are
// all damaged starts again (its outputs are made again, bit for bit), saying so.
bool resumable(const fs::path& dir) {
  if (!has_checkpoint(dir.string())) return false;
  const std::string problem = checkpoint_problem(dir.string());
  if (problem.empty()) return true;
  std::fprintf(stderr, "[study] %s starts again: %s\n", dir.string().c_str(), problem.c_str());
  remove_checkpoints(dir.string());
  return false;
}

// Settles one pile (with checkpoints, so an interrupted one continues) and
// records the outcome in its pile.json, where the replicas that drain it look.
// Returns 130 when interrupted.
int settle_pile(const StudyPile& pile) {
  const fs::path dir = pile.scene.output.dir;
  std::fprintf(stderr, "[study] pile %s (%zu replicas drain it)\n", pile.name.c_str(), pile.members.size());
  std::string error;
  int code = 0;
  try {
    code = resumable(dir) ? run_hopper(scene_from_checkpoint(dir.string()), true)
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
  // Checked once here, so that later starts read only the pile's keys.
  if (error.empty() && h5::check_seal((dir / "settled.h5").string()).ok)
    j["settled_h5"] = output_stamp(dir / "settled.h5");
  if (!error.empty()) {
    j["error"] = error;
    std::fprintf(stderr, "[study] pile %s failed: %s\n", pile.name.c_str(), error.c_str());
  }
  std::error_code ec;
  fs::create_directories(dir, ec);
  write_file_atomic((dir / "pile.json").string(), j.dump(2) + "\n");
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
// plus the base spheres (every row of a deep base).
double replica_particles_bound(const Scene& scene) {
  const HopperConfig& h = *scene.hopper;
  return static_cast<double>(h.fill) + hopper_base_count(h);
}

// One work unit of a study run, as rank 0 deals it: a pile to settle, a
// replica to run alone (checkpoints, resume) or a batch of replicas in one engine.
struct StudyUnit {
  std::string kind;  // "pile", "alone" or "batch"
  int pile = -1;
  std::vector<int> replicas;
  double dt = 0;
};

nlohmann::json unit_json(const StudyUnit& u) {
  return {{"kind", u.kind}, {"pile", u.pile}, {"replicas", u.replicas}, {"dt", u.dt}};
}
StudyUnit unit_from_json(const nlohmann::json& j) {
  StudyUnit u;
  u.kind = j.at("kind").get<std::string>();
  u.pile = j.at("pile").get<int>();
  u.replicas = j.at("replicas").get<std::vector<int>>();
  u.dt = j.at("dt").get<double>();
  return u;
}

// The units of one study run and what each needs first (the piles it drains).
struct StudyWork {
  std::vector<StudyUnit> units;
  std::vector<std::vector<int>> needs;
};

// Runs units on this rank; each unit's report (JSON text) goes to rank 0, which
// writes execution.json from them. Every replica's record (replica.json) is
// written here, by the rank that ran it.
class UnitRunner {
 public:
  UnitRunner(const Study& st, const Job& job) : st_(st), job_(job) {}

  UnitOutcome run(const StudyUnit& u) {
    // A stop signal between two units (the handlers stay for the process): run no more.
    if (stop_requested()) return {nlohmann::json{{"kind", u.kind}, {"stopped", true}}.dump(), true};
    const auto t0 = std::chrono::steady_clock::now();
    nlohmann::json report = {{"kind", u.kind}, {"alone", 0}, {"failed", 0}};
    int code = 0;
    if (u.kind == "pile") {
      code = settle_pile(st_.piles[static_cast<std::size_t>(u.pile)]);
    } else {
      std::vector<const StudyReplica*> ready;
      std::map<int, bool> pile_ok;  // each pile's settled.h5 checked once, not once per member
      for (const int r : u.replicas) {
        const StudyReplica& rep = st_.replicas[static_cast<std::size_t>(r)];
        if (rep.pile >= 0 && !pile_ok.count(rep.pile))
          pile_ok[rep.pile] = pile_finished(st_.piles[static_cast<std::size_t>(rep.pile)]);
        if (rep.pile >= 0 && !pile_ok[rep.pile])
          record(rep,
                 "its pile " + st_.piles[static_cast<std::size_t>(rep.pile)].name +
                     " failed (see its pile.json)",
                 report);
        else
          ready.push_back(&rep);
      }
      if (ready.size() == 1)  // alone, or all that is left of a batch: a single run keeps its checkpoints
        code = run_alone(*ready.front(), report);
      else if (!ready.empty())
        code = run_batch(ready, u.dt, report);
    }
    report["replicas"] = u.replicas.size();
    report["rank"] = job_.rank();
    report["seconds"] = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    return {report.dump(), code == 130};
  }

 private:
  void record(const StudyReplica& rep, const std::string& error, nlohmann::json& report) {
    if (!error.empty()) {
      report["failed"] = report["failed"].get<int>() + 1;
      std::fprintf(stderr, "[study] replica %s failed: %s\n", rep.name.c_str(), error.c_str());
    }
    const fs::path dir = rep.scene.output.dir;
    std::error_code dir_ec;
    fs::create_directories(dir, dir_ec);
    write_file_atomic((dir / "replica.json").string(),
                      replica_record(rep, error.empty() ? "done" : "failed", error).dump(2) + "\n");
  }

  // One replica alone through run_hopper (checkpoints, resume); 130 when interrupted.
  int run_alone(const StudyReplica& rep, nlohmann::json& report) {
    report["alone"] = report["alone"].get<int>() + 1;
    std::string what;
    for (const auto& [key, v] : rep.settings)
      what += (what.empty() ? "" : ", ") + short_name(key) + " " + unquote(v);
    std::fprintf(stderr, "[study%s] replica %s (%s)\n", rank_tag().c_str(), rep.name.c_str(), what.c_str());
    const fs::path dir = rep.scene.output.dir;
    const bool resume = resumable(dir);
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
    record(rep, error, report);
    return 0;
  }

  // One batch as replicas of one engine; on a simulation error its unfinished
  // replicas run again alone, so that only the failing one fails.
  int run_batch(const std::vector<const StudyReplica*>& batch, double dt, nlohmann::json& report) {
    std::vector<Scene> scenes;
    std::string names;
    for (const StudyReplica* rep : batch) {
      scenes.push_back(rep->scene);
      names += (names.empty() ? "" : ", ") + rep->name;
    }
    std::fprintf(stderr, "[study%s] batch of %zu replicas (dt %g): %s\n", rank_tag().c_str(), batch.size(),
                 dt, names.c_str());
    std::vector<char> finished(batch.size(), 0);
    BatchStats stats;
    int code = 0;
    std::string error;
    try {
      code = run_hopper_batch(scenes, &stats, [&](std::size_t k) {
        finished[k] = 1;
        record(*batch[k], "", report);
      });
    } catch (const InputError&) {
      throw;
    } catch (const std::exception& e) {
      error = e.what();
    }
    if (code == 130) return 130;
    nlohmann::json entry = {{"replicas", batch.size()}, {"dt", dt}};
    if (error.empty()) {
      entry["steps"] = stats.steps;
      entry["list_builds"] = stats.list_builds;
      entry["particle_steps"] = stats.particle_steps;
      entry["wall_seconds"] = stats.wall_seconds;
      entry["particle_steps_per_second"] =
          stats.wall_seconds > 0 ? stats.particle_steps / stats.wall_seconds : 0.0;
      std::fprintf(stderr, "[study%s] batch done: %.3g particle-steps/s over %.1f s\n", rank_tag().c_str(),
                   entry["particle_steps_per_second"].get<double>(), stats.wall_seconds);
    } else {
      entry["error"] = error;
      std::fprintf(stderr, "[study] batch failed (%s); running its unfinished replicas one after another\n",
                   error.c_str());
      for (std::size_t k = 0; k < batch.size(); ++k)
        if (!finished[k] && run_alone(*batch[k], report) == 130) return 130;
    }
    report["batch"] = entry;
    return 0;
  }

  std::string rank_tag() const { return job_.size() > 1 ? " rank " + std::to_string(job_.rank()) : ""; }

  const Study& st_;
  const Job& job_;
};

using BatchKey = std::tuple<double, double, bool>;  // dt, neighbour skin, drains a pile

// The fresh replicas grouped by (dt, skin, from a pile), in order of first appearance.
std::vector<std::pair<BatchKey, std::vector<const StudyReplica*>>> batch_groups(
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

// On a host backend a replica bound for more particles than this per thread
// (replica_particles_bound) runs alone (auto batch size): where one replica keeps
// the threads busy, batching costs. Measured with bench/ensemble_ladder.py on 2
// threads, seed-size drains (45,000 filled, 10^4 kept) over 2 tau: batches of 8
// and 18 at 0.86x and 0.80x of alone with each replica rebuilding alone (issue
// 38; 0.79x and 0.65x when one list was rebuilt for all). Smaller replicas gain
// from the shared launches: 8 hoppers of 300 ran 5x faster as one batch,
// studies/quick.toml's 24 of 3000 2.7x (bench/README.md, docs/study.md).
constexpr double kHostAloneParticlesPerThread = 4096.0;

// Replicas per batch: those that fit batch_memory_mb; 1 on a host backend for
// replicas that fill its threads alone.
std::size_t auto_batch_cap(const Study& st, const std::vector<const StudyReplica*>& members,
                           const RuntimeInfo& info) {
  double worst = 1;
  for (const StudyReplica* rep : members) worst = std::max(worst, replica_particles_bound(rep->scene));
  if (info.host_backend && worst > std::max(1, info.threads) * kHostAloneParticlesPerThread) return 1;
  const double fit = static_cast<double>(st.batch_memory_mb) * 1048576.0 / (worst * kBatchBytesPerParticle);
  return static_cast<std::size_t>(std::max(1.0, std::floor(fit)));
}

// A group cut into batches: of study.batch_size; or (batch_size 0) as few as
// auto_batch_cap allows, but at least one per rank, so that every rank of a job
// has a batch; the sizes then differ by at most one.
std::vector<std::vector<const StudyReplica*>> split_batches(const Study& st,
                                                            const std::vector<const StudyReplica*>& members,
                                                            int ranks, const RuntimeInfo& info) {
  const std::size_t n = members.size();
  std::size_t count = 0;
  if (st.batch_size > 0) {
    count = (n + static_cast<std::size_t>(st.batch_size) - 1) / static_cast<std::size_t>(st.batch_size);
  } else {
    const std::size_t cap = auto_batch_cap(st, members, info);
    count = std::max((n + cap - 1) / cap, std::min(n, static_cast<std::size_t>(std::max(1, ranks))));
  }
  std::vector<std::vector<const StudyReplica*>> out;
  std::size_t begin = 0;
  for (std::size_t b = 0; b < count; ++b) {
    const std::size_t size = st.batch_size > 0 ? std::min(n - begin, static_cast<std::size_t>(st.batch_size))
                                               : n / count + (b < n % count);
    out.emplace_back(members.begin() + static_cast<std::ptrdiff_t>(begin),
                     members.begin() + static_cast<std::ptrdiff_t>(begin + size));
    begin += size;
  }
  return out;
}

// The units of the unfinished replicas `todo`: their unsettled piles first,
// then the replicas with a checkpoint (interrupted alone) and those of
// batch_size 1 alone, then the others in batches that share dt and skin and
// either fill their hoppers or drain piles (a batch restores each replica's pile).
// `info` (read once per plan): the backend and threads that auto batch sizes.
StudyWork plan_units(const Study& st, const std::vector<const StudyReplica*>& todo, int ranks,
                     const RuntimeInfo& info) {
  StudyWork w;
  std::map<int, int> pile_unit;  // pile -> its unit
  for (const StudyReplica* rep : todo)
    if (rep->pile >= 0 && !pile_unit.count(rep->pile) &&
        !pile_finished(st.piles[static_cast<std::size_t>(rep->pile)]))
      pile_unit[rep->pile] = -1;
  for (auto& [pile, unit] : pile_unit) {
    unit = static_cast<int>(w.units.size());
    w.units.push_back({"pile", pile, {}, 0.0});
    w.needs.emplace_back();
  }
  auto add = [&](StudyUnit u) {
    std::set<int> needs;
    for (const int r : u.replicas)
      if (const int p = st.replicas[static_cast<std::size_t>(r)].pile; p >= 0 && pile_unit.count(p))
        needs.insert(pile_unit[p]);
    w.units.push_back(std::move(u));
    w.needs.emplace_back(needs.begin(), needs.end());
  };
  std::vector<const StudyReplica*> fresh;
  for (const StudyReplica* rep : todo) {
    if (st.batch_size != 1 && !has_checkpoint(rep->scene.output.dir))
      fresh.push_back(rep);
    else
      add({"alone", -1, {rep->index}, hopper_timestep(rep->scene)});
  }
  for (const auto& [key, members] : batch_groups(fresh))
    for (const auto& batch : split_batches(st, members, ranks, info)) {
      StudyUnit u{
          batch.size() == 1 ? "alone" : "batch", -1, {}, std::get<0>(key)};  // one alone keeps checkpoints
      for (const StudyReplica* rep : batch) u.replicas.push_back(rep->index);
      add(std::move(u));
    }
  return w;
}

// execution.json (or, for a shard, execution-shard-K-of-N.json): how the
// replicas ran, on which ranks, and the plan against the actual cost.
void write_execution(const Study& st, const Job& job, const StudyRunOptions& opt, const nlohmann::json& plan,
                     const StudyWork& work, const DealtUnits& dealt, std::size_t replicas_run, double wall) {
  nlohmann::json execution, units = nlohmann::json::array(), batches = nlohmann::json::array();
  int alone = 0, failed = 0;
  double batch_steps = 0, batch_wall = 0;
  for (std::size_t u = 0; u < work.units.size(); ++u) {
    if (dealt.reports[u].empty()) continue;
    const nlohmann::json r = nlohmann::json::parse(dealt.reports[u]);
    alone += r.value("alone", 0);
    failed += r.value("failed", 0);
    units.push_back({{"kind", r["kind"]},
                     {"replicas", r["replicas"]},
                     {"rank", dealt.ran_on[u]},
                     {"seconds", r["seconds"]}});
    if (!r.contains("batch")) continue;
    nlohmann::json b = r["batch"];
    b["rank"] = dealt.ran_on[u];
    batch_steps += b.value("particle_steps", 0.0);
    batch_wall += b.value("wall_seconds", 0.0);
    batches.push_back(b);
  }
  execution["batch_size"] = st.batch_size;
  execution["batch_memory_mb"] = st.batch_memory_mb;
  execution["replicas_run"] = replicas_run;
  execution["replicas_alone"] = alone;
  execution["piles"] = st.piles.size();
  execution["plan"] = plan;
  execution["actual"] = actual_cost(st);
  if (!plan.is_null())
    std::fprintf(stderr,
                 "[study] cost: planned %.3g particle-steps (%.2f h), actual %.3g particle-steps (%.2f h)\n",
                 plan["particle_steps"].get<double>(), plan["wall_seconds"].get<double>() / 3600.0,
                 execution["actual"]["particle_steps"].get<double>(),
                 execution["actual"]["wall_seconds"].get<double>() / 3600.0);
  execution["share_settle"] = st.share_settle;
  execution["batches"] = batches;
  execution["batch_particle_steps_per_second"] = batch_wall > 0 ? batch_steps / batch_wall : 0.0;
  execution["ranks"] = job.size();
  execution["mpi"] = job.mpi();
  execution["units"] = units;
  execution["wait_seconds_per_rank"] = dealt.wait_seconds;
  if (opt.sharded) execution["shard"] = {{"index", opt.shard}, {"count", opt.shards}};
  execution["wall_seconds"] = wall;
  const std::string file = opt.sharded ? "execution-shard-" + std::to_string(opt.shard) + "-of-" +
                                             std::to_string(opt.shards) + ".json"
                                       : "execution.json";
  write_file_atomic((fs::path(st.out_dir) / file).string(), execution.dump(2) + "\n");
  std::fprintf(stderr, "[study] ran %zu replicas in %.1f s (%zu batches, %d alone, %d failed, %d rank(s))\n",
               replicas_run, wall, batches.size(), alone, failed, job.size());
}

// --- one study directory, one job (docs/cluster.md) ------------------------------

// Who holds the study directory's locks, as their files describe them (this
// process left out: a shard refused for another split holds its own lock).
std::string lock_holders(const fs::path& out) {
  std::string who;
  const std::string self = "pid " + std::to_string(::getpid()) + " ";
  auto add = [&](const fs::path& file) {
    const std::string text = read_text_file(file.string());
    if (!text.empty() && text.rfind(self, 0) != 0) who += "\n  " + text.substr(0, text.find('\n'));
  };
  add(out / "study.lock");
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(out, ec)) {
    const std::string name = e.path().filename().string();
    if (name.rfind("shard-", 0) == 0 && name.size() > 5 && e.path().extension() == ".lock")
      if (!FileLock::try_take(e.path().string(), FileLock::Kind::Exclusive)) add(e.path());
  }
  return who.empty() ? " (holder unknown)" : who;
}

// Keeps other processes out of the study directory while this one works in it:
// the whole study and --analyse hold OUT/study.lock exclusively; a shard holds it
// shared, OUT/shard-K-of-N.lock exclusively and OUT/shards-of-N.lock shared, so
// that only shards of one split run side by side. The kernel drops the locks
// when the process ends, however it ends.
std::vector<FileLock> lock_study_dir(const Study& st, const StudyRunOptions& opt, const Job& job) {
  const fs::path out = st.out_dir;
  std::string what = process_description() + ": kdem study " + st.source;
  if (opt.sharded) what += " --shard " + std::to_string(opt.shard) + "/" + std::to_string(opt.shards);
  if (opt.analyse_only) what += " --analyse";
  if (job.mpi()) what += " (rank 0 of an MPI job of " + std::to_string(job.size()) + ")";
  auto refuse = [&](const std::string& why) {
    return InputError(
        "study directory '" + st.out_dir + "' is in use by another kdem process" + why +
        "\nA study directory takes one job at a time: its ranks under mpirun, or shards of one "
        "split (--shard K/N with the same N). Wait for that job to end or stop it (its locks go "
        "with it), then run this command again; finished replicas are kept (docs/cluster.md).");
  };
  std::vector<FileLock> locks;
  auto take = [&](const fs::path& file, FileLock::Kind kind) {
    auto lock = FileLock::try_take(file.string(), kind);
    if (!lock) throw refuse(lock_holders(out));
    locks.push_back(std::move(*lock));
  };
  if (!opt.sharded) {
    take(out / "study.lock", FileLock::Kind::Exclusive);
    locks.back().describe(what);
    return locks;
  }
  take(out / "study.lock", FileLock::Kind::Shared);
  take(out / ("shard-" + std::to_string(opt.shard) + "-of-" + std::to_string(opt.shards) + ".lock"),
       FileLock::Kind::Exclusive);
  locks.back().describe(what);
  take(out / ("shards-of-" + std::to_string(opt.shards) + ".lock"), FileLock::Kind::Shared);
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(out, ec)) {
    const std::string name = e.path().filename().string();
    if (name.rfind("shards-of-", 0) != 0 || name == "shards-of-" + std::to_string(opt.shards) + ".lock")
      continue;
    if (!FileLock::try_take(e.path().string(), FileLock::Kind::Exclusive))
      throw refuse(" (shards of another split, " + name.substr(10, name.size() - 15) +
                   " shards, are running):" + lock_holders(out));
  }
  return locks;
}

// The replicas of shard K of N: piles go whole (with every member) to one shard;
// the groups are balanced by their estimated particle-steps. Depends only on the
// study file, so every shard of a job array computes the same split.
std::vector<char> shard_replicas(const Study& st, const StudyRunOptions& opt) {
  std::vector<char> in(st.replicas.size(), 1);
  if (!opt.sharded) return in;
  const StudyCosts costs = estimate_study_costs(st);
  std::vector<std::vector<int>> groups;
  std::vector<double> group_cost;
  std::vector<int> group_of_pile(st.piles.size(), -1);
  for (const StudyReplica& rep : st.replicas) {
    const auto pile = static_cast<std::size_t>(rep.pile);
    int g = rep.pile >= 0 ? group_of_pile[pile] : -1;
    if (g < 0) {
      g = static_cast<int>(groups.size());
      groups.emplace_back();
      group_cost.push_back(rep.pile >= 0 ? costs.pile[pile] : 0.0);
      if (rep.pile >= 0) group_of_pile[pile] = g;
    }
    groups[static_cast<std::size_t>(g)].push_back(rep.index);
    group_cost[static_cast<std::size_t>(g)] += costs.replica[static_cast<std::size_t>(rep.index)];
  }
  const std::vector<int> shard = balance_shards(group_cost, opt.shards);
  for (std::size_t g = 0; g < groups.size(); ++g)
    for (const int r : groups[g]) in[static_cast<std::size_t>(r)] = shard[g] == opt.shard;
  return in;
}

// `kdem study --analyse`: the analysis of a study whose shards have all ended.
int analyse_only(const Study& st, const Job& job) {
  if (job.rank() != 0) return 0;
  std::error_code dir_ec;
  fs::create_directories(st.out_dir, dir_ec);
  const auto locks = lock_study_dir(st, {}, job);
  adopt_indexed_folders(st, std::vector<char>(st.replicas.size(), 1));
  std::vector<std::string> missing;
  for (const StudyReplica& rep : st.replicas)
    if (recorded_status(rep).empty()) missing.push_back(rep.name);
  if (!missing.empty()) {
    std::string list;
    for (std::size_t k = 0; k < missing.size() && k < 5; ++k) list += (k ? ", " : "") + missing[k];
    throw InputError("kdem study --analyse: " + std::to_string(missing.size()) + " of " +
                     std::to_string(st.replicas.size()) + " replicas of '" + st.out_dir + "' have not run (" +
                     list + (missing.size() > 5 ? ", ..." : "") +
                     "): run the shards that are missing (or `kdem study " + st.source +
                     "` to run them here), then --analyse again");
  }
  nlohmann::json shards = nlohmann::json::object();
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(st.out_dir, ec)) {
    const std::string name = e.path().filename().string();
    if (name.rfind("execution-shard-", 0) == 0 && e.path().extension() == ".json")
      shards[name] = nlohmann::json::parse(read_text_file(e.path().string()));
  }
  if (!shards.empty())
    write_file_atomic((fs::path(st.out_dir) / "execution.json").string(),
                      nlohmann::json{{"shards", shards}}.dump(2) + "\n");
  analyse_study(st, runtime_info());
  return 0;
}

// Rank 0's part before any unit runs: the lock, the replicas left to run, the
// plan and the units, as the text every rank receives.
std::string prepare_study_run(const Study& st, const Job& job, const StudyRunOptions& opt,
                              std::vector<FileLock>& locks, nlohmann::json& plan, std::size_t& to_run) {
  std::error_code ec;
  fs::create_directories(fs::path(st.out_dir) / "replicas", ec);
  if (ec) throw InputError("output.dir '" + st.out_dir + "' cannot be created: " + ec.message());
  locks = lock_study_dir(st, opt, job);
  const std::vector<char> in_shard = shard_replicas(st, opt);
  adopt_indexed_folders(st, in_shard);
  std::vector<char> pile_in(st.piles.size(), 0);
  for (const auto& rep : st.replicas)
    if (rep.pile >= 0 && in_shard[static_cast<std::size_t>(rep.index)])
      pile_in[static_cast<std::size_t>(rep.pile)] = 1;
  forget_stale_piles(st, pile_in);
  int done = 0, in = 0;
  std::vector<const StudyReplica*> todo;
  for (const auto& rep : st.replicas) {
    if (!in_shard[static_cast<std::size_t>(rep.index)]) continue;
    ++in;
    if (replica_finished(rep))
      ++done;
    else
      todo.push_back(&rep);
  }
  std::string scope = opt.sharded
                          ? " of shard " + std::to_string(opt.shard) + "/" + std::to_string(opt.shards) +
                                " (" + std::to_string(in) + " of " + std::to_string(st.replicas.size()) + ")"
                          : "";
  const std::string on = job.size() > 1 ? " on " + std::to_string(job.size()) + " ranks" : "";
  std::fprintf(stderr, "[study] %s: %zu replicas (%zu axes)%s, %d already finished, %zu to run -> %s%s\n",
               st.name.c_str(), st.replicas.size(), st.axes.size(), scope.c_str(), done, todo.size(),
               st.out_dir.c_str(), on.c_str());
  // The cost plan of what is left to run, set against the actual in execution.json.
  plan = todo.empty() ? nlohmann::json(nullptr) : make_study_plan(st, false);
  if (!todo.empty())
    std::fprintf(
        stderr,
        "[study] plan: %.3g particle-steps, %.2f h on this build for what is left of the study (%d of %zu "
        "replicas and %d of %zu piles done; kdem study --plan)\n",
        plan["particle_steps"].get<double>(), plan["wall_seconds"].get<double>() / 3600.0,
        plan["replicas_done"].get<int>(), st.replicas.size(), plan["piles_done"].get<int>(), st.piles.size());
  to_run = todo.size();
  const StudyWork work = plan_units(st, todo, job.size() - (job.root_works() ? 0 : 1), runtime_info());
  nlohmann::json units = nlohmann::json::array();
  for (const StudyUnit& u : work.units) units.push_back(unit_json(u));
  return nlohmann::json{{"units", units}, {"needs", work.needs}, {"replicas", st.replicas.size()}}.dump();
}

}  // namespace

int run_study(const Study& st, const Job& job, const StudyRunOptions& opt) {
  if (opt.analyse_only) return analyse_only(st, job);
  const auto start = std::chrono::steady_clock::now();
  std::vector<FileLock> locks;
  nlohmann::json plan;
  std::size_t to_run = 0;
  std::string text;
  if (job.rank() == 0) {
    try {
      text = prepare_study_run(st, job, opt, locks, plan, to_run);
    } catch (const InputError& e) {
      if (job.size() == 1) throw;
      text = nlohmann::json{{"error", e.what()}}.dump();
    }
  }
  job.broadcast(text);
  const nlohmann::json j = nlohmann::json::parse(text);
  if (j.contains("error")) {
    if (job.rank() == 0) throw InputError(j["error"].get<std::string>());
    return 0;  // rank 0 says why, and ends the job with exit code 2
  }
  if (j["replicas"].get<std::size_t>() != st.replicas.size())
    throw InputError(
        "rank " + std::to_string(job.rank()) + " reads " + std::to_string(st.replicas.size()) +
        " replicas from " + st.source + ", rank 0 " + j["replicas"].dump() +
        ": every rank must read the same study file (a shared filesystem, unchanged while it starts)");
  StudyWork work;
  for (const auto& u : j["units"]) work.units.push_back(unit_from_json(u));
  work.needs = j["needs"].get<std::vector<std::vector<int>>>();
  UnitRunner runner(st, job);
  const DealtUnits dealt =
      deal_units(job, work.needs, [&](int u) { return runner.run(work.units[static_cast<std::size_t>(u)]); });
  if (dealt.interrupted) {
    if (job.rank() == 0)
      std::fprintf(stderr,
                   "[study] interrupted; finished replicas are kept. Continue with the same command.\n");
    if (job.size() > 1) job.leave(130);  // the job is ending: no rank waits for the others
    return 130;
  }
  if (job.rank() != 0) return 0;
  write_execution(st, job, opt, plan, work, dealt, to_run,
                  std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
  if (opt.sharded) {
    std::fprintf(
        stderr,
        "[study] shard %d/%d done; once every shard is, `kdem study %s --analyse` writes the analysis\n",
        opt.shard, opt.shards, st.source.c_str());
    return 0;
  }
  std::fprintf(stderr, "[study] analysing\n");
  analyse_study(st, runtime_info());
  return 0;
}

}  // namespace kdem
