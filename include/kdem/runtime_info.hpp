// What a run was built and run with: kdem's version, the Kokkos backend and
// version, and the threads (plain data, for outputs; filled by runtime_info()).
#pragma once

#include <string>

namespace kdem {

struct RuntimeInfo {
  std::string kdem_version;
  std::string backend;
  std::string kokkos_version;
  int threads = 1;
};

}  // namespace kdem
