// Every difference between the Kokkos versions kdem supports (3.4 from Debian's
// trilinos, 4.x from a user's own install) lives in this one header.
#pragma once

#include <Kokkos_Core.hpp>
#include <cstddef>
#include <cstdint>
#include <string>

#ifndef KOKKOS_VERSION
#error "kdem needs Kokkos 3.4 or newer (KOKKOS_VERSION is not defined)"
#endif

namespace kdem {
namespace compat {

// Kokkos 3.4 keeps the device-callable math functions in Kokkos::Experimental;
// 3.6 and later have them in Kokkos:: (and 4.x removed the old names).
#if KOKKOS_VERSION >= 30600
KOKKOS_INLINE_FUNCTION double sqrt(double x) { return Kokkos::sqrt(x); }
KOKKOS_INLINE_FUNCTION float sqrt(float x) { return Kokkos::sqrt(x); }
KOKKOS_INLINE_FUNCTION double fabs(double x) { return Kokkos::fabs(x); }
KOKKOS_INLINE_FUNCTION float fabs(float x) { return Kokkos::fabs(x); }
KOKKOS_INLINE_FUNCTION bool isfinite(double x) { return Kokkos::isfinite(x); }
#else
KOKKOS_INLINE_FUNCTION double sqrt(double x) { return Kokkos::Experimental::sqrt(x); }
KOKKOS_INLINE_FUNCTION float sqrt(float x) { return Kokkos::Experimental::sqrt(x); }
KOKKOS_INLINE_FUNCTION double fabs(double x) { return Kokkos::Experimental::fabs(x); }
KOKKOS_INLINE_FUNCTION float fabs(float x) { return Kokkos::Experimental::fabs(x); }
KOKKOS_INLINE_FUNCTION bool isfinite(double x) { return Kokkos::Experimental::isfinite(x); }
#endif

// A Kokkos command-line argument in the spelling this Kokkos knows: 3.7 renamed
// --kokkos-threads to --kokkos-num-threads (and --kokkos-ndevices to
// --kokkos-num-devices, which 3.4 already knew), and 4.3 dropped the old names, so
// either spelling of the thread count reaches every version. Others pass as given.
inline std::string kokkos_argument_spelling(const std::string& arg) {
  const std::string old_threads = "--kokkos-threads", new_threads = "--kokkos-num-threads";
  const auto renamed = [&arg](const std::string& from, const std::string& to) {
    const bool match =
        arg.compare(0, from.size(), from) == 0 && (arg.size() == from.size() || arg[from.size()] == '=');
    return match ? to + arg.substr(from.size()) : std::string();
  };
#if KOKKOS_VERSION >= 30700
  std::string spelled = renamed(old_threads, new_threads);
  if (spelled.empty()) spelled = renamed("--kokkos-ndevices", "--kokkos-num-devices");
#else
  const std::string spelled = renamed(new_threads, old_threads);
#endif
  return spelled.empty() ? arg : spelled;
}

// "3.4.1", "4.3.0" ...
inline std::string kokkos_version_string() {
  const int v = KOKKOS_VERSION;
  return std::to_string(v / 10000) + "." + std::to_string((v / 100) % 100) + "." + std::to_string(v % 100);
}

// Number of threads / concurrency of an execution space instance (static in 3.x,
// a member in 4.x: calling it on an instance works for both).
template <class ExecSpace>
int concurrency() {
  return ExecSpace().concurrency();
}

#if defined(KOKKOS_ENABLE_HIP)
// The HIP execution space (Kokkos::Experimental until 4.0).
#if KOKKOS_VERSION >= 40000
using HIP = Kokkos::HIP;
#else
using HIP = Kokkos::Experimental::HIP;
#endif
#endif

// The GPUs this process sees, before Kokkos starts (0 for a CPU backend): 4.3
// and later have Kokkos::num_devices(); before, the backends' own static counts.
inline int device_count_before_initialize() {
#if KOKKOS_VERSION >= 40300
  return Kokkos::num_devices();
#elif defined(KOKKOS_ENABLE_CUDA)
  return Kokkos::Cuda::detect_device_count();
#elif defined(KOKKOS_ENABLE_HIP)
  return HIP::detect_device_count();
#else
  return 0;
#endif
}

// Free bytes of the GPU that Kokkos runs on (CUDA, HIP); 0 for a host backend or
// when the runtime cannot say (the callers then check host memory, or nothing).
inline std::uint64_t device_free_bytes() {
  std::size_t free = 0, total = 0;
#if defined(KOKKOS_ENABLE_CUDA)
  if (cudaMemGetInfo(&free, &total) != cudaSuccess) return 0;
#elif defined(KOKKOS_ENABLE_HIP)
  if (hipMemGetInfo(&free, &total) != hipSuccess) return 0;
#endif
  (void)total;
  return free;
}

// The GPU Kokkos runs on, as its runtime names it: CUDA's name and compute
// capability, HIP's name and gfx architecture; empty in a host-only build.
inline std::string gpu_name() {
#if defined(KOKKOS_ENABLE_CUDA)
  int id = 0;
  cudaDeviceProp prop;
  if (cudaGetDevice(&id) == cudaSuccess && cudaGetDeviceProperties(&prop, id) == cudaSuccess)
    return std::string(prop.name) + " (compute capability " + std::to_string(prop.major) + "." +
           std::to_string(prop.minor) + ")";
  return "CUDA device (properties unavailable)";
#elif defined(KOKKOS_ENABLE_HIP)
  int id = 0;
  hipDeviceProp_t prop;
  if (hipGetDevice(&id) == hipSuccess && hipGetDeviceProperties(&prop, id) == hipSuccess)
    return std::string(prop.name) + " (" + prop.gcnArchName + ")";
  return "HIP device (properties unavailable)";
#else
  return "";
#endif
}

}  // namespace compat
}  // namespace kdem

// Kokkos 3.x calls a custom reducer's join through volatile references; 4.x uses
// plain references and deprecates the volatile form. Reducers declare both through
// this macro so each version finds the one it wants.
#if KOKKOS_VERSION < 40000
#define KDEM_VOLATILE_JOIN(Value, Op)                                                      \
  KOKKOS_INLINE_FUNCTION void join(volatile Value& dst, const volatile Value& src) const { \
    Op::join(dst, src);                                                                    \
  }
#else
#define KDEM_VOLATILE_JOIN(Value, Op)
#endif

// Per-item kernel bodies (KOKKOS_LAMBDA) marked KDEM_INLINE_BODY are inlined into
// Kokkos' loop on host backends: GCC otherwise calls the hot force kernels' bodies
// out of line once they grow, losing ~25% of the step (measured with perf).
// Device compilers inline kernel bodies anyway, so there it expands to nothing.
#if (defined(__GNUC__) || defined(__clang__)) && !defined(KOKKOS_ENABLE_CUDA) && \
    !defined(KOKKOS_ENABLE_HIP) && !defined(KOKKOS_ENABLE_SYCL)
#define KDEM_INLINE_BODY __attribute__((always_inline))
#else
#define KDEM_INLINE_BODY
#endif
