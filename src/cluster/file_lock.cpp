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

}  // namespace kdem
