# kdem's modules. Each folder is a module; each module is one library target (two
# where it has host and device parts), and a target links only the modules below
# it (docs/architecture.md has the map):
#
#   host (no Kokkos)                       device (Kokkos)
#   kdem_io        io/                     kdem_core      core/ (engine, kernels, kdem run)
#   kdem_scene     scene/      -> io       kdem_hopper    hopper/      -> core, analysis
#   kdem_analysis  analysis/   -> scene    kdem_study     study/ runs  -> hopper, study_spec
#   kdem_study_spec study/ spec, analysis  kdem_accuracy  accuracy/    -> hopper, accuracy_spec
#   kdem_accuracy_spec accuracy/ files
#
# include/kdem/ holds the modules' public headers; a module's private headers
# (scene/scene_toml.hpp, core/kernels/, hopper/kernels.hpp, ...) are included by
# their path under src/, which only kdem's own targets see. Host targets define
# KDEM_HOST_ONLY and have no Kokkos on their include path: a CUDA build sends
# only the device targets to nvcc (Kokkos' compile launcher).

# The default scene and accuracy study are embedded in the binary from their files.
file(READ ${PROJECT_SOURCE_DIR}/scenes/hopper-default.toml KDEM_DEFAULT_SCENE)
configure_file(scene/default_scene.cpp.in ${CMAKE_CURRENT_BINARY_DIR}/default_scene.cpp @ONLY)
file(READ ${PROJECT_SOURCE_DIR}/scenes/accuracy-default.toml KDEM_DEFAULT_ACCURACY)
configure_file(accuracy/default_accuracy.cpp.in ${CMAKE_CURRENT_BINARY_DIR}/default_accuracy.cpp @ONLY)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/scenes/hopper-default.toml
                                                               ${PROJECT_SOURCE_DIR}/scenes/accuracy-default.toml)

# GCC 12 warns inside its own AVX-512 intrinsics, and inside Eigen's FullPivLU,
# when Eigen is used. In a HIP build hipcc (clang, which knows no such option)
# compiles the Kokkos sources among these and GCC the host ones.
set_source_files_properties(analysis/analysis.cpp analysis/fits.cpp analysis/stress.cpp study/study_analysis.cpp study/study_report.cpp
                            PROPERTIES COMPILE_OPTIONS -Wno-maybe-uninitialized)
if(NOT Kokkos_ENABLE_HIP)
  set_source_files_properties(accuracy/accuracy.cpp study/study.cpp PROPERTIES COMPILE_OPTIONS
                              -Wno-maybe-uninitialized)
endif()
# The plots need a Python with h5py and matplotlib: Debian's (scripts/setup.sh
# installs them there), not whichever python3 comes first on PATH. The scripts are
# found installed beside the binary (share/kdem/tools) or else in this source tree
# (io/scripts.cpp).
find_program(KDEM_PYTHON python3 PATHS /usr/bin NO_DEFAULT_PATH)
if(NOT KDEM_PYTHON)
  find_program(KDEM_PYTHON python3)
endif()
configure_file(${PROJECT_SOURCE_DIR}/cmake/build_config.hpp.in ${PROJECT_BINARY_DIR}/generated/build_config.hpp @ONLY)

# kdem_module(NAME HOST|DEVICE SOURCES ... DEPS ... [PRIVATE_DEPS ...]): a static
# library of a module. DEPS are the modules (and libraries) it exposes, PRIVATE_DEPS
# those only its sources use.
function(kdem_module name kind)
  cmake_parse_arguments(M "" "" "SOURCES;DEPS;PRIVATE_DEPS" ${ARGN})
  add_library(${name} STATIC ${M_SOURCES})
  target_include_directories(${name} PUBLIC ${PROJECT_SOURCE_DIR}/include
                             PRIVATE ${PROJECT_SOURCE_DIR}/src ${PROJECT_BINARY_DIR}/generated)
  target_include_directories(${name} SYSTEM PRIVATE ${HDF5_C_INCLUDE_DIRS} ${HDF5_INCLUDE_DIRS})
  target_compile_definitions(${name} PRIVATE ${HDF5_C_DEFINITIONS} ${HDF5_DEFINITIONS})
  if(kind STREQUAL "HOST")
    target_compile_definitions(${name} PRIVATE KDEM_HOST_ONLY)
  else()
    list(APPEND M_DEPS Kokkos::kokkos kdem_device_flags)
  endif()
  target_link_libraries(${name} PUBLIC ${M_DEPS} PRIVATE ${M_PRIVATE_DEPS} kdem_warnings)
