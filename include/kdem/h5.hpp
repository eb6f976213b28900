// A small RAII layer over HDF5's C API: groups, attributes and 1-D/2-D datasets;
// and sealed files, kdem's HDF5 outputs that carry a checksum of their bytes.
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

namespace kdem {
namespace h5 {

class File {
 public:
  // Create writes a file on disk. InMemory builds one in memory only, whose
  // bytes image() returns: write_sealed() writes them itself,
  // so a failed write is never HDF5's to clean up. ReadSealed opens a file only
  // once check_seal() passes: HDF5 never parses a damaged or foreign file
  // (std::runtime_error saying why).
  enum class Mode { Create, InMemory, Read, ReadSealed };
  File(const std::string& path, Mode mode);
  ~File();
  std::vector<unsigned char> image() const;  // an InMemory file's bytes
  File(const File&) = delete;
  File& operator=(const File&) = delete;

  void group(const std::string& path);  // creates if missing (and parents)
  bool exists(const std::string& path) const;

  // Attributes on an object (a group or dataset path; "/" is the file root).
  void attr(const std::string& obj, const std::string& name, double value);
  void attr(const std::string& obj, const std::string& name, std::int64_t value);
  void attr(const std::string& obj, const std::string& name, const std::string& value);
  double attr_double(const std::string& obj, const std::string& name) const;
  std::int64_t attr_int(const std::string& obj, const std::string& name) const;
  std::string attr_string(const std::string& obj, const std::string& name) const;
  bool has_attr(const std::string& obj, const std::string& name) const;

  // Datasets: rows x cols (cols = 1 for a vector), row-major.
  void write(const std::string& path, const std::vector<double>& data, std::size_t cols = 1);
  void write(const std::string& path, const std::vector<std::int64_t>& data, std::size_t cols = 1);
  std::vector<double> read_double(const std::string& path) const;
  std::vector<std::int64_t> read_int(const std::string& path) const;

 private:
  long long id_;
  std::string path_;
  unsigned long long file_bytes_ = 0;  // a read file's size: no dataset can hold more (0: not read)
};

// A sealed file begins with a 512-byte HDF5 user block (HDF5 and h5py skip it)
// that holds a format line, the file's length in bytes and a CRC-32 of every byte
// after the block. check_seal() reads raw bytes only.
struct SealCheck {
  bool ok = false;
  std::string why;        // when !ok: what is wrong with the file, in words
  std::uint32_t crc = 0;  // when ok: the CRC-32 of the contents
};
SealCheck check_seal(const std::string& path);

// Writes `path` as a sealed file: `fill` writes the contents into path + ".tmp",
// which is closed, sealed, flushed to disk and renamed over `path` (the folder's
// entry flushed too with `sync_folder`). Returns the contents' CRC-32. When any
// step fails, the temporary is removed, `path` is as it was and OutputError names
// the file and the cause.
std::uint32_t write_sealed(const std::string& path, const std::function<void(File&)>& fill,
                           bool sync_folder = true);

// The schema versions of kdem's output files (the root attribute "schema"): a
// reader of one refuses a file of a newer schema with InputError naming both.
// A file without the attribute is of schema 1, as kdem wrote before it had one.
inline constexpr std::int64_t kRunSchema = 1;       // run.h5
inline constexpr std::int64_t kPileSchema = 1;      // settled.h5
inline constexpr std::int64_t kSnapshotSchema = 1;  // snapshots/step_*.h5
void write_schema(File& f, std::int64_t schema);
// `what` names the kind of file ("run.h5") in the message.
void check_schema(const File& f, const std::string& path, const std::string& what, std::int64_t known);

}  // namespace h5
}  // namespace kdem
