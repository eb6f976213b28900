// The plotting scripts: lookup (installed, then source tree) and start.
#include "kdem/scripts.hpp"

#include <sys/wait.h>

#include <cstdio>
#include <cstdlib>
#include <system_error>

#include "build_config.hpp"  // KDEM_PYTHON, KDEM_SOURCE_TOOLS_DIR

namespace kdem {

namespace fs = std::filesystem;

std::string shell_quote(const std::string& s) {
  std::string out = "'";
  for (char c : s) out += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return out + "'";
}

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
  const std::string cmd =
      shell_quote(python_interpreter()) + " " + shell_quote(script.string()) + " " + shell_quote(out_dir);
  const int status = std::system(cmd.c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : 1;
}

}  // namespace kdem
