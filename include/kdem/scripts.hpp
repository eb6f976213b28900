// The Python plotting scripts kdem runs (tools/*.py): where they are and how they
// are started. Host code only.
#pragma once

#include <filesystem>
#include <string>

namespace kdem {

// The interpreter: $KDEM_PYTHON if set, else the python3 found at build time
// (Debian's, which has h5py and matplotlib), else python3 on PATH.
std::string python_interpreter();

// tools/<name>: installed beside the binary (<prefix>/share/kdem/tools/<name>,
// from `cmake --install`) when that exists, else in the source tree the binary
// was built from. Empty when neither exists.
std::filesystem::path plot_script(const std::string& name);

// `python script out_dir`, started with an argument vector (posix_spawnp: no
// shell); the script's exit status (1 when it did not run, 127 when no script
// was found).
int run_plot_script(const std::string& name, const std::string& out_dir);

}  // namespace kdem
