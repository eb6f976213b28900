// GoogleTest entry point that brings Kokkos up once for the whole suite.
#include <gtest/gtest.h>

#include <Kokkos_Core.hpp>
#include <cstdlib>
#include <optional>

int main(int argc, char** argv) {
  // Kokkos warns on stdout when no binding policy is set; CTest's test discovery
  // would read that warning as test names.
  setenv("OMP_PROC_BIND", "false", 0);
  ::testing::InitGoogleTest(&argc, argv);
  // Listing the tests (CTest's discovery at build time) starts no backend, so a
  // CUDA build's test executables build on a machine without a GPU.
  std::optional<Kokkos::ScopeGuard> kokkos;
  if (!::testing::GTEST_FLAG(list_tests)) kokkos.emplace(argc, argv);
  return RUN_ALL_TESTS();
}
