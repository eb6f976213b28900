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
foreach(src ${KDEM_TEST_SOURCES})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src} $<TARGET_OBJECTS:kdem_test_main>)
  target_link_libraries(${name} PRIVATE kdem_study kdem_accuracy GTest::gtest kdem_warnings)
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR}/src)
  target_compile_definitions(${name} PRIVATE
    KDEM_BINARY="$<TARGET_FILE:kdem>"
    KDEM_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    KDEM_LMP="${KDEM_LMP}")
  add_dependencies(${name} kdem)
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

# The engine's kernels on every backend this Kokkos build has (Cabana's harness):
# tests/backend/kernel_tests.hpp compiled once per execution space, as
# test_kernels_<Backend> with suites Kernels_<Backend>.
set(KDEM_TEST_BACKENDS "")
foreach(backend Serial OpenMP Cuda HIP)
  string(TOUPPER ${backend} upper)
  if(upper IN_LIST Kokkos_DEVICES)
    list(APPEND KDEM_TEST_BACKENDS ${backend})
  endif()
endforeach()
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
endforeach()
message(STATUS "kdem: kernel tests for the backends ${KDEM_TEST_BACKENDS}")
