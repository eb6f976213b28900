cmake_minimum_required(VERSION 3.16)
project(kdem VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(KDEM_BUILD_TESTS "Build the GoogleTest suite" ON)
# kdem is built where it runs (scripts/build.sh), so it targets this CPU's vector
# units by default (about 15% faster here); turn off for a portable binary.
option(KDEM_NATIVE "Compile for the build machine's CPU (-march=native)" ON)
set(KDEM_SANITIZE "" CACHE STRING "Sanitizers to build with, e.g. address,undefined")

# Kokkos: a user's own install via -DKokkos_ROOT=..., else the project-local OpenMP
# build made by scripts/setup.sh.
if(NOT Kokkos_ROOT AND NOT DEFINED ENV{Kokkos_ROOT})
  list(APPEND CMAKE_PREFIX_PATH "${CMAKE_CURRENT_SOURCE_DIR}/.deps/kokkos")
endif()
find_package(Kokkos 3.4 REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(HDF5 REQUIRED COMPONENTS C)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_path(TOMLPP_INCLUDE_DIR toml++/toml.h REQUIRED)

# GCC 12 warns inside its own AVX-512 intrinsics when Eigen uses them.
set_source_files_properties(src/analysis.cpp src/accuracy.cpp src/fits.cpp src/stress.cpp src/study.cpp PROPERTIES COMPILE_OPTIONS -Wno-maybe-uninitialized)

message(STATUS "kdem: Kokkos ${Kokkos_VERSION} at ${Kokkos_DIR}")

add_library(kdem_warnings INTERFACE)
target_compile_options(kdem_warnings INTERFACE -Wall -Wextra -Wshadow -Wno-unknown-pragmas)
# No fused multiply-add contraction: results stay bit-identical between native and
# portable builds (and the exact i<->j antisymmetry of contact terms holds by
# construction).
target_compile_options(kdem_warnings INTERFACE -ffp-contract=off)
# GCC's straight-line (SLP) vectoriser packs pairs of the contact law's scalar
# components into 2-wide vectors, paying shuffles and store-forwarding stalls; the
# kernels run ~5% faster without it (measured on the bench hopper, same results to
# the bit: SLP does not change the arithmetic). Loop vectorisation stays on.
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND NOT Kokkos_ENABLE_CUDA AND NOT Kokkos_ENABLE_HIP)
  target_compile_options(kdem_warnings INTERFACE -fno-tree-slp-vectorize)
endif()
if(KDEM_NATIVE AND NOT Kokkos_ENABLE_CUDA AND NOT Kokkos_ENABLE_HIP)
  include(CheckCXXCompilerFlag)
  check_cxx_compiler_flag(-march=native KDEM_HAS_MARCH_NATIVE)
  if(KDEM_HAS_MARCH_NATIVE)
    target_compile_options(kdem_warnings INTERFACE -march=native)
  endif()
endif()
if(KDEM_SANITIZE)
  target_compile_options(kdem_warnings INTERFACE -fsanitize=${KDEM_SANITIZE} -fno-omit-frame-pointer)
  target_link_options(kdem_warnings INTERFACE -fsanitize=${KDEM_SANITIZE})
endif()

# The default scene is embedded in the binary from its scene file.
file(READ ${CMAKE_CURRENT_SOURCE_DIR}/scenes/hopper-default.toml KDEM_DEFAULT_SCENE)
configure_file(src/default_scene.cpp.in ${CMAKE_CURRENT_BINARY_DIR}/default_scene.cpp @ONLY)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS scenes/hopper-default.toml)
# ... and so is the default of `kdem accuracy`.
file(READ ${CMAKE_CURRENT_SOURCE_DIR}/scenes/accuracy-default.toml KDEM_DEFAULT_ACCURACY)
configure_file(src/default_accuracy.cpp.in ${CMAKE_CURRENT_BINARY_DIR}/default_accuracy.cpp @ONLY)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS scenes/accuracy-default.toml)

# Host code (no Kokkos): scene, study and accuracy files (the only users of
# toml++), fits and analysis, HDF5 and text outputs, the plotting scripts. A CUDA
# build compiles none of it with nvcc.
add_library(kdem_host STATIC
  ${CMAKE_CURRENT_BINARY_DIR}/default_scene.cpp
  ${CMAKE_CURRENT_BINARY_DIR}/default_accuracy.cpp
  src/accuracy_config.cpp
  src/analysis.cpp
  src/fits.cpp
  src/h5.cpp
  src/io.cpp
  src/progress.cpp
  src/reference.cpp
  src/scene.cpp
  src/scripts.cpp
  src/snapshot.cpp
  src/stability.cpp
  src/stress.cpp
  src/study_analysis.cpp
  src/study_spec.cpp)
target_include_directories(kdem_host PUBLIC
  ${CMAKE_CURRENT_SOURCE_DIR}/include
  ${CMAKE_CURRENT_SOURCE_DIR})
