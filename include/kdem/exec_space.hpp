// The execution and memory space kdem runs in: Kokkos' default of the build
// (Serial, OpenMP, CUDA or HIP). Device-side code only.
#pragma once

#if defined(TOML_LIB_MAJOR) || defined(KDEM_HOST_ONLY)
#error "kdem/exec_space.hpp (Kokkos) in a host-only source or after toml++ (docs/architecture.md)"
#endif

#include <Kokkos_Core.hpp>

namespace kdem {

using ExecSpace = Kokkos::DefaultExecutionSpace;
using MemSpace = ExecSpace::memory_space;

}  // namespace kdem
