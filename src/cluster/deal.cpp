// deal_units: rank 0 hands out work units one at a time to the ranks that ask
// (like LAMMPS partitions taking the next run as they finish). Every working
// rank, rank 0's main thread included, sends rank 0 a request that carries the
// report of its previous unit; rank 0's dealing thread answers with the next
// ready unit, or -1 when there is none left (or the job was interrupted).
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <deque>
#include <exception>
#include <thread>

#include "cluster/poll.hpp"
#include "kdem/cluster.hpp"
#include "kdem/errors.hpp"

namespace kdem {

namespace {

DealtUnits deal_in_order(const std::vector<std::vector<int>>& needs,
                         const std::function<UnitOutcome(int)>& run) {
  DealtUnits out;
  out.reports.assign(needs.size(), "");
  out.ran_on.assign(needs.size(), -1);
  out.wait_seconds.assign(1, 0.0);
  for (std::size_t u = 0; u < needs.size(); ++u) {
    const UnitOutcome o = run(static_cast<int>(u));
    out.reports[u] = o.report;
    out.ran_on[u] = 0;
    if (o.interrupted) {
      out.interrupted = true;
      break;
    }
  }
  return out;
}

}  // namespace

#ifdef KDEM_HAVE_MPI

namespace {

constexpr int kRequestTag = 7101, kAssignTag = 7102;
// What an assignment says besides a unit: no unit is left, or the job stops.
constexpr int kNoMoreUnits = -1, kJobStops = -2;
// How long an interrupted rank tries to hand its last report to rank 0 (which
// may be gone: the job is ending).
constexpr double kLastReportSeconds = 5.0;

// The units' state on rank 0: which are dealt and which have ended.
struct Dealer {
  const std::vector<std::vector<int>>& needs;
  std::vector<char> dealt, ended;
  DealtUnits out;
  std::size_t next_unseen = 0;  // every unit below this index is dealt

