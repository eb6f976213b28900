// kdem study over many processes (docs/cluster.md): shards of a job array and
// the ranks of an MPI job give the one-process study's replicas bit for bit;
// a study directory is locked against a second job; a killed rank ends the job
// and the rerun redoes only what was unfinished; a failed replica fails alone.
#include <gtest/gtest.h>

#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <string>
#include <vector>

#include "kdem/cluster.hpp"
#include "kdem/errors.hpp"
#include "kdem/study.hpp"
#include "run_outputs.hpp"
#include "test_util.hpp"
#include "tiny_hopper.hpp"

namespace {

using namespace kdem_test;
using json = nlohmann::json;

// Summary keys of the process, not of the replica's physics (a batch's list
// builds depend on its other replicas).
const std::set<std::string> kProcessKeys = {"wall_seconds", "particle_steps_per_second", "list_builds",
                                            "memory_bytes", "memory_bytes_per_particle"};

// A folder with the tiny study (6 replicas draining 2 piles) as study.toml.
fs::path study_dir(const fs::path& dir) {
  fs::create_directories(dir);
  write_text(dir / "base.toml", kTinyHopperScene);
  write_text(dir / "study.toml", kTinyStudy);
  return dir;
}

// kdem ARGS in dir on one thread, with a hard limit so that a hang fails.
CommandResult kdem(const fs::path& dir, const std::string& args) {
  return run_command(
      "OMP_WAIT_POLICY=passive OMP_NUM_THREADS=1 timeout -s KILL 300 '" KDEM_BINARY "' " + args, dir);
}

std::vector<std::string> replica_names(const fs::path& dir) {
  std::vector<std::string> names;
  for (const auto& r : kdem::load_study((dir / "study.toml").string(), {}).replicas) names.push_back(r.name);
  return names;
}

// Every replica of study `b` (folder S) has the outputs of study `a`'s, to the bit.
void expect_same_study(const fs::path& a, const fs::path& b) {
  for (const std::string& name : replica_names(a)) {
    const fs::path ra = a / "S" / "replicas" / name, rb = b / "S" / "replicas" / name;
    ASSERT_EQ(read_json(rb / "replica.json").value("status", ""), "done") << rb;
    expect_same_run_h5(ra / "run.h5", rb / "run.h5", {}, a.filename().string() + " vs " + b.string());
    expect_same_summary(ra / "summary.json", rb / "summary.json", kProcessKeys, b.string() + " " + name);
  }
  EXPECT_EQ(read_text(a / "S" / "exponents.csv"), read_text(b / "S" / "exponents.csv")) << b;
}

// The one-process study, the reference of every test here.
fs::path reference_study(const fs::path& root) {
  const fs::path dir = study_dir(root / "one");
  const CommandResult r = kdem(dir, "study study.toml");
  EXPECT_EQ(r.exit_code, 0) << r.output;
  return dir;
}

TEST(Shards, ParseNamesTheOptionAndTheBalanceIsLongestFirst) {
  const kdem::Shard s = kdem::parse_shard("2/3");
  EXPECT_EQ(s.index, 2);
  EXPECT_EQ(s.count, 3);
  for (const char* bad : {"3/3", "-1/2", "a/b", "1/", "/2", "1/0", "1/2x", "1", "0x1/2"}) {
    try {
      kdem::parse_shard(bad);
      ADD_FAILURE() << bad << " was accepted";
    } catch (const kdem::InputError& e) {
      EXPECT_NE(std::string(e.what()).find("--shard"), std::string::npos) << e.what();
    }
  }
  // Longest first, each to the least loaded: 5->0, 4->1, 3->1, 3->0, 2->1, 1->0.
  EXPECT_EQ(kdem::balance_shards({5, 4, 3, 3, 2, 1}, 2), (std::vector<int>{0, 1, 1, 0, 1, 0}));
  EXPECT_EQ(kdem::balance_shards({1, 1, 1, 1}, 3), (std::vector<int>{0, 1, 2, 0}));
  EXPECT_EQ(kdem::balance_shards({}, 4), std::vector<int>{});
}

// Shards of one split run side by side; the union of the shards, analysed
// once all are done, is the one-process study; --analyse before that is
// refused, as are a shard of another split and a whole study during a shard.
TEST(Shards, UnionOfTheShardsIsTheWholeStudy) {
  const fs::path root = scratch_dir();
  const fs::path one = reference_study(root);
  const fs::path dir = study_dir(root / "shards");
  const CommandResult early = kdem(dir, "study study.toml --analyse");
  EXPECT_EQ(early.exit_code, 2) << early.output;
  EXPECT_NE(early.output.find("6 of 6 replicas"), std::string::npos) << early.output;
  for (const char* bad : {"--shard 2/2", "--shard 1/2 --analyse", "--shard x"}) {
    const CommandResult r = kdem(dir, std::string("study study.toml ") + bad);
    EXPECT_EQ(r.exit_code, 2) << bad << "\n" << r.output;
  }
  // Shards 0/3 and 1/3 at once; while they run, other jobs are refused.
  const pid_t a = spawn_kdem(dir, {"study", "study.toml", "--shard", "0/3"}, 1, dir / "s0.log");
  const pid_t b = spawn_kdem(dir, {"study", "study.toml", "--shard", "1/3"}, 1, dir / "s1.log");
  int status = 0;
  for (const auto& [pid, k] : {std::pair{a, 0}, std::pair{b, 1}}) {
    const fs::path lock = dir / "S" / ("shard-" + std::to_string(k) + "-of-3.lock");
    ASSERT_TRUE(wait_until(
        pid, [&] { return read_text(lock).find("pid") != std::string::npos; }, 120, status))
        << read_text(dir / ("s" + std::to_string(k) + ".log"));
  }
  // Both shards hold their locks; stopped, they hold them while the others try.
  kill(a, SIGSTOP);
  kill(b, SIGSTOP);
  const CommandResult other_split = kdem(dir, "study study.toml --shard 0/2");
  const CommandResult whole = kdem(dir, "study study.toml");
  kill(a, SIGCONT);
  kill(b, SIGCONT);
  const int sa = wait_exit(a, 300), sb = wait_exit(b, 300);
  ASSERT_TRUE(WIFEXITED(sa) && WEXITSTATUS(sa) == 0) << read_text(dir / "s0.log");
  ASSERT_TRUE(WIFEXITED(sb) && WEXITSTATUS(sb) == 0) << read_text(dir / "s1.log");
  EXPECT_EQ(other_split.exit_code, 2) << other_split.output;
  EXPECT_NE(other_split.output.find("another split"), std::string::npos) << other_split.output;
  EXPECT_EQ(whole.exit_code, 2) << whole.output;
  EXPECT_NE(whole.output.find("in use by another kdem process"), std::string::npos) << whole.output;
  EXPECT_NE(whole.output.find("--shard 0/3"), std::string::npos) << "the holder is named:\n" << whole.output;
  EXPECT_FALSE(fs::exists(dir / "S" / "study.json")) << "a shard writes no analysis";
  const CommandResult last = kdem(dir, "study study.toml --shard 2/3");
  ASSERT_EQ(last.exit_code, 0) << last.output;
  // Each replica ran in exactly one shard (piles go whole: the 2 piles' groups
  // fill 2 of the 3 shards).
  int ran = 0;
  for (int k = 0; k < 3; ++k)
    ran += read_json(dir / "S" / ("execution-shard-" + std::to_string(k) + "-of-3.json"))["replicas_run"]
               .get<int>();
  EXPECT_EQ(ran, 6);
  const CommandResult analyse = kdem(dir, "study study.toml --analyse");
  ASSERT_EQ(analyse.exit_code, 0) << analyse.output;
  expect_same_study(one, dir);
  EXPECT_EQ(read_json(dir / "S" / "study.json")["execution"]["shards"].size(), 3u);
}

// scripts/slurm/study-array.sh as docs/cluster.md runs it, with a stand-in srun:
// the tiny study in 2 shards, task 1 "preempted" (not run), --analyse refused,
// task 1 resubmitted alone (SLURM_ARRAY_TASK_COUNT 1) runs shard 1 of the same
// 2, and the union is the one-process study. A task past the shards is refused.
TEST(Shards, TheArrayScriptKeepsItsSplitWhenMissingTasksAreResubmitted) {
  const fs::path root = scratch_dir();
  const fs::path one = reference_study(root);
  const fs::path dir = study_dir(root / "array");
  fs::create_directories(dir / "bin");
  write_text(dir / "bin" / "srun", "#!/bin/sh\nexec \"$@\"\n");
  fs::permissions(dir / "bin" / "srun", fs::perms::owner_all);
  auto task = [&](int id, int count) {
    return run_command("PATH=\"$PWD/bin:$PATH\" KDEM_SHARDS=2 KDEM='" KDEM_BINARY
                       "' KDEM_STUDY=study.toml SLURM_CPUS_PER_TASK=1 SLURM_ARRAY_TASK_ID=" +
                           std::to_string(id) + " SLURM_ARRAY_TASK_COUNT=" + std::to_string(count) +
                           " timeout -s KILL 300 bash '" KDEM_SOURCE_DIR "/scripts/slurm/study-array.sh'",
                       dir);
  };
  const CommandResult first = task(0, 2);
  ASSERT_EQ(first.exit_code, 0) << first.output;
  EXPECT_EQ(kdem(dir, "study study.toml --analyse").exit_code, 2) << "task 1 has not run";
  const CommandResult resubmitted = task(1, 1);
  ASSERT_EQ(resubmitted.exit_code, 0) << resubmitted.output;
  EXPECT_TRUE(fs::exists(dir / "S" / "execution-shard-1-of-2.json")) << resubmitted.output;
  const CommandResult analyse = kdem(dir, "study study.toml --analyse");
  ASSERT_EQ(analyse.exit_code, 0) << analyse.output;
  expect_same_study(one, dir);
  const CommandResult past = task(2, 3);
  EXPECT_EQ(past.exit_code, 2) << past.output;
  EXPECT_NE(past.output.find("array task 2, but the study is cut into 2 shards"), std::string::npos)
      << past.output;
}

// A study directory takes one job: a second `kdem study` (or --analyse) there
// is refused with the holder named while the first runs, and runs after it.
TEST(StudyLock, SecondProcessIsRefusedWhileTheFirstWorks) {
  const fs::path dir = study_dir(scratch_dir());
  const pid_t first =
      spawn_kdem(dir, {"study", "study.toml", "--set", "study.batch_size=1"}, 1, dir / "first.log");
  int status = 0;
  ASSERT_TRUE(wait_until(
      first, [&] { return read_text(dir / "S" / "study.lock").find("pid") != std::string::npos; }, 120,
      status))
      << read_text(dir / "first.log");
  kill(first, SIGSTOP);  // holds its lock while the others try
  const CommandResult second = kdem(dir, "study study.toml");
  const CommandResult analyse = kdem(dir, "study study.toml --analyse");
  const CommandResult shard = kdem(dir, "study study.toml --shard 0/2");
  kill(first, SIGCONT);
  const int st = wait_exit(first, 300);
  ASSERT_TRUE(WIFEXITED(st) && WEXITSTATUS(st) == 0) << read_text(dir / "first.log");
  for (const CommandResult* r : {&second, &analyse, &shard}) {
    EXPECT_EQ(r->exit_code, 2) << r->output;
    EXPECT_NE(r->output.find("in use by another kdem process"), std::string::npos) << r->output;
    EXPECT_NE(r->output.find("pid " + std::to_string(first)), std::string::npos) << r->output;
  }
  const CommandResult after = kdem(dir, "study study.toml");
  EXPECT_EQ(after.exit_code, 0) << after.output;
  EXPECT_NE(after.output.find("6 already finished, 0 to run"), std::string::npos) << after.output;
}

#if KDEM_TEST_MPI

// mpirun with R ranks of one thread each (as root, and more ranks than cores).
std::string mpirun(int ranks) {
  return std::string("OMP_WAIT_POLICY=passive OMP_NUM_THREADS=1 timeout -s KILL 300 '" KDEM_MPIEXEC
                     "' --allow-run-as-root --oversubscribe -np ") +
         std::to_string(ranks) + " '" KDEM_BINARY "' ";
}

TEST(StudyMpi, RanksGiveTheOneProcessStudyBitForBit) {
  const fs::path root = scratch_dir();
  const fs::path one = reference_study(root);
  EXPECT_NE(kdem(one, "version").output.find("mpi yes"), std::string::npos);
  for (const int ranks : {2, 3}) {
    const fs::path dir = study_dir(root / ("np" + std::to_string(ranks)));
    const CommandResult r = run_command(mpirun(ranks) + "study study.toml", dir);
    ASSERT_EQ(r.exit_code, 0) << r.output;
    EXPECT_NE(r.output.find("on " + std::to_string(ranks) + " ranks"), std::string::npos) << r.output;
    expect_same_study(one, dir);
    // Rank 0 alone wrote the analysis; the units ran on more than one rank.
    const json ex = read_json(dir / "S" / "execution.json");
    EXPECT_EQ(ex["ranks"], ranks);
    std::set<int> used;
    for (const auto& u : ex["units"]) used.insert(u["rank"].get<int>());
    EXPECT_GT(used.size(), 1u) << ex["units"].dump();
  }
  // A replica run on a rank is the single `kdem run` of its scene.
  const fs::path np2 = root / "np2";
  const kdem::StudyReplica rep = kdem::load_study((np2 / "study.toml").string(), {}).replicas[4];
  std::string sets;
  for (const auto& o : rep.overrides)
    if (o.rfind("output.dir=", 0) != 0) sets += " --set '" + o + "'";
  const CommandResult single = kdem(np2, "run base.toml --set output.dir=single" + sets);
  ASSERT_EQ(single.exit_code, 0) << single.output;
  expect_same_run_h5(np2 / rep.scene.output.dir / "run.h5", np2 / "single" / "run.h5", {"/settle:pile"},
                     "rank vs kdem run");
  expect_same_summary(np2 / rep.scene.output.dir / "summary.json", np2 / "single" / "summary.json",
                      {"wall_seconds", "particle_steps_per_second", "list_builds", "memory_bytes",
                       "memory_bytes_per_particle", "pile"},
                      "rank vs kdem run");
  // Only `kdem study` spreads over ranks.
  const CommandResult run = run_command(mpirun(2) + "run base.toml", root / "np2");
  EXPECT_NE(run.exit_code, 0);
  EXPECT_NE(run.output.find("only `kdem study` spreads over ranks"), std::string::npos) << run.output;
}

// SIGKILL to one rank ends the job (tests/kill_one_rank.sh); the same command on 3
// ranks redoes only the unfinished replicas (one continues from its checkpoint),
// with the outputs of the uninterrupted study; the finished ones are not touched.
TEST(StudyMpi, KilledRankEndsTheJobAndTheRerunRedoesOnlyTheRest) {
  const fs::path root = scratch_dir();
  const fs::path one = reference_study(root);
  const fs::path dir = study_dir(root / "killed");
  const std::string cmd = mpirun(2) + "study study.toml --set study.batch_size=1";
  const CommandResult killed =
      run_command("bash '" KDEM_SOURCE_DIR "/tests/kill_one_rank.sh' job.log " + cmd, dir);
  EXPECT_EQ(killed.output.find("job exit 0"), std::string::npos)
      << killed.output << read_text(dir / "job.log");
  std::vector<std::string> finished;
  std::map<std::string, fs::file_time_type> written;
  for (const std::string& name : replica_names(dir))
    if (fs::exists(dir / "S" / "replicas" / name / "replica.json")) {
      finished.push_back(name);
      written[name] = fs::last_write_time(dir / "S" / "replicas" / name / "run.h5");
    }
  ASSERT_GT(finished.size(), 0u);
  ASSERT_LT(finished.size(), 6u) << "the study finished before the kill:\n" << read_text(dir / "job.log");
  const CommandResult again = run_command(mpirun(3) + "study study.toml --set study.batch_size=1", dir);
  ASSERT_EQ(again.exit_code, 0) << again.output;
  EXPECT_NE(again.output.find(std::to_string(finished.size()) + " already finished, " +
                              std::to_string(6 - finished.size()) + " to run"),
            std::string::npos)
      << again.output << "\nfinished before: " << ::testing::PrintToString(finished) << "\n"
      << read_text(dir / "job.log");
  for (const auto& [name, when] : written)
    EXPECT_EQ(fs::last_write_time(dir / "S" / "replicas" / name / "run.h5"), when)
        << name << " was run again";
  expect_same_study(one, dir);
}

// A replica whose physics fails (soft spheres pressed beyond the overlap limit)
// is recorded as failed; the others finish; the study ends with exit 0.
TEST(StudyMpi, FailingReplicaIsRecordedAndTheOthersFinish) {
  const fs::path dir = study_dir(scratch_dir());
  const std::string sets =
      " --set 'sweep.contact.kn=[200000.0, 10.0]' --set 'sweep.hopper.opening=[6.0]' --set "
      "'sweep.hopper.mu_wall=[0.3]' --set study.share_settle=false";
  const CommandResult r = run_command(mpirun(2) + "study study.toml" + sets, dir);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const kdem::Study st = kdem::load_study((dir / "study.toml").string(),
                                          {"sweep.contact.kn=[200000.0, 10.0]", "sweep.hopper.opening=[6.0]",
                                           "sweep.hopper.mu_wall=[0.3]", "study.share_settle=false"});
  ASSERT_EQ(st.replicas.size(), 2u);
  std::map<std::string, int> statuses;
  for (const auto& rep : st.replicas) {
    const json j = read_json(dir / rep.scene.output.dir / "replica.json");
    ++statuses[j.value("status", "missing")];
    if (j.value("status", "") == "failed") {
      EXPECT_NE(j.value("error", "").find("overlap"), std::string::npos) << j.dump();
    }
  }
  EXPECT_EQ(statuses["done"], 1);
  EXPECT_EQ(statuses["failed"], 1);
}

#endif  // KDEM_TEST_MPI

}  // namespace
