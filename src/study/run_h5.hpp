// The study analysis' reader of one replica's run.h5 (src/study/study_analysis.cpp),
// callable alone for its libFuzzer target (tests/fuzz/fuzz_run_h5.cpp). Host only.
#pragma once

#include <string>

namespace kdem::detail {

// Reads `path` as the analysis reads a finished replica's run.h5 and drops the
// values; an unusable file is an InputError naming it and the dataset.
void read_replica_run_h5(const std::string& path);

}  // namespace kdem::detail
