# One GoogleTest executable per tests/test_*.cpp, so each file builds on its own.
find_package(GTest REQUIRED)
include(GoogleTest)
find_program(KDEM_LMP lmp)
if(NOT KDEM_LMP)
  message(WARNING "lmp (Debian package lammps) not found: LAMMPS parity tests will fail; run scripts/setup.sh")
  set(KDEM_LMP "")
endif()

add_library(kdem_test_main OBJECT test_main.cc)
target_link_libraries(kdem_test_main PRIVATE Kokkos::kokkos GTest::gtest)

file(GLOB KDEM_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp)
# The engine-level replica tests are built per backend, below.
list(REMOVE_ITEM KDEM_TEST_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/test_replicas.cpp)
# A test executable of `source` linking `libraries`, with what test_util.hpp needs.
function(kdem_test_executable name source)
  add_executable(${name} ${source} $<TARGET_OBJECTS:kdem_test_main>)
  target_link_libraries(${name} PRIVATE ${ARGN} GTest::gtest kdem_warnings)
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR}/src)
  target_compile_definitions(${name} PRIVATE
    KDEM_BINARY="$<TARGET_FILE:kdem>"
    KDEM_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    KDEM_LMP="${KDEM_LMP}")
  add_dependencies(${name} kdem)
endfunction()
foreach(src ${KDEM_TEST_SOURCES})
  get_filename_component(name ${src} NAME_WE)
  kdem_test_executable(${name} ${src} kdem_study kdem_accuracy)
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 120 PROPERTIES TIMEOUT 1200)
endforeach()

# The sources match .clang-format (scripts/check-format.sh names the files that do not).
add_test(NAME Format.SourcesMatchClangFormat COMMAND bash ${PROJECT_SOURCE_DIR}/scripts/check-format.sh)
# `cmake --install` rules: the installed binary finds the installed plotting scripts.
add_test(NAME Install.PlotScriptsBesideTheBinary
         COMMAND bash ${PROJECT_SOURCE_DIR}/tests/install_check.sh ${PROJECT_BINARY_DIR} ${PROJECT_SOURCE_DIR})
# The module rule (docs/architecture.md): every include stays within a module and
# the modules it links.
add_test(NAME Architecture.ModulesIncludeOnlyWhatTheyLink COMMAND ${KDEM_PYTHON} ${PROJECT_SOURCE_DIR}/scripts/check-modules.py)

# The engine's kernels and the engine on every backend this Kokkos build has
# (Cabana's harness). tests/backend/kernel_tests.hpp is compiled once per
# execution space, as test_kernels_<Backend> with suites Kernels_<Backend>;
# test_replicas.cpp once per backend as test_replicas_<Backend> (CTest names
# ending .<Backend>) against the engine built for it: kdem_core for Kokkos'
# default backend, kdem_core_<Backend> (src/CMakeLists.txt) for the others.
set(KDEM_TEST_BACKENDS "")
set(KDEM_DEFAULT_BACKEND "")
foreach(backend Cuda HIP OpenMP Threads Serial)  # Kokkos' order of preference
  string(TOUPPER ${backend} upper)
  if(upper IN_LIST Kokkos_DEVICES)
    list(APPEND KDEM_TEST_BACKENDS ${backend})
    if(NOT KDEM_DEFAULT_BACKEND)
      set(KDEM_DEFAULT_BACKEND ${backend})
    endif()
  endif()
endforeach()
set(KDEM_BACKEND_STATE_DIR ${CMAKE_CURRENT_BINARY_DIR}/backend-state)
file(MAKE_DIRECTORY ${KDEM_BACKEND_STATE_DIR})
foreach(backend ${KDEM_TEST_BACKENDS})
  set(tu ${CMAKE_CURRENT_BINARY_DIR}/test_kernels_${backend}.cpp)
  file(CONFIGURE OUTPUT ${tu} CONTENT "#define KDEM_TEST_EXECSPACE Kokkos::${backend}
#define KDEM_TEST_BACKEND ${backend}
#include \"backend/kernel_tests.hpp\"
")
  add_executable(test_kernels_${backend} ${tu} $<TARGET_OBJECTS:kdem_test_main>)
  target_include_directories(test_kernels_${backend} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR} ${PROJECT_SOURCE_DIR}/src)
  target_link_libraries(test_kernels_${backend} PRIVATE kdem_core GTest::gtest kdem_warnings)
  gtest_discover_tests(test_kernels_${backend} DISCOVERY_TIMEOUT 120 PROPERTIES TIMEOUT 600)

  set(core kdem_core)
  if(NOT backend STREQUAL KDEM_DEFAULT_BACKEND)
    kdem_core_for_backend(${backend})
    set(core kdem_core_${backend})
  endif()
  kdem_test_executable(test_replicas_${backend} test_replicas.cpp ${core})
  target_compile_definitions(test_replicas_${backend} PRIVATE
    KDEM_TEST_BACKEND_STATE="${KDEM_BACKEND_STATE_DIR}/${backend}.txt")
  gtest_discover_tests(test_replicas_${backend} TEST_SUFFIX .${backend} DISCOVERY_TIMEOUT 120
    PROPERTIES TIMEOUT 1200 FIXTURES_SETUP backend_state_${backend})
endforeach()
# The batch of Replicas.EachReplicaEqualsItsSingleRun, value for value the same on
# every backend (each test_replicas_<Backend> writes it to backend-state/).
list(GET KDEM_TEST_BACKENDS 0 first)
foreach(backend ${KDEM_TEST_BACKENDS})
  if(NOT backend STREQUAL first)
    add_test(NAME Backends.ReplicaBatchSameOn${first}And${backend}
             COMMAND ${CMAKE_COMMAND} -E compare_files ${KDEM_BACKEND_STATE_DIR}/${first}.txt
                     ${KDEM_BACKEND_STATE_DIR}/${backend}.txt)
    set_tests_properties(Backends.ReplicaBatchSameOn${first}And${backend} PROPERTIES
      FIXTURES_REQUIRED "backend_state_${first};backend_state_${backend}")
  endif()
endforeach()
message(STATUS "kdem: kernel and replica tests for the backends ${KDEM_TEST_BACKENDS} (default ${KDEM_DEFAULT_BACKEND})")
