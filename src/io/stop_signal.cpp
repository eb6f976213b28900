// The SIGINT/SIGTERM flag of long commands (errors.hpp).
#include <csignal>

#include "kdem/errors.hpp"

namespace kdem {

namespace {
volatile std::sig_atomic_t g_stop_signal = 0;
void on_stop_signal(int sig) { g_stop_signal = sig; }
}  // namespace

void install_stop_signals() {
  static const bool installed = [] {
    std::signal(SIGINT, on_stop_signal);
    std::signal(SIGTERM, on_stop_signal);
    return true;
  }();
  (void)installed;
}

int stop_signal() { return static_cast<int>(g_stop_signal); }

}  // namespace kdem
