// Waiting on MPI requests without spinning (src/cluster only). Open MPI's
// blocking calls poll the network at full speed; a rank that waits for work or
// for rank 0's analysis would take a core from the ranks still computing.
#pragma once

#ifdef KDEM_HAVE_MPI
#include <mpi.h>

#include <chrono>
#include <thread>

namespace kdem::detail {

// How long a waiting rank sleeps between tests: far below a work unit's
// seconds, far above the cost of one MPI_Test.
constexpr std::chrono::milliseconds kPollInterval{2};

// Completes `req`, testing it between short sleeps.
inline void wait_polling(MPI_Request& req) {
  int done = 0;
  MPI_Test(&req, &done, MPI_STATUS_IGNORE);
  while (!done) {
    std::this_thread::sleep_for(kPollInterval);
    MPI_Test(&req, &done, MPI_STATUS_IGNORE);
  }
}

}  // namespace kdem::detail
#endif
