// What the libFuzzer targets of tests/fuzz/ share (docs/reliability.md): a private
// scratch folder per process, the input split into a file and `--set` overrides,
// and the check that a reader's InputError says where the problem is.
#pragma once

#include <unistd.h>
#include <zlib.h>

#include <cinttypes>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "kdem/errors.hpp"
#include "kdem/h5.hpp"

namespace kdem_fuzz {

// A folder of this process only (fuzzed files name relative paths, which then
// resolve inside it), removed at exit.
inline const std::filesystem::path& scratch() {
  static const std::filesystem::path dir = [] {
    std::string tmpl = (std::filesystem::temp_directory_path() / "kdem-fuzz.XXXXXX").string();
    if (!mkdtemp(tmpl.data())) std::abort();
    std::atexit([] { std::filesystem::remove_all(scratch()); });
    return std::filesystem::path(tmpl);
  }();
  return dir;
}

inline void write_file(const std::filesystem::path& path, const std::uint8_t* data, std::size_t size) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  if (!out) std::abort();
}

// "TEXT\n---\nKEY=VALUE\nKEY=VALUE\n": the text before the first line `---`, and
// one `--set` override per line after it (none without such a line).
struct Split {
  std::string text;
  std::vector<std::string> overrides;
};
inline Split split_overrides(const std::uint8_t* data, std::size_t size) {
  const std::string in(reinterpret_cast<const char*>(data), size);
  Split s;
  std::size_t cut = in.rfind("---\n", 0) == 0 ? 0 : in.find("\n---\n");
  if (cut == std::string::npos) {
    s.text = in;
    return s;
  }
  s.text = in.substr(0, cut == 0 ? 0 : cut + 1);
  std::size_t pos = cut == 0 ? 4 : cut + 5;
  while (pos < in.size()) {
    const std::size_t nl = in.find('\n', pos);
    const std::size_t end = nl == std::string::npos ? in.size() : nl;
    s.overrides.push_back(in.substr(pos, end - pos));
    pos = end + 1;
  }
  return s;
}

// A malformed input must be an InputError whose message is not empty and names
// the file it is about (`source`) or the `--set` argument at fault; anything
// else is a finding (abort, so libFuzzer keeps the input).
inline void check_message(const kdem::InputError& e, const std::string& source) {
  const std::string what = e.what();
  if (what.empty() || what.find(source) == std::string::npos) {
    std::fprintf(stderr, "kdem fuzz: InputError does not name '%s': '%s'\n", source.c_str(), what.c_str());
    std::abort();
  }
}

// Whether inputs are also read resealed (KDEM_FUZZ_RESEAL=1): that fuzzes HDF5's
// own parser behind a valid seal, where Debian's HDF5 1.10.8 fails by itself
// (huge allocations from crafted metadata, leaks; docs/reliability.md). Off in CI:
// a damaged file never gets past check_seal(), so that is what kdem's readers meet.
inline bool reseal() {
  static const bool on = [] {
    const char* v = std::getenv("KDEM_FUZZ_RESEAL");
    return v && std::string(v) == "1";
  }();
  return on;
}

// A sealed kdem file (include/kdem/h5.hpp): bytes past the 512-byte user block
// behind a seal that matches them, so that fuzzed contents reach HDF5 and the
// readers behind check_seal() (which refuses any damaged file first). Aborts if
// check_seal() does not accept it: this copy of the seal's format is stale.
inline void write_resealed(const std::filesystem::path& path, const std::uint8_t* data, std::size_t size) {
  constexpr std::size_t kBlock = 512;
  std::string file(kBlock, '\0');
  if (size > kBlock) file.append(reinterpret_cast<const char*>(data) + kBlock, size - kBlock);
  const uLong crc = crc32(crc32(0L, Z_NULL, 0), reinterpret_cast<const Bytef*>(file.data()) + kBlock,
                          static_cast<uInt>(file.size() - kBlock));
  char seal[kBlock];
  const int n = std::snprintf(seal, sizeof seal, "kdem sealed HDF5 1\nbytes %zu\ncrc32 %08" PRIx32 "\n",
                              file.size(), static_cast<std::uint32_t>(crc));
  file.replace(0, static_cast<std::size_t>(n), seal, static_cast<std::size_t>(n));
  write_file(path, reinterpret_cast<const std::uint8_t*>(file.data()), file.size());
  const kdem::h5::SealCheck c = kdem::h5::check_seal(path.string());
  if (!c.ok) {
    std::fprintf(stderr, "kdem fuzz: a resealed file fails check_seal (%s): update write_resealed\n",
                 c.why.c_str());
    std::abort();
  }
}

}  // namespace kdem_fuzz
