// What several test files compare and drive: whole HDF5 files read through the
// C API (every dataset's bits, every attribute), two runs' run.h5 and
// summary.json compared, and a kdem child process that a test can signal.
#pragma once

#include <gtest/gtest.h>

#if __has_include(<hdf5.h>)
#include <hdf5.h>
#else
#include <hdf5/serial/hdf5.h>  // Debian's libhdf5-dev (serial)
#endif
#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <functional>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "test_config.hpp"
#include "test_util.hpp"

extern char** environ;

namespace kdem_test {

inline nlohmann::json read_json(const fs::path& path) {
  const std::string text = read_text(path);
  if (text.empty()) return nlohmann::json();
  return nlohmann::json::parse(text);
}

// --- reading HDF5 files whole (C API: shapes, every dataset, every attribute) ---

struct Dataset {
  std::vector<hsize_t> dims;
  bool integer = false;
  std::vector<std::uint64_t> bits;  // the raw 64-bit patterns (doubles or int64)
};

inline std::uint64_t bits_of(double v) {
  std::uint64_t b;
  std::memcpy(&b, &v, sizeof b);
  return b;
}

inline std::vector<hsize_t> dataset_dims(const fs::path& file, const std::string& path) {
  std::vector<hsize_t> dims;
  const hid_t f = H5Fopen(file.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (f < 0) return dims;
  const hid_t d = H5Dopen2(f, path.c_str(), H5P_DEFAULT);
  if (d >= 0) {
    const hid_t s = H5Dget_space(d);
    const int rank = H5Sget_simple_extent_ndims(s);
    dims.resize(static_cast<std::size_t>(std::max(rank, 0)));
    if (rank > 0) H5Sget_simple_extent_dims(s, dims.data(), nullptr);
    H5Sclose(s);
    H5Dclose(d);
  }
  H5Fclose(f);
  return dims;
}

inline herr_t collect_attr_name(hid_t, const char* name, const H5A_info_t*, void* data) {
  static_cast<std::vector<std::string>*>(data)->push_back(name);
  return 0;
}

// Attributes of one object as "d:<bits>", "i:<value>" or "s:<text>".
inline void read_attributes(hid_t obj, const std::string& obj_path, std::map<std::string, std::string>& out) {
  std::vector<std::string> names;
  H5Aiterate2(obj, H5_INDEX_NAME, H5_ITER_INC, nullptr, collect_attr_name, &names);
  for (const auto& name : names) {
    const hid_t a = H5Aopen(obj, name.c_str(), H5P_DEFAULT);
    const hid_t t = H5Aget_type(a);
    std::string value;
    switch (H5Tget_class(t)) {
      case H5T_FLOAT: {
        double v = 0;
        H5Aread(a, H5T_NATIVE_DOUBLE, &v);
        value = "d:" + std::to_string(bits_of(v)) + " (" + std::to_string(v) + ")";
        break;
      }
      case H5T_INTEGER: {
        std::int64_t v = 0;
        H5Aread(a, H5T_NATIVE_INT64, &v);
        value = "i:" + std::to_string(v);
        break;
      }
      case H5T_STRING: {
        std::string buf(H5Tget_size(t), '\0');
        H5Aread(a, t, buf.data());
        value = "s:" + std::string(buf.c_str());
        break;
      }
      default:
        value = "?";
    }
    H5Tclose(t);
    H5Aclose(a);
    out[obj_path + ":" + name] = value;
  }
}

struct H5Contents {
  bool ok = false;
  std::map<std::string, Dataset> datasets;
  std::map<std::string, std::string> attributes;  // "object:name" -> value
};

inline void walk_group(hid_t file, const std::string& group, H5Contents& c) {
  const hid_t g = H5Gopen2(file, group.c_str(), H5P_DEFAULT);
  if (g < 0) return;
  read_attributes(g, group, c.attributes);
  H5G_info_t info;
  H5Gget_info(g, &info);
  for (hsize_t i = 0; i < info.nlinks; ++i) {
    const ssize_t len = H5Lget_name_by_idx(g, ".", H5_INDEX_NAME, H5_ITER_INC, i, nullptr, 0, H5P_DEFAULT);
    if (len < 0) continue;
    std::string name(static_cast<std::size_t>(len), '\0');
    H5Lget_name_by_idx(g, ".", H5_INDEX_NAME, H5_ITER_INC, i, name.data(), static_cast<std::size_t>(len) + 1,
                       H5P_DEFAULT);
    const std::string full = (group == "/" ? "/" : group + "/") + name;
    const hid_t o = H5Oopen(file, full.c_str(), H5P_DEFAULT);
    const H5I_type_t kind = H5Iget_type(o);
    if (kind == H5I_GROUP) {
      H5Oclose(o);
      walk_group(file, full, c);
    } else if (kind == H5I_DATASET) {
      Dataset d;
      const hid_t t = H5Dget_type(o);
      d.integer = H5Tget_class(t) == H5T_INTEGER;
      H5Tclose(t);
      const hid_t s = H5Dget_space(o);
      const int rank = H5Sget_simple_extent_ndims(s);
      d.dims.resize(static_cast<std::size_t>(std::max(rank, 0)));
      if (rank > 0) H5Sget_simple_extent_dims(s, d.dims.data(), nullptr);
      const hssize_t n = H5Sget_simple_extent_npoints(s);
      H5Sclose(s);
      d.bits.resize(static_cast<std::size_t>(n));
      if (n > 0)
        H5Dread(o, d.integer ? H5T_NATIVE_INT64 : H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT,
                d.bits.data());
      read_attributes(o, full, c.attributes);
      H5Oclose(o);
      c.datasets[full] = std::move(d);
    } else {
      H5Oclose(o);
    }
  }
  H5Gclose(g);
}

inline H5Contents read_h5(const fs::path& file) {
  H5Contents c;
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  const hid_t f = H5Fopen(file.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (f < 0) return c;
  c.ok = true;
  walk_group(f, "/", c);
  H5Fclose(f);
  return c;
}

// The datasets that docs/hopper.md promises in run.h5 (a subset of those compared).
inline const char* const kRunDatasets[] = {"/timeseries/t",
                                           "/timeseries/N",
                                           "/timeseries/fill_fraction",
                                           "/timeseries/dNdt",
                                           "/packing/t",
                                           "/packing/phi",
                                           "/exit/x",
                                           "/exit/h",
                                           "/exit/count",
                                           "/field/vx",
                                           "/field/vy",
                                           "/field/speed",
                                           "/field/count",
                                           "/field/curve_x",
                                           "/field/curve10_y",
                                           "/field/curve50_y",
                                           "/centreline/y",
                                           "/centreline/vy",
                                           "/centreline/ay",
                                           "/centreline/count",
                                           "/final_state/id",
                                           "/final_state/type",
                                           "/final_state/radius",
                                           "/final_state/x",
                                           "/final_state/v",
                                           "/final_state/omega"};

// Every dataset element (bit pattern, so NaN == NaN and nothing else is fuzzy) and
// every attribute of two run.h5 files are equal, apart from `skip_attrs`.
inline void expect_same_run_h5(const fs::path& a, const fs::path& b, const std::set<std::string>& skip_attrs,
                               const std::string& what) {
  const H5Contents ca = read_h5(a), cb = read_h5(b);
  ASSERT_TRUE(ca.ok) << a;
  ASSERT_TRUE(cb.ok) << b;
  for (const char* name : kRunDatasets)
    EXPECT_TRUE(ca.datasets.count(name)) << what << ": " << name << " missing in " << a;
  std::set<std::string> names_a, names_b;
  for (const auto& [k, v] : ca.datasets) names_a.insert(k);
  for (const auto& [k, v] : cb.datasets) names_b.insert(k);
  EXPECT_EQ(names_a, names_b) << what << ": different dataset sets";
  for (const auto& [name, da] : ca.datasets) {
    auto it = cb.datasets.find(name);
    if (it == cb.datasets.end()) continue;
    const Dataset& db = it->second;
    EXPECT_EQ(da.dims, db.dims) << what << ": " << name;
    EXPECT_EQ(da.integer, db.integer) << what << ": " << name;
    if (da.bits.size() != db.bits.size()) continue;
    std::size_t differ = 0, first = 0;
    for (std::size_t i = 0; i < da.bits.size(); ++i)
      if (da.bits[i] != db.bits[i] && differ++ == 0) first = i;
    double va = 0, vb = 0;
    if (differ) {
      std::memcpy(&va, &da.bits[first], 8);
      std::memcpy(&vb, &db.bits[first], 8);
    }
    EXPECT_EQ(differ, 0u) << what << ": " << name << " differs in " << differ << " of " << da.bits.size()
                          << " elements; first at " << first << ": " << va << " vs " << vb;
  }
  for (const auto& [key, va] : ca.attributes) {
    if (skip_attrs.count(key)) continue;
    auto it = cb.attributes.find(key);
    ASSERT_NE(it, cb.attributes.end()) << what << ": attribute " << key << " missing in " << b;
    EXPECT_EQ(va, it->second) << what << ": attribute " << key;
  }
  EXPECT_EQ(ca.attributes.size(), cb.attributes.size()) << what;
}

// summary.json fields equal, apart from `skip`.
inline void expect_same_summary(const fs::path& a, const fs::path& b, const std::set<std::string>& skip,
                                const std::string& what) {
  const nlohmann::json ja = read_json(a), jb = read_json(b);
  ASSERT_TRUE(ja.is_object()) << a;
  ASSERT_TRUE(jb.is_object()) << b;
  std::set<std::string> keys;
  for (const auto& [k, v] : ja.items()) keys.insert(k);
  for (const auto& [k, v] : jb.items()) keys.insert(k);
  for (const auto& k : keys) {
    if (skip.count(k)) continue;
    EXPECT_TRUE(ja.contains(k) && jb.contains(k)) << what << ": summary key " << k << " only in one file";
    if (ja.contains(k) && jb.contains(k)) {
      EXPECT_EQ(ja[k], jb[k]) << what << ": summary." << k;
    }
  }
}

// --- a kdem child process that the test can signal --------------------------------

// `kdem ARGS` in dir with OMP_NUM_THREADS=threads (passive waiting: several
// kdem processes may share the cores), killed after limit_s so that a hang
// fails its test; `shell` runs before it in the same shell (such as
// "ulimit -f 100").
inline CommandResult kdem_in(const fs::path& dir, const std::string& args, int threads = 1, int limit_s = 300,
                             const std::string& shell = "") {
  return run_command((shell.empty() ? "" : shell + "; ") +
                         "OMP_WAIT_POLICY=passive OMP_NUM_THREADS=" + std::to_string(threads) +
                         " timeout -s KILL " + std::to_string(limit_s) + " '" KDEM_BINARY "' " + args,
                     dir);
}

inline pid_t spawn_kdem(const fs::path& dir, const std::vector<std::string>& args, int threads,
                        const fs::path& log) {
  std::vector<std::string> env;
  for (char** e = environ; *e; ++e) {
    const std::string s(*e);
    if (s.rfind("OMP_NUM_THREADS=", 0) == 0 || s.rfind("OMP_WAIT_POLICY=", 0) == 0) continue;
    env.push_back(s);
  }
  env.push_back("OMP_NUM_THREADS=" + std::to_string(threads));
  env.push_back("OMP_WAIT_POLICY=passive");
  std::vector<std::string> argv_s = {KDEM_BINARY};
  argv_s.insert(argv_s.end(), args.begin(), args.end());
  std::vector<char*> envp, argv;
  for (auto& s : env) envp.push_back(s.data());
  envp.push_back(nullptr);
  for (auto& s : argv_s) argv.push_back(s.data());
  argv.push_back(nullptr);
  const std::string dir_s = dir.string(), log_s = log.string();
  const pid_t pid = fork();
  if (pid == 0) {  // only async-signal-safe calls until exec
    if (chdir(dir_s.c_str()) != 0) _exit(126);
    const int fd = open(log_s.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    const int nul = open("/dev/null", O_RDONLY);
    if (fd < 0 || nul < 0) _exit(126);
    dup2(fd, 1);
    dup2(fd, 2);
    dup2(nul, 0);
    execve(argv[0], argv.data(), envp.data());
    _exit(127);
  }
  return pid;
}

// Polls `ready` every 2 ms while the child runs. True: ready while the child was
// still running. False: the child exited first (its wait status in `status`) or
// `limit_s` passed (the child is then killed).
inline bool wait_until(pid_t pid, const std::function<bool()>& ready, double limit_s, int& status) {
  const auto t0 = std::chrono::steady_clock::now();
  for (;;) {
    if (ready()) return true;
    if (waitpid(pid, &status, WNOHANG) == pid) return false;
    if (std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() > limit_s) {
      kill(pid, SIGKILL);
      waitpid(pid, &status, 0);
      status = -1;
      return false;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
}

// Waits for the child to end (killing it after limit_s); its wait status, -1 on timeout.
inline int wait_exit(pid_t pid, double limit_s) {
  int status = 0;
  wait_until(
      pid, [] { return false; }, limit_s, status);
  return status;
}

}  // namespace kdem_test
