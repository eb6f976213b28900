// kdem_counts: a Kokkos Tools library that counts, per engine step, what a step
// asks of the host: kernel launches (by kind and label), fences and deep copies
// (by direction). Load it into any kdem run:
//
//   KOKKOS_PROFILE_LIBRARY=build/bench/libkdem_counts.so KDEM_COUNTS_OUT=counts.json \
//       build/kdem run scene.toml
//
// (Kokkos 4 reads KOKKOS_TOOLS_LIBS.) A step is everything from one entry into
// the region "kdem::step" (Engine::step) to the next, so the work a driver does
// between two steps (a hopper's measurements, its progress) counts with the step
// before it; "engine" counts only what ran inside Engine::step. Steps are split by
// whether they rebuilt the neighbour list (a "kdem::rebuild" region inside them).
// Counts, not times: they are the same on every machine of a backend.
//
// Needs no Kokkos (the Tools interface is a C ABI); writes JSON on finalize.
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <iostream>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace {

struct SpaceHandle {
  char name[64];
};

// What one step (or the time outside any step) asked for.
struct Counts {
  std::map<std::string, std::int64_t> launches;  // "for kdem::x" -> count
  std::int64_t fences = 0;
  std::int64_t copies_device_to_host = 0, copies_host_to_device = 0, copies_device = 0, copies_host = 0;
  std::int64_t bytes_device_to_host = 0;
  std::map<std::string, std::int64_t> copies_by_view;  // "region: dst <- src" (innermost region, view labels)
  std::int64_t total_copies() const {
    return copies_device_to_host + copies_host_to_device + copies_device + copies_host;
  }
  std::int64_t total_launches() const {
    std::int64_t n = 0;
    for (const auto& kv : launches) n += kv.second;
    return n;
  }
};

std::string signature(const Counts& c) {
  std::string out;
  for (const auto& kv : c.launches)
    out += (out.empty() ? "" : ", ") + kv.first + (kv.second > 1 ? " x" + std::to_string(kv.second) : "");
  return out;
}

// The totals of a kind of step and the histogram of its per-step numbers.
struct StepClass {
  std::int64_t steps = 0;
  Counts sum;
  std::map<std::int64_t, std::int64_t> launches_hist, fences_hist, d2h_hist, copies_hist;
  // Steps by the kernels they launched ("label x count, ..."): which kinds of step occur.
  std::map<std::string, std::int64_t> signatures;

  void add(const Counts& c) {
    steps += 1;
    for (const auto& kv : c.launches) sum.launches[kv.first] += kv.second;
    sum.fences += c.fences;
    sum.copies_device_to_host += c.copies_device_to_host;
    sum.copies_host_to_device += c.copies_host_to_device;
    sum.copies_device += c.copies_device;
    sum.copies_host += c.copies_host;
    sum.bytes_device_to_host += c.bytes_device_to_host;
    for (const auto& kv : c.copies_by_view) sum.copies_by_view[kv.first] += kv.second;
    launches_hist[c.total_launches()] += 1;
    fences_hist[c.fences] += 1;
    d2h_hist[c.copies_device_to_host] += 1;
    copies_hist[c.total_copies()] += 1;
    signatures[signature(c)] += 1;
  }
};

struct State {
  bool in_step_region = false;       // inside Engine::step now
  bool stepping = false;             // a first step has begun
  bool rebuilt = false;              // the current step rebuilt its list
  std::size_t depth_of_step = 0;     // regions open outside "kdem::step"
  std::vector<std::string> regions;  // the open regions, innermost last
  Counts step, engine, outside;
  StepClass plain, rebuild, plain_engine, rebuild_engine;
  std::uint64_t next_id = 0;
};

State& state() {
  static State s;
  return s;
}

bool is_host(const SpaceHandle& h) { return std::strcmp(h.name, "Host") == 0; }

void finish_step() {
  State& s = state();
  if (!s.stepping) return;
  (s.rebuilt ? s.rebuild : s.plain).add(s.step);
  (s.rebuilt ? s.rebuild_engine : s.plain_engine).add(s.engine);
  s.step = Counts{};
  s.engine = Counts{};
  s.rebuilt = false;
}

template <class F>
void record(F&& f) {
  State& s = state();
  f(s.stepping ? s.step : s.outside);
  if (s.in_step_region) f(s.engine);
}

void launch(const char* kind, const char* name, std::uint64_t* id) {
  *id = state().next_id++;
  const std::string key = std::string(kind) + " " + name;
  record([&](Counts& c) { c.launches[key] += 1; });
}

std::string key_text(const std::string& key) { return key; }
std::string key_text(std::int64_t key) { return std::to_string(key); }

// A count map as a JSON object (number keys as text).
template <class Key>
nlohmann::json to_json(const std::map<Key, std::int64_t>& counts) {
  nlohmann::json out = nlohmann::json::object();
  for (const auto& kv : counts) out[key_text(kv.first)] = kv.second;
  return out;
}

nlohmann::json to_json(const StepClass& k) {
  const Counts& c = k.sum;
  return {{"steps", k.steps},
          {"launches", c.total_launches()},
          {"fences", c.fences},
          {"copies_device_to_host", c.copies_device_to_host},
          {"copies_host_to_device", c.copies_host_to_device},
          {"copies_device", c.copies_device},
          {"copies_host", c.copies_host},
          {"bytes_device_to_host", c.bytes_device_to_host},
          {"launches_by_label", to_json(c.launches)},
          {"copies_by_view", to_json(c.copies_by_view)},
          {"steps_by_launches", to_json(k.launches_hist)},
          {"steps_by_fences", to_json(k.fences_hist)},
          {"steps_by_copies_device_to_host", to_json(k.d2h_hist)},
          {"steps_by_copies", to_json(k.copies_hist)},
          {"steps_by_signature", to_json(k.signatures)}};
}

}  // namespace

