# Benchmark helpers built with kdem. kdem_counts: the Kokkos Tools library that
# counts a step's launches, fences and copies (bench/tools/kdem_counts.cpp; needs
# no Kokkos, so it is compiled by the host compiler in every build).
add_library(kdem_counts SHARED tools/kdem_counts.cpp)
target_link_libraries(kdem_counts PRIVATE nlohmann_json::nlohmann_json)
set_target_properties(kdem_counts PROPERTIES PREFIX "lib" OUTPUT_NAME "kdem_counts")
