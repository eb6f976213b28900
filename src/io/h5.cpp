#include "kdem/h5.hpp"

#include <fcntl.h>
#include <hdf5.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cinttypes>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <stdexcept>

#include "kdem/durable.hpp"
#include "kdem/errors.hpp"

namespace kdem {
namespace h5 {

namespace {
constexpr std::size_t kSealBytes = 512;  // the user block: a power of two >= 512
constexpr char kSealFormat[] = "kdem sealed HDF5 1\n";
constexpr unsigned char kHdf5Signature[8] = {0x89, 'H', 'D', 'F', '\r', '\n', 0x1a, '\n'};

[[noreturn]] void fail(const std::string& what, const std::string& file) {
  throw std::runtime_error("HDF5: " + what + " (" + file + ")");
}

struct Handle {  // closes any HDF5 object id on scope exit
  hid_t id;
  herr_t (*close)(hid_t);
  ~Handle() {
    if (id >= 0) close(id);
  }
};

template <class T>
hid_t mem_type();
template <>
hid_t mem_type<double>() {
  return H5T_NATIVE_DOUBLE;
}
template <>
hid_t mem_type<std::int64_t>() {
  return H5T_NATIVE_INT64;
}

template <class T>
void write_dataset(hid_t file, const std::string& path, const std::vector<T>& data, std::size_t cols,
                   const std::string& fname) {
  if (cols == 0) cols = 1;
  hsize_t dims[2] = {static_cast<hsize_t>(data.size() / cols), static_cast<hsize_t>(cols)};
  Handle space{H5Screate_simple(cols == 1 ? 1 : 2, dims, nullptr), H5Sclose};
  if (H5Lexists(file, path.c_str(), H5P_DEFAULT) > 0) H5Ldelete(file, path.c_str(), H5P_DEFAULT);
  Handle lcpl{H5Pcreate(H5P_LINK_CREATE), H5Pclose};
  H5Pset_create_intermediate_group(lcpl.id, 1);
  Handle set{H5Dcreate2(file, path.c_str(), mem_type<T>(), space.id, lcpl.id, H5P_DEFAULT, H5P_DEFAULT),
             H5Dclose};
  if (set.id < 0) fail("cannot create dataset " + path, fname);
  if (!data.empty() && H5Dwrite(set.id, mem_type<T>(), H5S_ALL, H5S_ALL, H5P_DEFAULT, data.data()) < 0)
    fail("cannot write dataset " + path, fname);
}

// `file_bytes` bounds what the dataset's header may claim: a damaged or crafted
// header must not make the reader allocate more than the file could hold.
template <class T>
std::vector<T> read_dataset(hid_t file, const std::string& path, const std::string& fname,
                            unsigned long long file_bytes) {
  Handle set{H5Dopen2(file, path.c_str(), H5P_DEFAULT), H5Dclose};
  if (set.id < 0) fail("no dataset " + path, fname);
  Handle space{H5Dget_space(set.id), H5Sclose};
  const hssize_t n = H5Sget_simple_extent_npoints(space.id);
  if (n < 0) fail("dataset " + path + " has no size", fname);
  Handle type{H5Dget_type(set.id), H5Tclose};
  const double claimed = static_cast<double>(n) * static_cast<double>(H5Tget_size(type.id));
  if (n > 0 && (claimed > static_cast<double>(H5Dget_storage_size(set.id)) ||
                (file_bytes > 0 && claimed > static_cast<double>(file_bytes))))
    fail("dataset " + path + " claims " + std::to_string(n) + " values, more than it stores", fname);
  std::vector<T> out(static_cast<std::size_t>(n));
  if (n > 0 && H5Dread(set.id, mem_type<T>(), H5S_ALL, H5S_ALL, H5P_DEFAULT, out.data()) < 0)
    fail("cannot read dataset " + path, fname);
  return out;
}

// An attribute holds one value (a scalar or a one-element array); a reader of one
// value must not let HDF5 write more into it.
bool one_value(hid_t attr) {
  Handle space{H5Aget_space(attr), H5Sclose};
  return space.id >= 0 && H5Sget_simple_extent_npoints(space.id) == 1;
}

template <class T>
void write_attr(hid_t file, const std::string& obj, const std::string& name, hid_t type, const T* value,
                const std::string& fname) {
  if (H5Aexists_by_name(file, obj.c_str(), name.c_str(), H5P_DEFAULT) > 0)
    H5Adelete_by_name(file, obj.c_str(), name.c_str(), H5P_DEFAULT);
  Handle space{H5Screate(H5S_SCALAR), H5Sclose};
  Handle a{H5Acreate_by_name(file, obj.c_str(), name.c_str(), type, space.id, H5P_DEFAULT, H5P_DEFAULT,
                             H5P_DEFAULT),
           H5Aclose};
  if (a.id < 0 || H5Awrite(a.id, type, value) < 0) fail("cannot write attribute " + obj + ":" + name, fname);
}
}  // namespace

File::File(const std::string& path, Mode mode) : id_(-1), path_(path) {
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);  // errors are reported by exceptions
  if (mode == Mode::Create) {
    id_ = H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
    if (id_ < 0) fail("cannot create file", path);
    return;
  }
  if (mode == Mode::InMemory) {
    Handle fapl{H5Pcreate(H5P_FILE_ACCESS), H5Pclose};
    H5Pset_fapl_core(fapl.id, 1 << 20, /*backing_store=*/0);
    id_ = H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, fapl.id);
    if (id_ < 0) fail("cannot create file in memory", path);
    return;
  }
  if (mode == Mode::ReadSealed) {
    const SealCheck seal = check_seal(path);
    if (!seal.ok) throw std::runtime_error("'" + path + "' is not a sound kdem file: " + seal.why);
  }
  std::error_code ec;
  file_bytes_ = std::filesystem::file_size(path, ec);
  if (ec) file_bytes_ = 0;
  id_ = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (id_ < 0) fail("cannot open file", path);
}