endfunction()

kdem_module(kdem_io HOST
  SOURCES io/io.cpp io/h5.cpp io/durable.cpp io/memory.cpp io/snapshot.cpp io/progress.cpp io/scripts.cpp io/stop_signal.cpp
  DEPS ${HDF5_C_LIBRARIES} PRIVATE_DEPS ZLIB::ZLIB)
# The job (MPI ranks or one process), work dealing, file locks and shards:
# host code; MPI stays private to it (include/kdem/cluster.hpp has no MPI).
kdem_module(kdem_cluster HOST
  SOURCES cluster/job.cpp cluster/deal.cpp cluster/file_lock.cpp cluster/shard.cpp
  DEPS kdem_io PRIVATE_DEPS Threads::Threads)
if(KDEM_HAVE_MPI)
  target_link_libraries(kdem_cluster PRIVATE MPI::MPI_C)
  # The C API only: no MPI C++ bindings (deprecated; they need libmpi_cxx).
  target_compile_definitions(kdem_cluster PRIVATE KDEM_HAVE_MPI OMPI_SKIP_MPICXX=1 MPICH_SKIP_MPICXX=1)
endif()
kdem_module(kdem_scene HOST
  SOURCES scene/scene.cpp scene/stability.cpp ${CMAKE_CURRENT_BINARY_DIR}/default_scene.cpp
  DEPS kdem_io)
target_include_directories(kdem_scene SYSTEM PRIVATE ${TOMLPP_INCLUDE_DIR})
# LAMMPS input scripts (`kdem lammps`): atoms, the command language, the scene
# a script describes. Host code.
kdem_module(kdem_lammps HOST SOURCES lammps/atoms.cpp lammps/dump.cpp lammps/formula.cpp lammps/input.cpp lammps/output.cpp lammps/scene.cpp
  lammps/scene_atoms.cpp lammps/scene_computes.cpp lammps/scene_groups.cpp lammps/scene_velocity.cpp lammps/script.cpp
  DEPS kdem_scene)
kdem_module(kdem_analysis HOST
  SOURCES analysis/analysis.cpp analysis/fits.cpp analysis/seed_errors.cpp analysis/stress.cpp
  DEPS kdem_scene PRIVATE_DEPS Eigen3::Eigen)
kdem_module(kdem_study_spec HOST
  SOURCES study/study_spec.cpp study/study_analysis.cpp study/study_report.cpp
  DEPS kdem_scene kdem_analysis PRIVATE_DEPS nlohmann_json::nlohmann_json)
target_include_directories(kdem_study_spec SYSTEM PRIVATE ${TOMLPP_INCLUDE_DIR})
kdem_module(kdem_accuracy_spec HOST
  SOURCES accuracy/accuracy_config.cpp accuracy/reference.cpp ${CMAKE_CURRENT_BINARY_DIR}/default_accuracy.cpp
  DEPS kdem_scene)
target_include_directories(kdem_accuracy_spec SYSTEM PRIVATE ${TOMLPP_INCLUDE_DIR})
# The fuzz build (cmake/fuzz.cmake) needs only the host modules above.
if(KDEM_FUZZ)
  return()
endif()

set(KDEM_CORE_SOURCES core/engine.cpp core/engine_state.cpp core/engine_checks.cpp core/run.cpp core/state_file.cpp)
set_property(GLOBAL PROPERTY KDEM_CORE_SOURCES ${KDEM_CORE_SOURCES})
kdem_module(kdem_core DEVICE
  SOURCES ${KDEM_CORE_SOURCES}
  DEPS kdem_scene PRIVATE_DEPS nlohmann_json::nlohmann_json)
# The engine on another backend of the Kokkos build, kdem_core_<Backend>, for the
# per-backend engine tests (tests/CMakeLists.txt). Never linked beside kdem_core:
# both define kdem::Engine.
function(kdem_core_for_backend backend)
  get_property(core_sources GLOBAL PROPERTY KDEM_CORE_SOURCES)
  list(TRANSFORM core_sources PREPEND ${PROJECT_SOURCE_DIR}/src/ OUTPUT_VARIABLE sources)
  kdem_module(kdem_core_${backend} DEVICE
    SOURCES ${sources}
    DEPS kdem_scene PRIVATE_DEPS nlohmann_json::nlohmann_json)
  kdem_backend_type(${backend} space)
  target_compile_definitions(kdem_core_${backend} PUBLIC KDEM_EXECSPACE=${space})
