// libFuzzer target: a scene file and its `--set` overrides (load_scene_text), as
// `kdem run SCENE --set ...` reads them. Input: TOML text, optionally a line `---`
// and one override per line. The scene is "in" a private folder, so relative
// paths (particles.data) resolve there; it holds a particles.data, so that a
// particle scene gets past its file check. Only InputError is an expected outcome.
#include "fuzz_util.hpp"
#include "kdem/scene.hpp"

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  const std::string data =
      "x\n\n1 atoms\n0 1 xlo xhi\n0 1 ylo yhi\n0 1 zlo zhi\n\nAtoms\n\n1 1 1 1 0.5 0.5 0.5\n";
  kdem_fuzz::write_file(kdem_fuzz::scratch() / "particles.data",
                        reinterpret_cast<const std::uint8_t*>(data.data()), data.size());
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const auto in = kdem_fuzz::split_overrides(data, size);
  const std::string source = (kdem_fuzz::scratch() / "scene.toml").string();
  try {
    (void)kdem::load_scene_text(in.text, source, in.overrides);
  } catch (const kdem::InputError& e) {
    kdem_fuzz::check_message(e, source);
  }
  return 0;
}
