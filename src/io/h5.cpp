#include "kdem/h5.hpp"

#include <hdf5.h>

#include <stdexcept>

namespace kdem {
namespace h5 {

namespace {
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

template <class T>
std::vector<T> read_dataset(hid_t file, const std::string& path, const std::string& fname) {
  Handle set{H5Dopen2(file, path.c_str(), H5P_DEFAULT), H5Dclose};
  if (set.id < 0) fail("no dataset " + path, fname);
  Handle space{H5Dget_space(set.id), H5Sclose};
  const hssize_t n = H5Sget_simple_extent_npoints(space.id);
  std::vector<T> out(static_cast<std::size_t>(n));
  if (n > 0 && H5Dread(set.id, mem_type<T>(), H5S_ALL, H5S_ALL, H5P_DEFAULT, out.data()) < 0)
    fail("cannot read dataset " + path, fname);
  return out;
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
  id_ = mode == Mode::Create ? H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT)
                             : H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (id_ < 0) fail(mode == Mode::Create ? "cannot create file" : "cannot open file", path);
}

File::~File() {
  if (id_ >= 0) H5Fclose(static_cast<hid_t>(id_));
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
  if (a.id < 0 || H5Aread(a.id, H5T_NATIVE_DOUBLE, &v) < 0) fail("no attribute " + obj + ":" + name, path_);
  return v;
}
std::int64_t File::attr_int(const std::string& obj, const std::string& name) const {
  Handle a{H5Aopen_by_name(static_cast<hid_t>(id_), obj.c_str(), name.c_str(), H5P_DEFAULT, H5P_DEFAULT),
           H5Aclose};
  std::int64_t v = 0;
  if (a.id < 0 || H5Aread(a.id, H5T_NATIVE_INT64, &v) < 0) fail("no attribute " + obj + ":" + name, path_);
  return v;
}
std::string File::attr_string(const std::string& obj, const std::string& name) const {
  Handle a{H5Aopen_by_name(static_cast<hid_t>(id_), obj.c_str(), name.c_str(), H5P_DEFAULT, H5P_DEFAULT),
           H5Aclose};
  if (a.id < 0) fail("no attribute " + obj + ":" + name, path_);
  Handle type{H5Aget_type(a.id), H5Tclose};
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
  return read_dataset<double>(static_cast<hid_t>(id_), path, path_);
}
std::vector<std::int64_t> File::read_int(const std::string& path) const {
  return read_dataset<std::int64_t>(static_cast<hid_t>(id_), path, path_);
}

}  // namespace h5
}  // namespace kdem
