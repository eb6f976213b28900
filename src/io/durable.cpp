#include "kdem/durable.hpp"

#include <fcntl.h>
#include <unistd.h>
#include <zlib.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <stdexcept>
#include <vector>

#include "kdem/errors.hpp"

namespace fs = std::filesystem;

namespace kdem {

std::uint32_t crc32_update(std::uint32_t crc, const void* data, std::size_t n) {
  return static_cast<std::uint32_t>(crc32_z(crc, static_cast<const Bytef*>(data), n));
}

std::uint32_t file_crc32(const std::string& path, std::uintmax_t offset, std::uintmax_t length) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) throw std::runtime_error("cannot open '" + path + "': " + std::strerror(errno));
  std::vector<unsigned char> buf(1 << 20);
  std::uint32_t crc = 0;
  std::uintmax_t done = 0;
  while (done < length) {
    const std::size_t want = static_cast<std::size_t>(std::min<std::uintmax_t>(buf.size(), length - done));
    const ssize_t got = ::pread(fd, buf.data(), want, static_cast<off_t>(offset + done));
    if (got <= 0) {
      const int err = errno;
      ::close(fd);
      throw std::runtime_error("'" + path + "' ends after " + std::to_string(offset + done) + " bytes" +
                               (got < 0 ? std::string(": ") + std::strerror(err) : std::string()));
    }
    crc = crc32_update(crc, buf.data(), static_cast<std::size_t>(got));
    done += static_cast<std::uintmax_t>(got);
  }
  ::close(fd);
  return crc;
}

void throw_output_error(const std::string& path, const std::string& what, int err) {
  std::string cause = err ? std::string(": ") + std::strerror(err) : std::string();
  if (err == ENOSPC || err == EDQUOT)
    cause += " (the disk or quota is full: free space, then resume)";
  else if (err == EFBIG)
    cause += " (a file-size limit, ulimit -f, was reached)";
  throw OutputError(what + " '" + path + "' failed" + cause +
                    "; what was written before is intact (a run goes on from its last checkpoint with "
                    "kdem run --resume OUT)");
}

namespace {
void sync_fd_of(const std::string& path, int flags) {
  const int fd = ::open(path.c_str(), flags | O_CLOEXEC);
  if (fd < 0) throw_output_error(path, "opening", errno);
  // A folder on a file system that cannot sync folders (EINVAL) is not an error.
  if (::fsync(fd) != 0 && !(errno == EINVAL && (flags & O_DIRECTORY))) {
    const int err = errno;
    ::close(fd);
    throw_output_error(path, "flushing", err);
  }
  ::close(fd);
}
}  // namespace

void rename_file(const std::string& from, const std::string& to, bool sync_folder) {
  std::error_code ec;
  fs::rename(from, to, ec);
  if (ec) throw_output_error(to, "renaming '" + from + "' to", ec.value());
  if (!sync_folder) return;
  const fs::path parent = fs::path(to).parent_path();
  sync_fd_of(parent.empty() ? std::string(".") : parent.string(), O_RDONLY | O_DIRECTORY);
}

void publish_file(const std::string& tmp, const std::string& path, bool sync_folder) {
  try {
    sync_fd_of(tmp, O_RDONLY);
    rename_file(tmp, path, sync_folder);
  } catch (const OutputError&) {
    std::error_code ignored;
    fs::remove(tmp, ignored);
    throw;
  }
}

}  // namespace kdem
