// libFuzzer target: checkpoints (OUT/checkpoint.h5) and settled piles
// (OUT/settled.h5, hopper.pile), kdem's sealed HDF5 files. The readers are in the
// device module kdem_hopper (src/hopper/checkpoint.cpp); this target makes their
// host-side calls in their order: check_seal() on the raw bytes (a damaged file
// must be refused before HDF5 parses it), then, behind a valid seal, the kind,
// format and step, the scene record (load_scene_text, as kdem resume) and the
// settle progress and engine-state datasets. Each input is read as given and,
// with KDEM_FUZZ_RESEAL=1, resealed (fuzz_util.hpp), so that fuzzed contents get
// past the seal too. HDF5's
// std::runtime_error is what these readers turn into an InputError naming the
// pile or a checkpoint set aside as damaged: it must name the file.
#include <sstream>

#include "fuzz_util.hpp"
#include "kdem/scene.hpp"

namespace {
void read_sealed(const std::string& path) {
  const kdem::h5::SealCheck seal = kdem::h5::check_seal(path);
  if (!seal.ok) {
    if (seal.why.empty()) std::abort();  // a refusal must say why
    return;
  }
  try {
    const kdem::h5::File f(path, kdem::h5::File::Mode::ReadSealed);
    const std::string kind = f.attr_string("/", "kind");
    if (kind == "kdem hopper checkpoint") {  // generation_step, scene_from_checkpoint
      (void)f.attr_int("/", "format");
      (void)f.attr_int("/", "step");
      std::vector<std::string> overrides;
      std::stringstream ss(f.attr_string("/", "overrides"));
      for (std::string line; std::getline(ss, line);)
        if (!line.empty()) overrides.push_back(line);
      (void)kdem::load_scene_text(f.attr_string("/", "scene_text"), f.attr_string("/", "scene"), overrides);
    } else if (kind != "kdem hopper pile") {
      return;  // "not a kdem hopper checkpoint / settled pile"
    }
    for (const char* a : {"inserted", "settle_steps", "settle_reached", "settle_min_step"})
      (void)f.attr_int("/progress", a);
    (void)f.attr_double("/progress", "settle_ke");
    (void)f.attr_string("/progress", "settle_reason");
    for (const char* d :
         {"/progress/settle_t", "/progress/settle_ke", "/state/radius", "/state/mass", "/state/x", "/state/v",
          "/state/omega", "/state/force", "/state/torque", "/state/wall_shear", "/state/pair_shear"})
      (void)f.read_double(d);
    for (const char* d : {"/state/id", "/state/type", "/state/flags", "/state/pair_a", "/state/pair_b"})
      (void)f.read_int(d);
    (void)f.read_double("/state/box");
    if (kind == "kdem hopper checkpoint") {  // the series record (read_series_record)
      (void)f.attr_int("/series", "dump_bytes");
      (void)f.attr_int("/series", "dump_crc");
      (void)f.read_int("/series/snapshot_steps");
      (void)f.read_int("/series/snapshot_crcs");
    }
    for (const char* a : {"step", "list_builds", "particles_removed"}) (void)f.attr_int("/", a);
    (void)f.attr_int("/state", "wall_columns");
  } catch (const kdem::InputError& e) {  // the scene record (names the recorded scene file)
    if (std::string(e.what()).empty()) std::abort();
  } catch (const std::runtime_error& e) {
    if (std::string(e.what()).find(path) == std::string::npos) {
      std::fprintf(stderr, "kdem fuzz: HDF5 error does not name '%s': '%s'\n", path.c_str(), e.what());
      std::abort();
    }
  }
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const auto path = kdem_fuzz::scratch() / "sealed.h5";
  kdem_fuzz::write_file(path, data, size);
  read_sealed(path.string());
  if (!kdem_fuzz::reseal()) return 0;
  kdem_fuzz::write_resealed(path, data, size);
  read_sealed(path.string());
  return 0;
}
