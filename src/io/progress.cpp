#include "kdem/progress.hpp"

#include <unistd.h>

#include <cstdio>

namespace kdem {

Progress::Progress(std::string phase, std::int64_t total_steps, std::int64_t every)
    : phase_(std::move(phase)),
      total_(total_steps),
      every_(every > 0 ? every : 1000),
      tty_(isatty(fileno(stderr)) != 0),
      start_(std::chrono::steady_clock::now()),
      last_draw_(start_) {}

bool Progress::wants_update(std::int64_t step) const {
  if (tty_) return step % 100 == 0 || (total_ > 0 && step == total_);
  return step % every_ == 0 || (total_ > 0 && step == total_);
}

void Progress::update(std::int64_t step, double sim_time, int particles, double kinetic_energy,
                      double eta_seconds) {
  const auto now = std::chrono::steady_clock::now();
  particle_steps_ += static_cast<double>(step - last_step_) * particles;
  last_step_ = step;
  const bool last = total_ > 0 && step == total_;
  if (tty_ && !last && std::chrono::duration<double>(now - last_draw_).count() < 0.2) return;
  last_draw_ = now;
  const double elapsed = std::chrono::duration<double>(now - start_).count();
  const double rate = elapsed > 0 ? particle_steps_ / elapsed : 0.0;
  double eta = (step > 0 && total_ > step) ? elapsed * (total_ - step) / step : -1.0;
  if (eta_seconds >= 0) eta = eta_seconds;
  char steps[64];
  if (total_ > 0)
    std::snprintf(steps, sizeof steps, "%lld/%lld", static_cast<long long>(step),
                  static_cast<long long>(total_));
  else
    std::snprintf(steps, sizeof steps, "%lld", static_cast<long long>(step));
  char eta_text[32] = "ETA ?";
  if (eta >= 0) std::snprintf(eta_text, sizeof eta_text, "ETA %.0fs", eta);
  if (tty_)
    std::fprintf(stderr, "\r\033[K[%s] step %s  t=%.4g  N=%d  %.3g particle-steps/s  %s", phase_.c_str(),
                 steps, sim_time, particles, rate, eta_text);
  else
    std::fprintf(stderr, "[%s] step %s t=%.6g N=%d KE=%.6g %.3g particle-steps/s %s\n", phase_.c_str(), steps,
                 sim_time, particles, kinetic_energy, rate, eta_text);
  std::fflush(stderr);
}

void Progress::finish() {
  if (tty_) std::fprintf(stderr, "\n");
}

}  // namespace kdem
