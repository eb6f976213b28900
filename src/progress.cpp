#include "kdem/progress.hpp"

#include <cstdio>
#include <unistd.h>

namespace kdem {

Progress::Progress(std::string phase, std::int64_t total_steps, std::int64_t every)
    : phase_(std::move(phase)),
      total_(total_steps),
      every_(every > 0 ? every : 1000),
      tty_(isatty(fileno(stderr)) != 0),
      start_(std::chrono::steady_clock::now()),
      last_draw_(start_) {}

bool Progress::wants_update(std::int64_t step) const {
  if (tty_) return step % 100 == 0 || step == total_;
  return step % every_ == 0 || step == total_;
}

void Progress::update(std::int64_t step, double sim_time, int particles, double kinetic_energy) {
  const auto now = std::chrono::steady_clock::now();
  particle_steps_ += static_cast<double>(step - last_step_) * particles;
  last_step_ = step;
  const double elapsed = std::chrono::duration<double>(now - start_).count();
  if (tty_ && step != total_ && std::chrono::duration<double>(now - last_draw_).count() < 0.2) return;
  last_draw_ = now;
  const double rate = elapsed > 0 ? particle_steps_ / elapsed : 0.0;
  const double eta = (step > 0 && total_ > step) ? elapsed * (total_ - step) / step : 0.0;
  if (tty_) {
    std::fprintf(stderr, "\r\033[K[%s] step %lld/%lld  t=%.4g  N=%d  %.3g particle-steps/s  ETA %.0fs",
                 phase_.c_str(), static_cast<long long>(step), static_cast<long long>(total_), sim_time,
                 particles, rate, eta);
  } else {
    std::fprintf(stderr, "[%s] step %lld/%lld t=%.6g N=%d KE=%.6g %.3g particle-steps/s ETA %.0fs\n",
                 phase_.c_str(), static_cast<long long>(step), static_cast<long long>(total_), sim_time,
                 particles, kinetic_energy, rate, eta);
  }
  std::fflush(stderr);
}

void Progress::finish() {
  if (tty_) std::fprintf(stderr, "\n");
}

}  // namespace kdem
