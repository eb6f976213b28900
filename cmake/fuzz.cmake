# The fuzz build (-DKDEM_FUZZ=ON, scripts/fuzz.sh; docs/reliability.md): only the
# host modules that read user input (no Kokkos, no MPI, no GoogleTest suite) and
# the libFuzzer targets of tests/fuzz/, all under AddressSanitizer and UBSan.
# Included by the top-level CMakeLists.txt, which stops after it.
if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
  message(FATAL_ERROR "KDEM_FUZZ needs clang++ (libFuzzer): configure with -DCMAKE_CXX_COMPILER=clang++-14 "
                      "-DCMAKE_C_COMPILER=clang-14 (Debian packages clang-14 libclang-rt-14-dev)")
endif()
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(ZLIB REQUIRED)  # CRC-32 of sealed files (kdem_io)
find_package(HDF5 REQUIRED COMPONENTS C)
find_package(nlohmann_json 3 REQUIRED)
find_package(Threads REQUIRED)
find_path(TOMLPP_INCLUDE_DIR toml++/toml.h REQUIRED)
set(KDEM_HAVE_MPI OFF)
set(KDEM_NATIVE OFF)

# UBSan does not recover: a report aborts, so libFuzzer keeps the input. Its
# `unreachable` check is off: Debian's toml++ 3.3.0 reaches a TOML_UNREACHABLE in
# is_non_ascii_horizontal_whitespace() for any code point U+00A1..U+0499 where
# whitespace may stand (`dt = \u03d6`; docs/reliability.md), within seconds of
# every fuzz_scene/fuzz_study run. Reported, not patched (a Debian library).
set(KDEM_FUZZ_SANITIZERS address,undefined)
set(KDEM_FUZZ_NO_SANITIZE -fno-sanitize=unreachable)
add_library(kdem_warnings INTERFACE)
target_compile_options(kdem_warnings INTERFACE -Wall -Wextra -Wshadow -Wno-unknown-pragmas -Wno-unknown-warning-option -ffp-contract=off
                                               -fsanitize=fuzzer-no-link,${KDEM_FUZZ_SANITIZERS}
                                               -fno-sanitize-recover=all ${KDEM_FUZZ_NO_SANITIZE} -fno-omit-frame-pointer -g)
set(KDEM_HOST_ARCH "portable")
message(STATUS "kdem: fuzz build (host modules and tests/fuzz only, clang ${CMAKE_CXX_COMPILER_VERSION})")

add_subdirectory(src)  # stops after the host modules when KDEM_FUZZ is on
add_subdirectory(tests/fuzz)
