// The execution and memory space kdem runs in: Kokkos' default of the build
// (Serial, OpenMP, CUDA or HIP), or the one KDEM_EXECSPACE names (the engine
// libraries the per-backend tests link, tests/CMakeLists.txt). Device-side code only.
#pragma once

#if defined(TOML_LIB_MAJOR) || defined(KDEM_HOST_ONLY)
#error "kdem/exec_space.hpp (Kokkos) in a host-only source or after toml++ (docs/architecture.md)"
#endif

#include <Kokkos_Core.hpp>

namespace kdem {

#ifdef KDEM_EXECSPACE
using ExecSpace = KDEM_EXECSPACE;
#else
using ExecSpace = Kokkos::DefaultExecutionSpace;
#endif
using MemSpace = ExecSpace::memory_space;

}  // namespace kdem
