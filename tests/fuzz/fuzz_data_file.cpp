// libFuzzer target: a LAMMPS data file (read_lammps_data, atom_style sphere), the
// particles of a `[particles] data = ...` scene. The bytes are written to a file
// in a private folder and read back as kdem run reads it.
#include "fuzz_util.hpp"
#include "kdem/io.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string path = (kdem_fuzz::scratch() / "particles.data").string();
  kdem_fuzz::write_file(path, data, size);
  try {
    (void)kdem::read_lammps_data(path);
  } catch (const kdem::InputError& e) {
    kdem_fuzz::check_message(e, path);
  }
  return 0;
}
