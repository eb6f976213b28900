// libFuzzer target: a study file and its `--set` overrides (load_study_text), as
// `kdem study STUDY --set ...` reads them: the study keys, the sweep expanded into
// replicas and every replica's scene checked. Input as fuzz_scene. The study sits
// in a private folder holding base.toml (the tests' tiny hopper), so `study.base` can name
// a real base scene; any other path it names is read as kdem would read it.
#include "fuzz_util.hpp"
#include "kdem/study.hpp"
#include "tiny_hopper.hpp"

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  kdem_fuzz::write_file(kdem_fuzz::scratch() / "base.toml",
                        reinterpret_cast<const std::uint8_t*>(kdem_test::kTinyHopperScene),
                        std::char_traits<char>::length(kdem_test::kTinyHopperScene));
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const auto in = kdem_fuzz::split_overrides(data, size);
  const std::string source = (kdem_fuzz::scratch() / "study.toml").string();
  try {
    (void)kdem::load_study_text(in.text, source, kdem_fuzz::scratch().string(), in.overrides);
  } catch (const kdem::InputError& e) {
    kdem_fuzz::check_message(e, source);
  }
  return 0;
}