endfunction()
kdem_module(kdem_hopper DEVICE
  SOURCES hopper/fill.cpp hopper/checkpoint.cpp hopper/results.cpp hopper/protocol.cpp
  DEPS kdem_core kdem_analysis PRIVATE_DEPS nlohmann_json::nlohmann_json)
kdem_module(kdem_study DEVICE
  SOURCES study/study.cpp study/plan.cpp study/status.cpp
  DEPS kdem_hopper kdem_study_spec kdem_cluster PRIVATE_DEPS nlohmann_json::nlohmann_json)
# `kdem lammps`: a script's runs on the engine (the host module lammps reads it).
kdem_module(kdem_lammps_run DEVICE
  SOURCES lammps_run/script_run.cpp lammps_run/script_checkpoint.cpp
  DEPS kdem_lammps kdem_core PRIVATE_DEPS nlohmann_json::nlohmann_json)
kdem_module(kdem_accuracy DEVICE
  SOURCES accuracy/accuracy.cpp
  DEPS kdem_hopper kdem_accuracy_spec PRIVATE_DEPS nlohmann_json::nlohmann_json Eigen3::Eigen)

# Every header compiles on its own: one translation unit per header that includes
# only it (built with everything else, so a header that leans on an include it
# does not make fails the build). Host headers are compiled without Kokkos on the
# include path, so one that pulls Kokkos in fails too.
set(KDEM_DEVICE_HEADERS include/kdem/compat.hpp include/kdem/engine.hpp include/kdem/exec_space.hpp
    include/kdem/particles.hpp include/kdem/run.hpp src/core/run_summary.hpp src/hopper/kernels.hpp
    src/hopper/detail.hpp src/core/engine_impl.hpp src/core/state_file.hpp src/lammps_run/script_checkpoint.hpp)
file(GLOB KDEM_HEADERS CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/include/kdem/*.hpp ${PROJECT_SOURCE_DIR}/src/*/*.hpp
     ${PROJECT_SOURCE_DIR}/src/*/kernels/*.hpp)
set(KDEM_HOST_HEADER_TUS "")
set(KDEM_DEVICE_HEADER_TUS "")
foreach(header ${KDEM_HEADERS})
  file(RELATIVE_PATH rel ${PROJECT_SOURCE_DIR} ${header})
  string(REGEX REPLACE "^(include|src)/" "" inc ${rel})
  string(REPLACE "/" "_" stem ${rel})
  set(tu ${CMAKE_CURRENT_BINARY_DIR}/header_check/${stem}.cpp)
  file(CONFIGURE OUTPUT ${tu} CONTENT "#include \"${inc}\"\n")
  if(rel IN_LIST KDEM_DEVICE_HEADERS OR rel MATCHES "/kernels/")
    list(APPEND KDEM_DEVICE_HEADER_TUS ${tu})
  else()
    list(APPEND KDEM_HOST_HEADER_TUS ${tu})
  endif()
endforeach()
# A GPU tree (CI's CUDA and HIP stages) sets KDEM_HEADER_CHECKS=device: its host headers
# go through the same host compiler the OpenMP tree has already checked them with.
if(KDEM_HEADER_CHECKS STREQUAL "all")
  add_library(kdem_header_check_host OBJECT ${KDEM_HOST_HEADER_TUS})
  target_compile_definitions(kdem_header_check_host PRIVATE KDEM_HOST_ONLY)
  target_include_directories(kdem_header_check_host PRIVATE ${PROJECT_SOURCE_DIR}/src)
  target_include_directories(kdem_header_check_host SYSTEM PRIVATE ${TOMLPP_INCLUDE_DIR} ${HDF5_C_INCLUDE_DIRS}
                                                                   ${HDF5_INCLUDE_DIRS})
  target_link_libraries(kdem_header_check_host PRIVATE kdem_study_spec kdem_accuracy_spec nlohmann_json::nlohmann_json
                                                       Eigen3::Eigen kdem_warnings)
endif()
if(NOT KDEM_HEADER_CHECKS STREQUAL "none")
  add_library(kdem_header_check OBJECT ${KDEM_DEVICE_HEADER_TUS})
  target_include_directories(kdem_header_check PRIVATE ${PROJECT_SOURCE_DIR}/src)
  target_link_libraries(kdem_header_check PRIVATE kdem_core nlohmann_json::nlohmann_json kdem_warnings)
endif()