File::~File() {
  if (id_ >= 0) H5Fclose(static_cast<hid_t>(id_));
}

std::vector<unsigned char> File::image() const {
  const hid_t id = static_cast<hid_t>(id_);
  if (H5Fflush(id, H5F_SCOPE_GLOBAL) < 0) fail("cannot flush", path_);
  const ssize_t size = H5Fget_file_image(id, nullptr, 0);
  if (size < 0) fail("cannot take the file's image", path_);
  std::vector<unsigned char> bytes(static_cast<std::size_t>(size));
  if (H5Fget_file_image(id, bytes.data(), bytes.size()) != size) fail("cannot take the file's image", path_);
  return bytes;
}

bool File::exists(const std::string& path) const {
  return H5Lexists(static_cast<hid_t>(id_), path.c_str(), H5P_DEFAULT) > 0;
}

void File::group(const std::string& path) {
  if (exists(path)) return;
  Handle lcpl{H5Pcreate(H5P_LINK_CREATE), H5Pclose};
  H5Pset_create_intermediate_group(lcpl.id, 1);
  Handle g{H5Gcreate2(static_cast<hid_t>(id_), path.c_str(), lcpl.id, H5P_DEFAULT, H5P_DEFAULT), H5Gclose};
  if (g.id < 0) fail("cannot create group " + path, path_);
}

void File::attr(const std::string& obj, const std::string& name, double value) {
  write_attr(static_cast<hid_t>(id_), obj, name, H5T_NATIVE_DOUBLE, &value, path_);
}
void File::attr(const std::string& obj, const std::string& name, std::int64_t value) {
  write_attr(static_cast<hid_t>(id_), obj, name, H5T_NATIVE_INT64, &value, path_);
}
void File::attr(const std::string& obj, const std::string& name, const std::string& value) {
  Handle type{H5Tcopy(H5T_C_S1), H5Tclose};
  H5Tset_size(type.id, value.size() + 1);
  H5Tset_strpad(type.id, H5T_STR_NULLTERM);
  write_attr(static_cast<hid_t>(id_), obj, name, type.id, value.c_str(), path_);
}

