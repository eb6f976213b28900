// `kdem study`: a base hopper scene plus sweep axes, expanded to replicas, run
// (resumably), and analysed into the study's tables and figures (docs/study.md).
#pragma once

#include <cstdint>
#include <nlohmann/json_fwd.hpp>
#include <string>
#include <utility>
#include <vector>

#include "kdem/runtime_info.hpp"
#include "kdem/scene.hpp"

namespace kdem {

class Job;  // include/kdem/cluster.hpp

// One sweep axis: a scene key (section.key) and its values as TOML literals.
struct StudyAxis {
  std::string key;
  std::vector<std::string> values;
};

struct StudyReplica {
  int index = 0;
  std::string name;                                           // folder name under OUT/replicas
  std::vector<std::pair<std::string, std::string>> settings;  // axis key -> TOML literal
  std::vector<std::string> overrides;                         // every override that makes its scene
  Scene scene;                                                // output.dir = OUT/replicas/<name>
  int pile = -1;                                              // its shared pile in Study::piles (-1: none)
};

// A filled and settled pile that the replicas differing only in the opening
// share (study.share_settle): settled without the base, written to
// OUT/piles/<name>/settled.h5, drained by each member with its own base.
struct StudyPile {
  std::string name;
  std::vector<std::string> overrides;  // the members' scene without the opening, settle_only
  Scene scene;                         // output.dir = OUT/piles/<name>
  std::vector<int> members;            // replica indices
};

struct Study {
  std::string source;  // the study file ("<...>" for embedded text)
  std::string name;
  std::string base_path;                    // base scene file ("" = the embedded default hopper)
  std::vector<std::string> base_overrides;  // [scene] table and --set keys of the scene
  std::vector<StudyAxis> axes;              // in key order
  // study.zip: axes that step together (their k-th values make one point)
  // instead of spanning a product; empty: every axis is its own dimension.
  std::vector<std::string> zip;
  std::string out_dir;
  std::vector<StudyReplica> replicas;
  bool share_settle = true;
  std::vector<StudyPile> piles;  // with share_settle
  // How unfinished replicas run (docs/study.md, "Execution"): batch_size 1 one
  // after another with checkpoints; n > 1 batches of at most n replicas in one
  // engine; 0 as many as fit batch_memory_mb (estimated). Not part of any
  // replica's scene, so changing them never reruns a finished replica.
  int batch_size = 0;
  std::int64_t batch_memory_mb = 2048;
};

// Parses a study file with `--set` overrides: keys study.*, sweep.*, scene.* and
// output.* address the study file; any other section.key is a base-scene key for
// every replica (as scene.section.key). Every replica's scene is parsed and checked
// up front, so a bad key or value fails before anything runs (InputError).
Study load_study(const std::string& path, const std::vector<std::string>& overrides);
Study load_study_text(const std::string& text, const std::string& source, const std::string& dir,
                      const std::vector<std::string>& overrides);

// The estimated particle-steps of each pile and replica (the plan's model,
// without its calibration run): what --shard balances.
struct StudyCosts {
  std::vector<double> pile, replica;
};
StudyCosts estimate_study_costs(const Study& study);

// How `kdem study` runs (docs/cluster.md): the whole study, or with --shard K/N
// only the K-th of N deterministic shards of its replicas (no analysis), or with
// --analyse only the analysis, once every replica is done.
struct StudyRunOptions {
  bool sharded = false;
  int shard = 0, shards = 1;
  bool analyse_only = false;
};

// Runs the replicas that are not finished (a finished one has OUT/replicas/<name>/
// replica.json with status "done" for the same overrides; one interrupted in a
// sequential run continues from its checkpoint, one interrupted in a batch starts
// again), in batches of equal dt, then analyses everything into OUT. Returns the
// process exit code: 0, or 130 when interrupted (finished replicas are kept).
// Under an MPI job (`job`, include/kdem/cluster.hpp) every rank calls it: rank 0
// plans the batches and deals them to the ranks as they ask; only rank 0 writes
// study.json and the analysis.
int run_study(const Study& study, const Job& job, const StudyRunOptions& options);

// The cost plan (docs/study.md, "Cost plan"): replicas, piles, batches and the
// estimated particle-steps and wall time per replica and in all for this build,
// from a short calibration run on this machine. Printed, and written as
// OUT/plan.json; run_study makes it too and study.json sets it against the actual.
int plan_study(const Study& study);
// The plan itself (printed as a table when `print`).
nlohmann::json make_study_plan(const Study& study, bool print);

// The analysis alone, from the replicas' outputs (OUT/study.h5, exponents.csv,
// fits.md, study.json, PNGs; src/study/study_analysis.cpp, host only). `info` is
// recorded in study.json.
void analyse_study(const Study& study, const RuntimeInfo& info);

}  // namespace kdem
