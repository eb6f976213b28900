# libFuzzer targets (cmake/fuzz.cmake, scripts/fuzz.sh, docs/reliability.md): one
# per reader of user input, each with AddressSanitizer and UBSan.
function(kdem_fuzz_target name)
  add_executable(${name} ${name}.cpp)
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR}/src ${PROJECT_SOURCE_DIR}/tests ${CMAKE_CURRENT_SOURCE_DIR})
  target_link_libraries(${name} PRIVATE ${ARGN} kdem_warnings)
  target_compile_options(${name} PRIVATE -fsanitize=fuzzer,${KDEM_FUZZ_SANITIZERS} ${KDEM_FUZZ_NO_SANITIZE})
  target_link_options(${name} PRIVATE -fsanitize=fuzzer,${KDEM_FUZZ_SANITIZERS})
endfunction()

kdem_fuzz_target(fuzz_scene kdem_scene)
kdem_fuzz_target(fuzz_study kdem_study_spec)
kdem_fuzz_target(fuzz_data_file kdem_io)
kdem_fuzz_target(fuzz_run_h5 kdem_study_spec ZLIB::ZLIB)
kdem_fuzz_target(fuzz_sealed_h5 kdem_scene ZLIB::ZLIB)
kdem_fuzz_target(fuzz_lammps kdem_lammps)