double File::attr_double(const std::string& obj, const std::string& name) const {
  Handle a{H5Aopen_by_name(static_cast<hid_t>(id_), obj.c_str(), name.c_str(), H5P_DEFAULT, H5P_DEFAULT),
           H5Aclose};
  double v = 0;
  if (a.id < 0 || !one_value(a.id) || H5Aread(a.id, H5T_NATIVE_DOUBLE, &v) < 0)
    fail("no attribute " + obj + ":" + name + " with one number", path_);
  return v;
}
std::int64_t File::attr_int(const std::string& obj, const std::string& name) const {
  Handle a{H5Aopen_by_name(static_cast<hid_t>(id_), obj.c_str(), name.c_str(), H5P_DEFAULT, H5P_DEFAULT),
           H5Aclose};
  std::int64_t v = 0;
  if (a.id < 0 || !one_value(a.id) || H5Aread(a.id, H5T_NATIVE_INT64, &v) < 0)
    fail("no attribute " + obj + ":" + name + " with one integer", path_);
  return v;
}
bool File::has_attr(const std::string& obj, const std::string& name) const {
  return H5Aexists_by_name(static_cast<hid_t>(id_), obj.c_str(), name.c_str(), H5P_DEFAULT) > 0;
}

std::string File::attr_string(const std::string& obj, const std::string& name) const {
  Handle a{H5Aopen_by_name(static_cast<hid_t>(id_), obj.c_str(), name.c_str(), H5P_DEFAULT, H5P_DEFAULT),
           H5Aclose};
  if (a.id < 0) fail("no attribute " + obj + ":" + name, path_);
  Handle type{H5Aget_type(a.id), H5Tclose};
  if (H5Tget_class(type.id) != H5T_STRING || !one_value(a.id))
    fail("attribute " + obj + ":" + name + " is not one string", path_);
  if (H5Tis_variable_str(type.id) > 0) {  // h5py's default for str: HDF5 allocates it
    char* value = nullptr;
    if (H5Aread(a.id, type.id, &value) < 0) fail("cannot read attribute " + obj + ":" + name, path_);
    std::string out = value ? value : "";
    H5free_memory(value);
    return out;
  }
  const std::size_t size = H5Tget_size(type.id);
  std::string buf(size, '\0');
  if (H5Aread(a.id, type.id, buf.data()) < 0) fail("cannot read attribute " + obj + ":" + name, path_);
  return std::string(buf.c_str());
}

void File::write(const std::string& path, const std::vector<double>& data, std::size_t cols) {
  write_dataset(static_cast<hid_t>(id_), path, data, cols, path_);
}
void File::write(const std::string& path, const std::vector<std::int64_t>& data, std::size_t cols) {
  write_dataset(static_cast<hid_t>(id_), path, data, cols, path_);
}
std::vector<double> File::read_double(const std::string& path) const {
  return read_dataset<double>(static_cast<hid_t>(id_), path, path_, file_bytes_);
}
std::vector<std::int64_t> File::read_int(const std::string& path) const {
  return read_dataset<std::int64_t>(static_cast<hid_t>(id_), path, path_, file_bytes_);
}

namespace {
// The seal's text: the format line, the file's length and the contents' CRC-32.
std::string seal_text(std::uintmax_t bytes, std::uint32_t crc) {
  char buf[128];
  std::snprintf(buf, sizeof buf, "%sbytes %ju\ncrc32 %08" PRIx32 "\n", kSealFormat, bytes, crc);
  return buf;
}

// Writes `tmp`: the seal (the length and CRC-32) in a user block, then the HDF5
// image (HDF5 finds its superblock after a user block by itself).
std::uint32_t write_image(const std::string& tmp, const std::vector<unsigned char>& image) {
  const std::uint32_t crc = crc32_update(0, image.data(), image.size());
  std::string block = seal_text(kSealBytes + image.size(), crc);
  block.resize(kSealBytes, '\0');
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) throw_output_error(tmp, "creating", errno);
  const auto write_all = [&](const unsigned char* data, std::size_t size) {
    for (std::size_t done = 0; done < size;) {
      const ssize_t n = ::write(fd, data + done, size - done);
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) {
        const int err = n < 0 ? errno : EIO;
        ::close(fd);
        throw_output_error(tmp, "writing", err);
      }
      done += static_cast<std::size_t>(n);
    }
  };
  write_all(reinterpret_cast<const unsigned char*>(block.data()), block.size());
  write_all(image.data(), image.size());
  if (::close(fd) != 0) throw_output_error(tmp, "closing", errno);
  return crc;
}
}  // namespace

