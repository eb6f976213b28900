// The errors kdem stops with: bad input (exit 2), a simulation that became
// invalid (exit 3), an output that could not be written (exit 4) and a stop
// signal in a command that runs many simulations (exit 130). Host-only, so every
// module can throw them.
#pragma once

#include <stdexcept>

namespace kdem {

// Bad user input: the message says what is wrong, where, and how to fix it.
class InputError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// The simulation became invalid (non-finite values, overlap beyond the limit).
// The message names the step, the particle id(s) and the likely cause.
class SimulationError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// An output could not be written (a full disk, a file-size limit, permissions).
// What was written before is intact: the message names the file and the cause.
class OutputError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// SIGINT or SIGTERM stopped a command of many runs between or inside them
// (kdem accuracy's ladder): what finished is kept; the message says where.
class Interrupted : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// SIGINT and SIGTERM set a flag instead of ending the process, from the first
// call on, for the rest of it: a signal that lands between two runs (a study's
// replicas, a script's runs) stays set, so the next run stops at once and says
// so, not a default handler that ends the process without a word.
void install_stop_signals();
// The signal that asked to stop (0: none yet).
int stop_signal();

}  // namespace kdem
