#include "kdem/memory.hpp"

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>

#include "kdem/errors.hpp"

namespace kdem {

namespace {
// The first number of a one-line file ("max" or unreadable: 0).
std::uint64_t read_number(const char* path) {
  std::ifstream in(path);
  std::uint64_t v = 0;
  return in >> v ? v : 0;
}

std::string gib(double bytes) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.3g GiB", bytes / (1024.0 * 1024.0 * 1024.0));
  return buf;
}
}  // namespace

std::uint64_t host_available_bytes() {
  std::uint64_t available = 0;
  std::ifstream meminfo("/proc/meminfo");
  for (std::string line; std::getline(meminfo, line);) {
    std::istringstream is(line);
    std::string key;
    std::uint64_t kib = 0;
    if (is >> key >> kib && key == "MemAvailable:") available = kib * 1024;
  }
  // cgroup v2: the limit less what the group already uses.
  const std::uint64_t limit = read_number("/sys/fs/cgroup/memory.max");
  const std::uint64_t used = read_number("/sys/fs/cgroup/memory.current");
  if (limit > 0 && limit > used) available = available ? std::min(available, limit - used) : limit - used;
  return available;
}

void check_memory_for(double spheres, std::uint64_t available, const std::string& what,
                      const std::string& memory) {
  const double need = spheres * kEstimatedBytesPerSphere;
  if (available == 0 || need <= static_cast<double>(available)) return;
  char count[32];
  std::snprintf(count, sizeof count, "%.4g", spheres);
  throw InputError(what + ": " + count + " spheres need about " + gib(need) + " (about " +
                   std::to_string(static_cast<int>(kEstimatedBytesPerSphere)) +
                   " bytes each: particle arrays, neighbour list, contact history), more than the " +
                   gib(static_cast<double>(available)) + " of " + memory +
                   "; use fewer spheres, fewer replicas in a batch, or a machine with more memory");
}

}  // namespace kdem
