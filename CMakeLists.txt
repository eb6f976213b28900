cmake_minimum_required(VERSION 3.16)
project(kdem VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(KDEM_BUILD_TESTS "Build the GoogleTest suite" ON)
set(KDEM_HEADER_CHECKS "all" CACHE STRING "Header self-containment checks: all, device (Kokkos headers only) or none")
set_property(CACHE KDEM_HEADER_CHECKS PROPERTY STRINGS all device none)
if(NOT KDEM_HEADER_CHECKS MATCHES "^(all|device|none)$")
  message(FATAL_ERROR "KDEM_HEADER_CHECKS is '${KDEM_HEADER_CHECKS}': give all, device or none")
endif()
# kdem is built where it runs (scripts/build.sh), so it targets this CPU's vector
# units by default (about 15% faster here); turn off for a portable binary.
option(KDEM_NATIVE "Compile for the build machine's CPU (-march=native)" ON)
set(KDEM_SANITIZE "" CACHE STRING "Sanitizers to build with, e.g. address,undefined")
# The fuzz build (scripts/fuzz.sh): clang, the host readers and tests/fuzz/ only.
option(KDEM_FUZZ "Build only the libFuzzer targets of tests/fuzz (clang, no Kokkos)" OFF)
if(KDEM_FUZZ)
  include(cmake/fuzz.cmake)
  return()
endif()

# Kokkos: a user's own install via -DKokkos_ROOT=..., else the project-local OpenMP
# build made by scripts/setup.sh.
if(NOT Kokkos_ROOT AND NOT DEFINED ENV{Kokkos_ROOT})
  list(APPEND CMAKE_PREFIX_PATH "${CMAKE_CURRENT_SOURCE_DIR}/.deps/kokkos")
endif()
find_package(Kokkos 3.4 REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(HDF5 REQUIRED COMPONENTS C)
find_package(ZLIB REQUIRED)  # CRC-32 of sealed files (zlib1g-dev, which libhdf5-dev pulls in)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_path(TOMLPP_INCLUDE_DIR toml++/toml.h REQUIRED)
# MPI is optional (docs/cluster.md): found (Debian libopenmpi-dev, installed by
# scripts/setup.sh) gives a kdem whose `kdem study` spreads over the ranks of an
# MPI job; without it everything else builds and runs the same.
set(KDEM_MPI "AUTO" CACHE STRING "Build with MPI: AUTO (if found), ON (required) or OFF")
set_property(CACHE KDEM_MPI PROPERTY STRINGS AUTO ON OFF)
set(KDEM_HAVE_MPI OFF)
if(NOT KDEM_MPI STREQUAL "OFF")
  if(KDEM_MPI STREQUAL "ON")
    find_package(MPI REQUIRED COMPONENTS C)
  else()
    find_package(MPI COMPONENTS C)
  endif()
  if(MPI_C_FOUND)
    set(KDEM_HAVE_MPI ON)
  endif()
endif()
find_package(Threads REQUIRED)
message(STATUS "kdem: MPI ${KDEM_HAVE_MPI}")

message(STATUS "kdem: Kokkos ${Kokkos_VERSION} at ${Kokkos_DIR}")
# kdem_backend_type(BACKEND OUT): the C++ name of a Kokkos execution space (Kokkos
# 3.x keeps HIP in Kokkos::Experimental, 4.x in Kokkos).
function(kdem_backend_type backend out)
  if(backend STREQUAL "HIP" AND Kokkos_VERSION VERSION_LESS 4.0)
    set(${out} "Kokkos::Experimental::HIP" PARENT_SCOPE)
  else()
    set(${out} "Kokkos::${backend}" PARENT_SCOPE)
  endif()
endfunction()
# A CUDA Kokkos: CMAKE_CXX_COMPILER stays a host compiler and Kokkos' compile
# launcher sends only the sources of targets that link Kokkos to nvcc (toml++
# does not compile under nvcc; the host modules never link Kokkos). With the
# Kokkos of `scripts/setup.sh --cuda` that is its kdem-nvcc (Debian's nvcc 11.8
# and g++-11); with another CUDA Kokkos, its own nvcc_wrapper. Device code gets
# no fused multiply-add, as host code gets -ffp-contract=off: the GPU then
# computes what the CPU computes (docs/gpu.md).
if(Kokkos_ENABLE_CUDA)
  get_filename_component(KDEM_KOKKOS_PREFIX "${Kokkos_DIR}/../../.." ABSOLUTE)
  if(EXISTS "${KDEM_KOKKOS_PREFIX}/bin/kdem-nvcc")
    kokkos_compilation(GLOBAL COMPILER "${KDEM_KOKKOS_PREFIX}/bin/kdem-nvcc")
  endif()
  message(STATUS "kdem: CUDA build (Kokkos sources through nvcc, the others through ${CMAKE_CXX_COMPILER})")
endif()
# A HIP Kokkos, the same way: Kokkos' sources through its hipcc, the host modules
# through CMAKE_CXX_COMPILER, so hipcc never compiles a file without an offload
# architecture (it would probe for a GPU with rocm_agent_enumerator). Kokkos 3.4.1
# builds for gfx908 alone; each other gfx of KDEM_HIP_ARCH is one more code object
# (the list scripts/setup.sh --hip built the Kokkos with, when it made it).
set(KDEM_DEVICE_ARCHS "")
if(Kokkos_ENABLE_HIP)
  get_filename_component(KDEM_KOKKOS_PREFIX "${Kokkos_DIR}/../../.." ABSOLUTE)
  set(KDEM_HIP_ARCH_DEFAULT "gfx90a gfx908")
  if(EXISTS "${KDEM_KOKKOS_PREFIX}/.kdem-hip-arch")
    file(STRINGS "${KDEM_KOKKOS_PREFIX}/.kdem-hip-arch" KDEM_HIP_ARCH_DEFAULT LIMIT_COUNT 1)
  endif()
  set(KDEM_HIP_ARCH "${KDEM_HIP_ARCH_DEFAULT}" CACHE STRING "AMD GPU architectures of the HIP build (gfx names)")
  separate_arguments(KDEM_HIP_ARCH_LIST UNIX_COMMAND "${KDEM_HIP_ARCH}")
  list(APPEND KDEM_HIP_ARCH_LIST gfx908)  # Kokkos' own VEGA908
  list(REMOVE_DUPLICATES KDEM_HIP_ARCH_LIST)
  list(SORT KDEM_HIP_ARCH_LIST)
  set(KDEM_HIP_OFFLOAD "")
  foreach(arch ${KDEM_HIP_ARCH_LIST})
    if(NOT arch MATCHES "^gfx[0-9a-f]+$")
      message(FATAL_ERROR "KDEM_HIP_ARCH: '${arch}' is not a gfx name (for example gfx90a)")
    endif()
    if(NOT arch STREQUAL "gfx908")
      list(APPEND KDEM_HIP_OFFLOAD "--offload-arch=${arch}")
    endif()
  endforeach()
  # Kokkos' own kernels (deep copies, reductions) need code for every gfx too.
  if(EXISTS "${KDEM_KOKKOS_PREFIX}/.kdem-hip-arch")
    separate_arguments(kokkos_archs UNIX_COMMAND "${KDEM_HIP_ARCH_DEFAULT}")
    foreach(arch ${KDEM_HIP_ARCH_LIST})
      if(NOT arch IN_LIST kokkos_archs)
        message(FATAL_ERROR "KDEM_HIP_ARCH has ${arch}, but the Kokkos at ${KDEM_KOKKOS_PREFIX} was built for "
                            "${KDEM_HIP_ARCH_DEFAULT} only: rebuild it with KDEM_HIP_ARCH=\"${KDEM_HIP_ARCH}\" "
                            "bash scripts/setup.sh --hip")
      endif()
    endforeach()
  endif()
  string(REPLACE ";" " " KDEM_DEVICE_ARCHS "${KDEM_HIP_ARCH_LIST}")
  kokkos_compilation(GLOBAL)
  message(STATUS "kdem: HIP build for ${KDEM_DEVICE_ARCHS} (Kokkos sources through hipcc, the others through "
                 "${CMAKE_CXX_COMPILER})")
endif()

add_library(kdem_warnings INTERFACE)
target_compile_options(kdem_warnings INTERFACE -Wall -Wextra -Wshadow -Wno-unknown-pragmas)
# No fused multiply-add contraction: results stay bit-identical between native and
# portable builds (and the exact i<->j antisymmetry of contact terms holds by
# construction).
target_compile_options(kdem_warnings INTERFACE -ffp-contract=off)
# Targets that link Kokkos (compiled by nvcc in a CUDA build) also link this:
# no fused multiply-add in device code either.
add_library(kdem_device_flags INTERFACE)
if(Kokkos_ENABLE_CUDA)
  target_compile_options(kdem_device_flags INTERFACE --fmad=false)
elseif(Kokkos_ENABLE_HIP)
  # hipcc contracts device code unless told not to (-ffp-contract=off above is for
  # host and device alike); the extra code objects go here.
  target_compile_options(kdem_device_flags INTERFACE ${KDEM_HIP_OFFLOAD})
  # Code objects are made at compile time (Kokkos' -fno-gpu-rdc); the link is told
  # the architectures only so that hipcc does not probe for a GPU there either.
  list(TRANSFORM KDEM_HIP_ARCH_LIST PREPEND "--offload-arch=" OUTPUT_VARIABLE KDEM_HIP_LINK_ARCHS)
  target_link_options(kdem_device_flags INTERFACE ${KDEM_HIP_LINK_ARCHS})
endif()
# GCC's straight-line (SLP) vectoriser packs pairs of the contact law's scalar
# components into 2-wide vectors, paying shuffles and store-forwarding stalls; the
# kernels run ~5% faster without it (measured on the bench hopper, same results to
# the bit: SLP does not change the arithmetic). Loop vectorisation stays on.
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND NOT Kokkos_ENABLE_CUDA AND NOT Kokkos_ENABLE_HIP)
  target_compile_options(kdem_warnings INTERFACE -fno-tree-slp-vectorize)
  # errno is never read; without it GCC can vectorise sqrt (the lane kernels:
  # kernels/forces.hpp). The values are unchanged (IEEE sqrt either way).
  target_compile_options(kdem_warnings INTERFACE -fno-math-errno)
endif()
set(KDEM_HOST_ARCH "portable")
if(KDEM_NATIVE AND NOT Kokkos_ENABLE_CUDA AND NOT Kokkos_ENABLE_HIP)
  include(CheckCXXCompilerFlag)
  check_cxx_compiler_flag(-march=native KDEM_HAS_MARCH_NATIVE)
  if(KDEM_HAS_MARCH_NATIVE)
    target_compile_options(kdem_warnings INTERFACE -march=native)
    set(KDEM_HOST_ARCH "native")
  endif()
endif()
# What the host code was compiled for (runtime_info(), via build_config.hpp).
if(KDEM_SANITIZE)
  target_compile_options(kdem_warnings INTERFACE -fsanitize=${KDEM_SANITIZE} -fno-omit-frame-pointer)
  target_link_options(kdem_warnings INTERFACE -fsanitize=${KDEM_SANITIZE})
endif()

# The modules (src/<module>/, one or two library targets each; docs/architecture.md)
# and the header self-containment checks.
add_subdirectory(src)

add_executable(kdem apps/kdem.cpp)
add_subdirectory(bench)
target_link_libraries(kdem PRIVATE kdem_study kdem_accuracy kdem_lammps_run CLI11::CLI11 kdem_warnings)

include(GNUInstallDirs)
install(TARGETS kdem RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(PROGRAMS tools/kdem_plot.py tools/kdem_accuracy_plot.py tools/kdem_study_plot.py
        DESTINATION ${CMAKE_INSTALL_DATADIR}/kdem/tools)

if(KDEM_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