SealCheck check_seal(const std::string& path) {
  SealCheck c;
  std::error_code ec;
  const auto status = std::filesystem::status(path, ec);
  if (ec || !std::filesystem::exists(status)) return c.why = "it does not exist", c;
  if (!std::filesystem::is_regular_file(status)) return c.why = "it is not a regular file", c;
  const std::uintmax_t size = std::filesystem::file_size(path, ec);
  std::FILE* in = std::fopen(path.c_str(), "rb");
  if (ec || !in) return c.why = std::string("it cannot be read: ") + std::strerror(errno), c;
  std::string block(kSealBytes, '\0');
  const std::size_t got = std::fread(block.data(), 1, block.size(), in);
  std::fclose(in);
  if (got >= sizeof kHdf5Signature && std::memcmp(block.data(), kHdf5Signature, sizeof kHdf5Signature) == 0)
    return c.why =
               "it has no kdem seal (an HDF5 file from a kdem before sealed files, or from another program)",
           c;
  if (got < kSealBytes || block.compare(0, sizeof kSealFormat - 1, kSealFormat) != 0)
    return c.why = "it is not a sealed kdem HDF5 file (no '" +
                   std::string(kSealFormat, sizeof kSealFormat - 2) + "' line at its start)",
           c;
  std::uintmax_t sealed_bytes = 0;
  std::uint32_t sealed_crc = 0;
  int used = 0;
  const char* fields = block.c_str() + sizeof kSealFormat - 1;
  if (std::sscanf(fields, "bytes %ju\ncrc32 %8" SCNx32 "\n%n", &sealed_bytes, &sealed_crc, &used) != 2 ||
      used == 0 || seal_text(sealed_bytes, sealed_crc) != std::string(block.c_str()))
    return c.why = "its seal is damaged", c;
  if (size != sealed_bytes)
    return c.why = size < sealed_bytes ? "it is truncated (" + std::to_string(size) + " of the " +
                                             std::to_string(sealed_bytes) + " bytes it was written with)"
                                       : "it has " + std::to_string(size - sealed_bytes) +
                                             " bytes more than it was written with",
           c;
  try {
    c.crc = file_crc32(path, kSealBytes, size - kSealBytes);
  } catch (const std::runtime_error& e) {
    return c.why = e.what(), c;
  }
  if (c.crc != sealed_crc) {
    char buf[160];
    std::snprintf(buf, sizeof buf,
                  "its contents changed after it was written (CRC-32 %08" PRIx32 ", sealed %08" PRIx32 ")",
                  c.crc, sealed_crc);
    return c.why = buf, c;
  }
  c.ok = true;
  return c;
}

std::uint32_t write_sealed(const std::string& path, const std::function<void(File&)>& fill,
                           bool sync_folder) {
  const std::string tmp = path + ".tmp";
  std::vector<unsigned char> image;
  try {
    File f(path + " (in memory)", File::Mode::InMemory);
    fill(f);
    image = f.image();
  } catch (const std::runtime_error& e) {  // in memory: no disk involved
    throw OutputError("making '" + path + "' failed (" + e.what() + ")");
  }
  try {
    const std::uint32_t crc = write_image(tmp, image);
    publish_file(tmp, path, sync_folder);
    return crc;
  } catch (const OutputError&) {
    std::remove(tmp.c_str());
    throw;
  }
}

void write_schema(File& f, std::int64_t schema) { f.attr("/", "schema", schema); }

void check_schema(const File& f, const std::string& path, const std::string& what, std::int64_t known) {
  const std::int64_t schema = f.has_attr("/", "schema") ? f.attr_int("/", "schema") : 1;
  if (schema > known)
    throw InputError(path + ": a " + what + " of schema " + std::to_string(schema) +
                     ", written by a newer kdem; this kdem reads " + what + " up to schema " +
                     std::to_string(known) + ": read it with that kdem (or a newer one than this)");
  if (schema < 1)
    throw InputError(path + ": a " + what + " with schema " + std::to_string(schema) + " (not a kdem file?)");
}

}  // namespace h5
}  // namespace kdem