  Dealer(const std::vector<std::vector<int>>& n, int ranks)
      : needs(n), dealt(n.size(), 0), ended(n.size(), 0) {
    out.reports.assign(n.size(), "");
    out.ran_on.assign(n.size(), -1);
    out.wait_seconds.assign(static_cast<std::size_t>(ranks), 0.0);
  }
  bool all_dealt() const { return next_unseen == needs.size(); }
  // The lowest undealt unit whose needs have all ended, or -1.
  int next_ready() const {
    for (std::size_t u = next_unseen; u < needs.size(); ++u) {
      if (dealt[u]) continue;
      bool ready = true;
      for (const int v : needs[u]) ready = ready && ended[static_cast<std::size_t>(v)];
      if (ready) return static_cast<int>(u);
    }
    return -1;
  }
  void deal(int u) {
    dealt[static_cast<std::size_t>(u)] = 1;
    while (next_unseen < needs.size() && dealt[next_unseen]) ++next_unseen;
  }
};

// A request: the previous unit (-1: none), whether it was interrupted, the
// rank's seconds of waiting so far, then the unit's report.
struct RequestHeader {
  long long unit = -1, interrupted = 0;
  double waited = 0;
};
std::vector<char> pack_request(const RequestHeader& h, const std::string& report) {
  std::vector<char> buf(sizeof h + report.size());
  std::memcpy(buf.data(), &h, sizeof h);
  std::memcpy(buf.data() + sizeof h, report.data(), report.size());
  return buf;
}

// Rank 0's dealing loop, until every working rank has been told to stop or has
// stopped by itself (interrupted), or rank 0's own work was interrupted (`quit`).
void run_dealer(const Job& job, Dealer& d, const std::atomic<bool>& quit) {
  int active = job.size() - (job.root_works() ? 0 : 1);
  bool stop = false;
  std::deque<int> waiting;
  while (active > 0 && !quit) {
    int flag = 0;
    MPI_Status st;
    MPI_Iprobe(MPI_ANY_SOURCE, kRequestTag, MPI_COMM_WORLD, &flag, &st);
    if (flag) {
      int bytes = 0;
      MPI_Get_count(&st, MPI_CHAR, &bytes);
      std::vector<char> buf(static_cast<std::size_t>(bytes));
      MPI_Recv(buf.data(), bytes, MPI_CHAR, st.MPI_SOURCE, kRequestTag, MPI_COMM_WORLD, MPI_STATUS_IGNORE);
      RequestHeader h;
      std::memcpy(&h, buf.data(), sizeof h);
      if (h.unit >= 0) {
        const auto u = static_cast<std::size_t>(h.unit);
        d.ended[u] = 1;
        d.out.reports[u].assign(buf.begin() + static_cast<std::ptrdiff_t>(sizeof h), buf.end());
        d.out.ran_on[u] = st.MPI_SOURCE;
      }
      d.out.wait_seconds[static_cast<std::size_t>(st.MPI_SOURCE)] = h.waited;
      if (h.interrupted) {  // that rank leaves without an answer
        stop = true;
        --active;
      } else {
        waiting.push_back(st.MPI_SOURCE);
      }
    }
    for (auto it = waiting.begin(); it != waiting.end();) {
      int unit = stop ? kJobStops : d.next_ready();
      if (unit < 0 && !stop && !d.all_dealt()) {  // blocked until a running unit ends
        ++it;
        continue;
      }
      if (unit >= 0) d.deal(unit);
      if (unit == -1) unit = kNoMoreUnits;
      MPI_Send(&unit, 1, MPI_INT, *it, kAssignTag, MPI_COMM_WORLD);
      if (unit < 0) --active;
      it = waiting.erase(it);
    }
    if (!flag) std::this_thread::sleep_for(detail::kPollInterval);
  }
  d.out.interrupted = stop;
}

// Sends an interrupted rank's last report, waiting at most kLastReportSeconds.
void send_last_report(const std::vector<char>& req) {
  MPI_Request sreq;
  MPI_Isend(req.data(), static_cast<int>(req.size()), MPI_CHAR, 0, kRequestTag, MPI_COMM_WORLD, &sreq);
  const auto t0 = std::chrono::steady_clock::now();
  int done = 0;
  MPI_Test(&sreq, &done, MPI_STATUS_IGNORE);
  while (!done &&
         std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() < kLastReportSeconds) {
    std::this_thread::sleep_for(detail::kPollInterval);
    MPI_Test(&sreq, &done, MPI_STATUS_IGNORE);
  }
}

// A working rank's loop: ask, run, report, until told there is no more work
// (false) or the job stops (true: this rank or another was interrupted). An
// exception in a unit ends the whole job (the other ranks would wait for it).
bool run_worker(const Job& job, const std::function<UnitOutcome(int)>& run) {
  RequestHeader h;
  UnitOutcome last;
  for (;;) {
    h.interrupted = last.interrupted ? 1 : 0;
    std::vector<char> req = pack_request(h, last.report);
    if (last.interrupted) {
      send_last_report(req);
      return true;
    }
    MPI_Request sreq, rreq;
    int unit = -1;
    const auto asked = std::chrono::steady_clock::now();
    MPI_Isend(req.data(), static_cast<int>(req.size()), MPI_CHAR, 0, kRequestTag, MPI_COMM_WORLD, &sreq);
    MPI_Irecv(&unit, 1, MPI_INT, 0, kAssignTag, MPI_COMM_WORLD, &rreq);
    detail::wait_polling(sreq);
    detail::wait_polling(rreq);
    h.waited += std::chrono::duration<double>(std::chrono::steady_clock::now() - asked).count();
    if (unit < 0) return unit == kJobStops;
    try {
      last = run(unit);
    } catch (const InputError& e) {
      std::fprintf(stderr, "kdem: input error (rank %d, unit %d): %s; ending the job\n", job.rank(), unit,
                   e.what());
      job.abort(2);
    } catch (const std::exception& e) {
      std::fprintf(stderr, "kdem: error (rank %d, unit %d): %s; ending the job\n", job.rank(), unit,
                   e.what());
      job.abort(1);
    }
    h.unit = unit;
  }
}

}  // namespace

DealtUnits deal_units(const Job& job, const std::vector<std::vector<int>>& needs,
                      const std::function<UnitOutcome(int)>& run) {
  if (!job.mpi() || job.size() == 1) return deal_in_order(needs, run);
  if (job.rank() != 0) {
    DealtUnits out;
    out.interrupted = run_worker(job, run);
    return out;
  }
  Dealer dealer(needs, job.size());
  std::atomic<bool> quit{false};
  if (!job.root_works()) {
    run_dealer(job, dealer, quit);
    return dealer.out;
  }
  std::thread dealing([&] { run_dealer(job, dealer, quit); });
  // Interrupted here: the other ranks' last reports are not waited for (one may
  // be dead: a killed rank is what makes the launcher stop this one).
  const bool interrupted = run_worker(job, run);
  if (interrupted) quit = true;
  dealing.join();
  dealer.out.interrupted = dealer.out.interrupted || interrupted;
  return dealer.out;
}

#else

DealtUnits deal_units(const Job&, const std::vector<std::vector<int>>& needs,
                      const std::function<UnitOutcome(int)>& run) {
  return deal_in_order(needs, run);
}

#endif

}  // namespace kdem
