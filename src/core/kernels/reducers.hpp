// Custom reductions: the bounding box of the particles, and the per-step status
// read by the host once per step (neighbour check, outlet, non-finite values).
#pragma once

#include <Kokkos_Core.hpp>

#include "kdem/compat.hpp"

namespace kdem {
namespace kernels {

// A reducer whose value is a small struct and whose join/init live in Op. Op's
// join is a template so it serves plain (4.x) and volatile (3.x) references.
template <class Value, class Op>
struct StructReducer {
  using reducer = StructReducer;
  using value_type = Value;
  using result_view_type = Kokkos::View<value_type, Kokkos::HostSpace, Kokkos::MemoryUnmanaged>;

  explicit StructReducer(value_type& result) : result_(&result) {}

  KOKKOS_INLINE_FUNCTION void join(value_type& dst, const value_type& src) const { Op::join(dst, src); }
  KDEM_VOLATILE_JOIN(value_type, Op)
  KOKKOS_INLINE_FUNCTION void init(value_type& v) const { Op::init(v); }
  KOKKOS_INLINE_FUNCTION value_type& reference() const { return *result_.data(); }
  KOKKOS_INLINE_FUNCTION result_view_type view() const { return result_; }
  KOKKOS_INLINE_FUNCTION bool references_scalar() const { return true; }

 private:
  result_view_type result_;
};

struct Box {
  double lo[3];
  double hi[3];
};

struct BoxOp {
  template <class A, class B>
  KOKKOS_INLINE_FUNCTION static void join(A& dst, B& src) {
    for (int d = 0; d < 3; ++d) {
      if (src.lo[d] < dst.lo[d]) dst.lo[d] = src.lo[d];
      if (src.hi[d] > dst.hi[d]) dst.hi[d] = src.hi[d];
    }
  }
  KOKKOS_INLINE_FUNCTION static void init(Box& b) {
    for (int d = 0; d < 3; ++d) {
      b.lo[d] = 1e300;
      b.hi[d] = -1e300;
    }
  }
};
using BoxReducer = StructReducer<Box, BoxOp>;

struct StepStatus {
  double max_disp2;    // largest squared displacement since the last list build
  int below_outlet;    // mobile particles below the outlet height
  int outside_box;     // particles outside the lost box of a replica with an outlet
  int non_finite;      // particles with a NaN/Inf position, velocity or spin
  double max_overlap;  // largest overlap / radius of the previous force evaluation
};

struct StepStatusOp {
  template <class A, class B>
  KOKKOS_INLINE_FUNCTION static void join(A& dst, B& src) {
    if (src.max_disp2 > dst.max_disp2) dst.max_disp2 = src.max_disp2;
    dst.below_outlet += src.below_outlet;
    dst.outside_box += src.outside_box;
    dst.non_finite += src.non_finite;
    if (src.max_overlap > dst.max_overlap) dst.max_overlap = src.max_overlap;
  }
  KOKKOS_INLINE_FUNCTION static void init(StepStatus& s) {
    s.max_disp2 = 0.0;
    s.below_outlet = 0;
    s.outside_box = 0;
    s.non_finite = 0;
    s.max_overlap = 0.0;
  }
};
using StepStatusReducer = StructReducer<StepStatus, StepStatusOp>;

}  // namespace kernels
}  // namespace kdem
