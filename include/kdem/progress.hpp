// Progress reporting: a live status line on a terminal, plain log lines otherwise.
#pragma once

#include <chrono>
#include <cstdint>
#include <string>

namespace kdem {

class Progress {
 public:
  // `every` is the step interval of plain log lines (not a terminal).
  Progress(std::string phase, std::int64_t total_steps, std::int64_t every);
  // eta_seconds < 0: estimated from the step count (total_steps > 0).
  void update(std::int64_t step, double sim_time, int particles, double kinetic_energy,
              double eta_seconds = -1);
  void set_phase(const std::string& phase) { phase_ = phase; }
  void finish();
  bool wants_update(std::int64_t step) const;
  // The step the run starts from (a resumed run's): the rate counts from it.
  void begin_at(std::int64_t step) { last_step_ = step; }

 private:
  std::string phase_;
  std::int64_t total_;
  std::int64_t every_;
  bool tty_;
  std::chrono::steady_clock::time_point start_, last_draw_;
  double particle_steps_ = 0.0;
  std::int64_t last_step_ = 0;
};

}  // namespace kdem
