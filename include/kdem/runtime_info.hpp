// What a run was built and run with: kdem's version, the Kokkos backend and
// version, the threads, the device it ran on and the architectures the binary
// was compiled for (plain data, for outputs; filled by runtime_info()).
#pragma once

#include <string>

namespace kdem {

struct RuntimeInfo {
  std::string kdem_version;
  std::string backend;
  std::string kokkos_version;
  int threads = 1;
  bool host_backend = true;  // Serial or OpenMP: the particles' views in host memory
  std::string device;        // the GPU's name and compute capability, or the CPU's model name
  std::string architecture;  // host: native or portable; device: the Kokkos GPU architecture
};

}  // namespace kdem
