// libFuzzer target: a replica's run.h5 as `kdem study` analysis reads it
// (detail::read_replica_run_h5, src/study/study_analysis.cpp). Each input is read
// twice: as the file's bytes (a damaged or foreign file, which the seal must
// refuse), and resealed (its bytes past the 512-byte seal behind a matching
// seal), so that malformed HDF5 contents reach HDF5 and the analysis' checks.
#include "fuzz_util.hpp"
#include "study/run_h5.hpp"

namespace {
void read(const std::string& path) {
  try {
    kdem::detail::read_replica_run_h5(path);
  } catch (const kdem::InputError& e) {
    kdem_fuzz::check_message(e, path);
  }
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const auto path = kdem_fuzz::scratch() / "run.h5";
  kdem_fuzz::write_file(path, data, size);
  read(path.string());
  if (!kdem_fuzz::reseal()) return 0;
  kdem_fuzz::write_resealed(path, data, size);
  read(path.string());
  return 0;
}
