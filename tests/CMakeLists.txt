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
