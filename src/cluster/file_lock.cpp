// FileLock (flock): the kernel drops the lock when the holder exits, however it
// exits, so a killed study never leaves a stale lock behind.
#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstring>
#include <ctime>

#include "kdem/cluster.hpp"
#include "kdem/errors.hpp"

namespace kdem {

std::optional<FileLock> FileLock::try_take(const std::string& path, Kind kind) {
  const int fd = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (fd < 0)
    throw InputError("cannot open the lock file '" + path + "': " + std::strerror(errno) +
                     " (the output folder must be writable)");
  const int how = (kind == Kind::Exclusive ? LOCK_EX : LOCK_SH) | LOCK_NB;
  int rc;
  do {
    rc = ::flock(fd, how);
  } while (rc != 0 && errno == EINTR);
  if (rc != 0) {
    const int err = errno;
    ::close(fd);
    if (err == EWOULDBLOCK) return std::nullopt;
    throw InputError("cannot lock '" + path + "': " + std::strerror(err));
  }
  return FileLock(fd);
}

FileLock::FileLock(FileLock&& other) noexcept : fd_(other.fd_) { other.fd_ = -1; }

FileLock::~FileLock() {
  if (fd_ >= 0) ::close(fd_);  // closing the last descriptor drops the lock
}

void FileLock::describe(const std::string& text) const {
  if (fd_ < 0) return;
  if (::ftruncate(fd_, 0) != 0) return;  // a description is a courtesy; the lock holds without it
  const std::string line = text + "\n";
  if (::pwrite(fd_, line.data(), line.size(), 0) < 0) return;
}

std::string process_description() {
  char host[256] = "";
  gethostname(host, sizeof host - 1);
  const std::time_t now = std::time(nullptr);
  char when[64] = "";
  std::strftime(when, sizeof when, "%Y-%m-%d %H:%M:%S %Z", std::localtime(&now));
  return "pid " + std::to_string(::getpid()) + " on " + host + " since " + when;
}

Shard parse_shard(const std::string& text) {
  const auto slash = text.find('/');
  Shard s;
  std::size_t used_k = 0, used_n = 0;
  bool ok = slash != std::string::npos && slash > 0 && slash + 1 < text.size();
  try {
    if (ok) {
      s.index = std::stoi(text.substr(0, slash), &used_k);
      s.count = std::stoi(text.substr(slash + 1), &used_n);
    }
  } catch (const std::exception&) {
    ok = false;
  }
  ok = ok && used_k == slash && used_n == text.size() - slash - 1 && s.count >= 1 && s.index >= 0 &&
       s.index < s.count;
  if (!ok)
    throw InputError("--shard '" + text +
                     "': expected K/N with N >= 1 and 0 <= K < N (shard K of N, counting from 0, as a Slurm "
                     "array's $SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT)");
  return s;
}

std::vector<int> balance_shards(const std::vector<double>& costs, int count) {
  std::vector<std::size_t> order(costs.size());
  for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::stable_sort(order.begin(), order.end(),
                   [&](std::size_t a, std::size_t b) { return costs[a] > costs[b]; });
  std::vector<double> load(static_cast<std::size_t>(count), 0.0);
  std::vector<int> shard(costs.size(), 0);
  for (const std::size_t g : order) {
    std::size_t best = 0;
    for (std::size_t k = 1; k < load.size(); ++k)
      if (load[k] < load[best]) best = k;
    shard[g] = static_cast<int>(best);
    load[best] += costs[g];
  }
  return shard;
}

}  // namespace kdem
