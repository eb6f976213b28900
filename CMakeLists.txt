cmake_minimum_required(VERSION 3.16)
project(kdem VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(KDEM_BUILD_TESTS "Build the GoogleTest suite" ON)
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

message(STATUS "kdem: Kokkos ${Kokkos_VERSION} at ${Kokkos_DIR}")

add_library(kdem_warnings INTERFACE)
target_compile_options(kdem_warnings INTERFACE -Wall -Wextra -Wshadow -Wno-unknown-pragmas)
if(KDEM_SANITIZE)
  target_compile_options(kdem_warnings INTERFACE -fsanitize=${KDEM_SANITIZE} -fno-omit-frame-pointer)
  target_link_options(kdem_warnings INTERFACE -fsanitize=${KDEM_SANITIZE})
endif()

add_library(kdem_core STATIC
  src/engine.cpp
  src/io.cpp
  src/progress.cpp
  src/run.cpp
  src/scene.cpp)
target_include_directories(kdem_core PUBLIC
  ${CMAKE_CURRENT_SOURCE_DIR}/include
  ${CMAKE_CURRENT_SOURCE_DIR})
target_include_directories(kdem_core SYSTEM PRIVATE ${TOMLPP_INCLUDE_DIR})
target_compile_definitions(kdem_core PUBLIC KDEM_VERSION="${PROJECT_VERSION}")
target_link_libraries(kdem_core PUBLIC Kokkos::kokkos PRIVATE nlohmann_json::nlohmann_json kdem_warnings)

add_executable(kdem apps/kdem.cpp)
target_link_libraries(kdem PRIVATE kdem_core CLI11::CLI11 kdem_warnings)

if(KDEM_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