target_include_directories(kdem_host SYSTEM PRIVATE ${TOMLPP_INCLUDE_DIR} ${HDF5_C_INCLUDE_DIRS} ${HDF5_INCLUDE_DIRS})
target_compile_definitions(kdem_host PUBLIC KDEM_VERSION="${PROJECT_VERSION}")
target_compile_definitions(kdem_host PRIVATE KDEM_HOST_ONLY ${HDF5_C_DEFINITIONS} ${HDF5_DEFINITIONS})
target_link_libraries(kdem_host PUBLIC ${HDF5_C_LIBRARIES}
  PRIVATE nlohmann_json::nlohmann_json Eigen3::Eigen kdem_warnings)

# The engine and everything that runs it (Kokkos; no toml++ on its include path).
add_library(kdem_core STATIC
  src/accuracy.cpp
  src/engine.cpp
  src/hopper.cpp
  src/plan.cpp
  src/run.cpp
  src/study.cpp)
target_include_directories(kdem_core SYSTEM PRIVATE ${HDF5_C_INCLUDE_DIRS} ${HDF5_INCLUDE_DIRS})
target_compile_definitions(kdem_core PRIVATE ${HDF5_C_DEFINITIONS} ${HDF5_DEFINITIONS})
target_link_libraries(kdem_core PUBLIC kdem_host Kokkos::kokkos
  PRIVATE nlohmann_json::nlohmann_json Eigen3::Eigen kdem_warnings)

# Every header compiles on its own: one translation unit per header that includes
# only it (built with everything else, so a header that leans on an include it
# does not make fails the build). Host headers are compiled without Kokkos on the
# include path, so one that pulls Kokkos in fails too.
set(KDEM_DEVICE_HEADERS include/kdem/compat.hpp include/kdem/engine.hpp include/kdem/exec_space.hpp
    include/kdem/particles.hpp include/kdem/run.hpp src/run_summary.hpp)
file(GLOB KDEM_HEADERS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/include/kdem/*.hpp
     ${CMAKE_CURRENT_SOURCE_DIR}/kernels/*.hpp ${CMAKE_CURRENT_SOURCE_DIR}/src/*.hpp)
set(KDEM_HOST_HEADER_TUS "")
set(KDEM_DEVICE_HEADER_TUS "")
foreach(header ${KDEM_HEADERS})
  file(RELATIVE_PATH rel ${CMAKE_CURRENT_SOURCE_DIR} ${header})
  string(REGEX REPLACE "^include/" "" inc ${rel})
  string(REPLACE "/" "_" stem ${rel})
  set(tu ${CMAKE_CURRENT_BINARY_DIR}/header_check/${stem}.cpp)
  file(CONFIGURE OUTPUT ${tu} CONTENT "#include \"${inc}\"\n")
  if(rel IN_LIST KDEM_DEVICE_HEADERS OR rel MATCHES "^kernels/")
    list(APPEND KDEM_DEVICE_HEADER_TUS ${tu})
  else()
    list(APPEND KDEM_HOST_HEADER_TUS ${tu})
  endif()
endforeach()
add_library(kdem_header_check_host OBJECT ${KDEM_HOST_HEADER_TUS})
target_compile_definitions(kdem_header_check_host PRIVATE KDEM_HOST_ONLY)
target_include_directories(kdem_header_check_host SYSTEM PRIVATE ${TOMLPP_INCLUDE_DIR} ${HDF5_C_INCLUDE_DIRS}
                                                                 ${HDF5_INCLUDE_DIRS})
target_link_libraries(kdem_header_check_host PRIVATE kdem_host nlohmann_json::nlohmann_json Eigen3::Eigen
                                                     kdem_warnings)
add_library(kdem_header_check OBJECT ${KDEM_DEVICE_HEADER_TUS})
target_link_libraries(kdem_header_check PRIVATE kdem_core nlohmann_json::nlohmann_json kdem_warnings)

add_executable(kdem apps/kdem.cpp)
target_link_libraries(kdem PRIVATE kdem_core CLI11::CLI11 kdem_warnings)
# The plots need a Python with h5py and matplotlib: Debian's (scripts/setup.sh
# installs them there), not whichever python3 comes first on PATH. The scripts are
# found installed beside the binary (share/kdem/tools) or else in this source tree
# (src/scripts.cpp).
find_program(KDEM_PYTHON python3 PATHS /usr/bin NO_DEFAULT_PATH)
if(NOT KDEM_PYTHON)
  find_program(KDEM_PYTHON python3)
endif()
set_source_files_properties(src/scripts.cpp PROPERTIES COMPILE_DEFINITIONS
  "KDEM_PYTHON=\"${KDEM_PYTHON}\";KDEM_SOURCE_TOOLS_DIR=\"${CMAKE_CURRENT_SOURCE_DIR}/tools\"")

include(GNUInstallDirs)
install(TARGETS kdem RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(PROGRAMS tools/kdem_plot.py tools/kdem_accuracy_plot.py tools/kdem_study_plot.py
        DESTINATION ${CMAKE_INSTALL_DATADIR}/kdem/tools)

if(KDEM_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
