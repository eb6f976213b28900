// What a study directory already holds: finished replicas and settled piles,
// and the adoption of folders named by an older kdem (src/study/status.cpp).
// Shared by the study's run (study.cpp) and its plan (plan.cpp). Private to kdem.
#pragma once

#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "kdem/study.hpp"

namespace kdem::detail {

// What replica.json records of a finished replica's run.h5: its size and
// modification time, after its seal was checked. A start then compares them
// instead of reading the file again (the seal is checked again when they differ).
nlohmann::json output_stamp(const std::filesystem::path& file);

// "done" when replica.json says so for exactly these overrides and the same
// base scene text (an edited base file runs its replicas again), and its
// summary.json and run.h5 are there, run.h5 unchanged since it was recorded
// (output_stamp) or else sealed and sound.
bool replica_finished(const StudyReplica& rep);

// The status a replica's record gives it: "done", "failed" or "" (no record, or
// one for other overrides or another base scene).
std::string recorded_status(const StudyReplica& rep);

// What pile.json records: settled (status "done", with settled.h5 there).
bool pile_recorded_done(const StudyPile& pile);

// A pile is done when pile.json says so and its settled.h5 agrees with the
// pile's scene on every key a pile depends on (pile_mismatch): editing the
// study's drain or measurement keys keeps the piles; editing the base scene's
// geometry, contact law or settle rule settles them again.
bool pile_finished(const StudyPile& pile);
// Why the pile's settled.h5 cannot be drained by its members (pile_mismatch;
// only its keys are read when pile.json's stamp says it is as recorded); empty
// when it can.
std::string pile_problem(const StudyPile& pile);

// Folders that an older kdem named with an index ("r0012_<name>", "p0003_<name>")
// are renamed to the index-free names of the replicas and piles they hold, so a
// study grown or rerun by this kdem finds them. A finished replica's record gets
// the new folder paths (its outputs are left as they are); an unfinished one's
// checkpoints go (it runs again, to the same bits), since they name the old pile
// path. Only the replicas marked in `in_scope` (a shard's own; piles go whole to
// one shard) and their piles are looked at, so shards never rename the same
// folder. Returns the number of folders adopted. Rank 0, before anything runs.
int adopt_indexed_folders(const Study& study, const std::vector<char>& in_scope);

// Counted without changing anything (for --plan): whether a replica or pile is
// done, in its own folder or in an indexed folder that adopt_indexed_folders
// would adopt.
bool replica_done_or_adoptable(const Study& study, const StudyReplica& rep);
bool pile_done_or_adoptable(const Study& study, const StudyPile& pile);

}  // namespace kdem::detail
