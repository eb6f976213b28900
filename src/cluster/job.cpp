// The job: MPI when this build has it and a launcher started the process,
// otherwise one process. Waiting is polling with sleeps (cluster/poll.hpp):
// Open MPI's blocking calls spin, which on shared cores would slow the ranks
// that still work.
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <string>

#include "cluster/poll.hpp"
#include "kdem/cluster.hpp"
#include "kdem/errors.hpp"

namespace kdem {

namespace {

// The job size from an environment variable that a launcher sets, or 0.
int env_int(const char* name) {
  const char* v = std::getenv(name);
  return v && *v ? std::atoi(v) : 0;
}

}  // namespace

int launcher_job_size() {
  // Open MPI's mpirun, MPICH/Hydra and Slurm's PMI, PMIx.
  for (const char* name : {"OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_SIZE", "MPI_LOCALNRANKS"})
    if (const int n = env_int(name); n > 0) return n;
  return 1;
}

#ifdef KDEM_HAVE_MPI

namespace {
// Whether a launcher started this process as a rank (a job of one included).
bool launched_by_mpi() {
  for (const char* name : {"OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMI_RANK", "PMIX_RANK"})
    if (std::getenv(name)) return true;
  return false;
}
}  // namespace

bool mpi_built() { return true; }

std::string mpi_library_version() {
  char text[MPI_MAX_LIBRARY_VERSION_STRING];
  int len = 0;
  MPI_Get_library_version(text, &len);
  std::string s(text, static_cast<std::size_t>(len));
  const auto eol = s.find_first_of("\r\n,");
  return eol == std::string::npos ? s : s.substr(0, eol);
}

std::unique_ptr<Job> Job::start(int& argc, char**& argv) {
  std::unique_ptr<Job> job(new Job());
  char host[256] = "";
  gethostname(host, sizeof host - 1);
  job->host_ = host;
  if (!launched_by_mpi()) return job;
  int provided = MPI_THREAD_SINGLE;
  MPI_Init_thread(&argc, &argv, MPI_THREAD_MULTIPLE, &provided);
  job->mpi_ = true;
  MPI_Comm_rank(MPI_COMM_WORLD, &job->rank_);
  MPI_Comm_size(MPI_COMM_WORLD, &job->size_);
  MPI_Comm node;
  MPI_Comm_split_type(MPI_COMM_WORLD, MPI_COMM_TYPE_SHARED, job->rank_, MPI_INFO_NULL, &node);
  MPI_Comm_rank(node, &job->local_rank_);
  MPI_Comm_size(node, &job->local_size_);
  MPI_Comm_free(&node);
  // Rank 0 runs units beside its dealing thread only when both may call MPI.
  job->root_works_ = provided >= MPI_THREAD_MULTIPLE || job->size_ == 1;
  if (!job->root_works_ && job->rank_ == 0)
    std::fprintf(
        stderr, "[job] this MPI library gives no MPI_THREAD_MULTIPLE: rank 0 deals the work and runs none\n");
  return job;
}

Job::~Job() {
  if (!mpi_) return;
  barrier();
  MPI_Finalize();
}

void Job::broadcast(std::string& text) const {
  if (!mpi_ || size_ == 1) return;
  long long n = static_cast<long long>(text.size());
  MPI_Request req;
  MPI_Ibcast(&n, 1, MPI_LONG_LONG, 0, MPI_COMM_WORLD, &req);
  detail::wait_polling(req);
  text.resize(static_cast<std::size_t>(n));
  if (n == 0) return;
  MPI_Ibcast(text.data(), static_cast<int>(n), MPI_CHAR, 0, MPI_COMM_WORLD, &req);
  detail::wait_polling(req);
}

void Job::barrier() const {
  if (!mpi_ || size_ == 1) return;
  MPI_Request req;
  MPI_Ibarrier(MPI_COMM_WORLD, &req);
  detail::wait_polling(req);
}

void Job::abort(int code) const {
  std::fflush(stdout);
  std::fflush(stderr);
  if (mpi_) MPI_Abort(MPI_COMM_WORLD, code);
  std::_Exit(code);
}

void Job::leave(int code) const {
  std::fflush(stdout);
  std::fflush(stderr);
  std::_Exit(code);
}

#else  // no MPI in this build

bool mpi_built() { return false; }
std::string mpi_library_version() { return ""; }

std::unique_ptr<Job> Job::start(int&, char**&) {
  if (launcher_job_size() > 1)
    throw InputError("this process is one of " + std::to_string(launcher_job_size()) +
                     " started by an MPI launcher, but this kdem was built without MPI (`kdem version` says "
                     "so): every rank would run the whole command on its own. Install libopenmpi-dev and "
                     "rebuild (scripts/setup.sh does both), or run shards of a study with `kdem study FILE "
                     "--shard K/N` (docs/cluster.md)");
  std::unique_ptr<Job> job(new Job());
  char host[256] = "";
  gethostname(host, sizeof host - 1);
  job->host_ = host;
  return job;
}

Job::~Job() = default;
void Job::broadcast(std::string&) const {}
void Job::barrier() const {}
void Job::abort(int code) const {
  std::fflush(stdout);
  std::fflush(stderr);
  std::_Exit(code);
}
void Job::leave(int code) const { abort(code); }

#endif

}  // namespace kdem
