// The plotting scripts: lookup (installed, then source tree) and start.
#include "kdem/scripts.hpp"

#include <spawn.h>
#include <sys/wait.h>

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <system_error>

#include "build_config.hpp"  // KDEM_PYTHON, KDEM_SOURCE_TOOLS_DIR

extern char** environ;

namespace kdem {

namespace fs = std::filesystem;

std::string python_interpreter() {
  const char* python = std::getenv("KDEM_PYTHON");
  return python && *python ? python : KDEM_PYTHON;
}

fs::path plot_script(const std::string& name) {
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (!ec) {
    const fs::path installed = exe.parent_path().parent_path() / "share" / "kdem" / "tools" / name;
    if (fs::exists(installed, ec)) return installed;
  }
  const fs::path source = fs::path(KDEM_SOURCE_TOOLS_DIR) / name;
  if (!std::string(KDEM_SOURCE_TOOLS_DIR).empty() && fs::exists(source, ec)) return source;
  return {};
}

int run_plot_script(const std::string& name, const std::string& out_dir) {
  const fs::path script = plot_script(name);
  if (script.empty()) {
    std::fprintf(stderr, "kdem: plot script %s not found (neither installed beside the binary nor in %s)\n",
                 name.c_str(), KDEM_SOURCE_TOOLS_DIR);
    return 127;
  }
  // An argument vector, no shell: no folder name can run a command.
  std::string python = python_interpreter(), path = script.string(), dir = out_dir;
  char* argv[] = {python.data(), path.data(), dir.data(), nullptr};
  pid_t pid = 0;
  if (posix_spawnp(&pid, argv[0], nullptr, nullptr, argv, environ) != 0) return 1;
  int status = 0;
  while (waitpid(pid, &status, 0) < 0)
    if (errno != EINTR) return 1;
  return WIFEXITED(status) ? WEXITSTATUS(status) : 1;
}

}  // namespace kdem
