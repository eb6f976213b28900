// A small RAII layer over HDF5's C API: groups, attributes and 1-D/2-D datasets.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace kdem {
namespace h5 {

class File {
 public:
  enum class Mode { Create, Read };
  File(const std::string& path, Mode mode);
  ~File();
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

  // Datasets: rows x cols (cols = 1 for a vector), row-major.
  void write(const std::string& path, const std::vector<double>& data, std::size_t cols = 1);
  void write(const std::string& path, const std::vector<std::int64_t>& data, std::size_t cols = 1);
  std::vector<double> read_double(const std::string& path) const;
  std::vector<std::int64_t> read_int(const std::string& path) const;

 private:
  long long id_;
  std::string path_;
};

}  // namespace h5
}  // namespace kdem