extern "C" {

void kokkosp_init_library(const int, const std::uint64_t, const std::uint32_t, void*) {}

void kokkosp_begin_parallel_for(const char* name, const std::uint32_t, std::uint64_t* id) {
  launch("for", name, id);
}
void kokkosp_begin_parallel_reduce(const char* name, const std::uint32_t, std::uint64_t* id) {
  launch("reduce", name, id);
}
void kokkosp_begin_parallel_scan(const char* name, const std::uint32_t, std::uint64_t* id) {
  launch("scan", name, id);
}
void kokkosp_end_parallel_for(const std::uint64_t) {}
void kokkosp_end_parallel_reduce(const std::uint64_t) {}
void kokkosp_end_parallel_scan(const std::uint64_t) {}

void kokkosp_begin_fence(const char*, const std::uint32_t, std::uint64_t* id) {
  *id = state().next_id++;
  record([](Counts& c) { c.fences += 1; });
}
void kokkosp_end_fence(const std::uint64_t) {}

void kokkosp_begin_deep_copy(SpaceHandle dst, const char* dst_name, const void*, SpaceHandle src,
                             const char* src_name, const void*, std::uint64_t size) {
  const bool dst_host = is_host(dst), src_host = is_host(src);
  const std::vector<std::string>& regions = state().regions;
  const std::string views =
      (regions.empty() ? std::string("(no region)") : regions.back()) + ": " + dst_name + " <- " + src_name;
  record([&](Counts& c) {
    c.copies_by_view[views] += 1;
    if (dst_host && !src_host) {
      c.copies_device_to_host += 1;
      c.bytes_device_to_host += static_cast<std::int64_t>(size);
    } else if (!dst_host && src_host) {
      c.copies_host_to_device += 1;
    } else if (!dst_host) {
      c.copies_device += 1;
    } else {
      c.copies_host += 1;
    }
  });
}
void kokkosp_end_deep_copy() {}

void kokkosp_push_profile_region(const char* name) {
  State& s = state();
  if (std::strcmp(name, "kdem::step") == 0 && !s.in_step_region) {
    finish_step();
    s.stepping = true;
    s.in_step_region = true;
    s.depth_of_step = s.regions.size();
  } else if (std::strcmp(name, "kdem::rebuild") == 0 && s.in_step_region) {
    s.rebuilt = true;
  }
  s.regions.emplace_back(name);
}

void kokkosp_pop_profile_region() {
  State& s = state();
  if (!s.regions.empty()) s.regions.pop_back();
  if (s.in_step_region && s.regions.size() == s.depth_of_step) s.in_step_region = false;
}

void kokkosp_finalize_library() {
  finish_step();
  State& s = state();
  StepClass outside;
  outside.add(s.outside);
  const nlohmann::json out = {{"tool", "kdem_counts"},
                              {"steps", to_json(s.plain)},
                              {"rebuild_steps", to_json(s.rebuild)},
                              {"engine_steps", to_json(s.plain_engine)},
                              {"engine_rebuild_steps", to_json(s.rebuild_engine)},
                              {"before_first_step", to_json(outside)}};
  const char* path = std::getenv("KDEM_COUNTS_OUT");
  if (path && *path) {
    const std::string tmp = std::string(path) + ".tmp";
    std::ofstream f(tmp);
    f << out.dump(1) << "\n";
    f.close();
    if (!f || std::rename(tmp.c_str(), path) != 0)
      std::cerr << "kdem_counts: could not write " << path << "\n";
  } else {
    std::cerr << out.dump(1) << "\n";
  }
}

}  // extern "C"
