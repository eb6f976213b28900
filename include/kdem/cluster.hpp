// kdem on many processes (docs/cluster.md): the ranks of an MPI job, work units
// dealt to the ranks that ask for them, file locks that keep other processes
// out of a study directory, and deterministic shards for scheduler job arrays.
// Host only: no Kokkos, and no MPI header (MPI is private to src/cluster/).
#pragma once

#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace kdem {

// Whether this build has MPI, and the MPI library's own version line ("" without).
bool mpi_built();
std::string mpi_library_version();

// The size of the job that an MPI launcher (mpirun, srun) says this process is
// part of, from its environment; 1 when no launcher started the process.
int launcher_job_size();

// This process's place in its job: rank 0 of 1 unless MPI runs. Started once in
// main, before Kokkos (a GPU build picks its device by the local rank), and
// ended after Kokkos; every other function takes it by reference.
class Job {
 public:
  // MPI starts when the build has it and launcher_job_size() > 1 or the launcher
  // says this is an MPI job of one; otherwise a job of one process. An MPI job
  // that the build cannot join (no MPI) is an InputError that says how to run.
  static std::unique_ptr<Job> start(int& argc, char**& argv);
  ~Job();  // waits (polling) for every rank, then ends MPI
  Job(const Job&) = delete;
  Job& operator=(const Job&) = delete;

  bool mpi() const { return mpi_; }
  int rank() const { return rank_; }
  int size() const { return size_; }
  int local_rank() const { return local_rank_; }  // among the ranks on this node
  int local_size() const { return local_size_; }
  const std::string& host() const { return host_; }
  // Whether rank 0 also runs work units beside dealing them (needs an MPI
  // library with MPI_THREAD_MULTIPLE; otherwise rank 0 only deals).
  bool root_works() const { return root_works_; }

  // Collective: every rank ends with rank 0's text. Waiting ranks poll with
  // sleeps, so they leave the cores to ranks still working.
  void broadcast(std::string& text) const;
  // Collective: returns once every rank has called it (polling, as broadcast).
  void barrier() const;
  // Ends every rank of the job with `code` (MPI_Abort), or this process alone.
  [[noreturn]] void abort(int code) const;
  // Ends this process alone with `code`, without waiting for the other ranks
  // (an interrupted job: some may already be gone).
  [[noreturn]] void leave(int code) const;

 private:
  Job() = default;
  bool mpi_ = false, root_works_ = true;
  int rank_ = 0, size_ = 1, local_rank_ = 0, local_size_ = 1;
  std::string host_;
};

// What running one work unit gave: a report for rank 0 (any text) and whether
// the run was interrupted (then no further unit is dealt to anyone).
struct UnitOutcome {
  std::string report;
  bool interrupted = false;
};

// What every unit gave, on rank 0 (reports in unit order, "" for a unit that
// never ran, with the rank that ran it); other ranks get only `interrupted`.
struct DealtUnits {
  std::vector<std::string> reports;
  std::vector<int> ran_on;  // rank of each unit; -1: not run
  // Per rank: seconds spent between asking for a unit and getting one (the
  // dealing's latency, plus waits for a unit's needs to end).
  std::vector<double> wait_seconds;
  bool interrupted = false;
};

// Runs units 0..n-1 over the job. Collective: every rank passes the same
// `needs` (needs[u]: the units that must end before u starts, each < u). Rank 0
// deals units one at a time, lowest ready index first, to whichever rank asks
// next, so a rank that finishes early takes the next unit; `run(u)` is called
// on the rank that got u. A job of one runs them in order.
DealtUnits deal_units(const Job& job, const std::vector<std::vector<int>>& needs,
                      const std::function<UnitOutcome(int)>& run);

// An advisory lock (flock) on a file, held until this object ends or the
// process does (the kernel drops it on any exit, SIGKILL included).
class FileLock {
 public:
  enum class Kind { Shared, Exclusive };
  // Takes the lock without waiting (creating the file); nullopt when another
  // process holds a conflicting lock. Throws InputError if the file cannot open.
  static std::optional<FileLock> try_take(const std::string& path, Kind kind);
  FileLock(FileLock&& other) noexcept;
  FileLock& operator=(FileLock&&) = delete;
  ~FileLock();
  // Replaces the file's text (who holds it, shown to whoever is refused).
  void describe(const std::string& text) const;

 private:
  explicit FileLock(int fd) : fd_(fd) {}
  int fd_ = -1;
};

// "pid P on HOST since TIME" for lock descriptions.
std::string process_description();

// K/N of `--shard K/N` (0 <= K < N); InputError naming the option otherwise.
struct Shard {
  int index = 0, count = 1;
};
Shard parse_shard(const std::string& text);

// Deterministic longest-first balance of groups with these costs over `count`
// shards: each group, dearest first (ties by index), to the least loaded shard
// (ties: the lowest). The shard of each group.
std::vector<int> balance_shards(const std::vector<double>& costs, int count);

}  // namespace kdem
