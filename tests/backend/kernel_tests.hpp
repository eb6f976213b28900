// Engine kernels on one backend (Cabana's harness: tests/CMakeLists.txt compiles
// this file once per execution space the Kokkos build has, with
// KDEM_TEST_EXECSPACE and KDEM_TEST_BACKEND set): the CSR row sort against
// std::sort, the plane distance against sqrt, and the contact history's
// save/restore of a build's members across a reorder of their particles, with a
// hash map too small at first (the failed_insert() rehash-and-retry path). The
// list builds themselves are checked against a brute-force search through the
// engine on each backend (test_replicas.cpp: Replicas.EachSegmentHoldsItsReplicasPairs).
#include <gtest/gtest.h>

#include <Kokkos_Core.hpp>
#include <algorithm>
#include <array>
#include <cstdint>
#include <map>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include "core/kernels/contact_law.hpp"
#include "core/kernels/history.hpp"
#include "core/kernels/segments.hpp"
#include "kdem/particles.hpp"

#define KDEM_CAT_(a, b) a##b
#define KDEM_CAT(a, b) KDEM_CAT_(a, b)
#define KDEM_BACKEND_TEST(name) TEST(KDEM_CAT(Kernels_, KDEM_TEST_BACKEND), name)

namespace {

using Exec = KDEM_TEST_EXECSPACE;
using Mem = typename Exec::memory_space;
using Views = kdem::ParticleViews<Mem>;

struct HostSpheres {
  std::vector<double> x, y, z, r, m;
  std::vector<int> id;
  std::vector<std::uint32_t> flags;
  std::size_t size() const { return id.size(); }
};

// n random spheres of radius 0.4..0.6 in a 12 x 12 x 3 box (ids 1..n in a
// shuffled order, every seventh frozen): dense enough that most spheres have
// several candidates, loose enough that the list is not every pair.
HostSpheres random_spheres(int n, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> ux(0.0, 12.0), uz(0.0, 3.0), ur(0.4, 0.6);
  HostSpheres s;
  for (int i = 0; i < n; ++i) {
    s.x.push_back(ux(rng));
    s.y.push_back(ux(rng));
    s.z.push_back(uz(rng));
    s.r.push_back(ur(rng));
    s.m.push_back(4.18879 * s.r.back() * s.r.back() * s.r.back());  // density 1: masses differ
    s.id.push_back(i + 1);
    s.flags.push_back(i % 7 == 0 ? kdem::kFrozen : 0u);
  }
  std::shuffle(s.id.begin(), s.id.end(), rng);
  return s;
}

Views upload(const HostSpheres& s) {
  Views p;
  const int n = static_cast<int>(s.size());
  p.allocate(n, 0, true, "test::");
  p.count = n;
  auto x = Kokkos::create_mirror_view(p.x);
  auto radius = Kokkos::create_mirror_view(p.radius);
  auto mass = Kokkos::create_mirror_view(p.mass);
  auto id = Kokkos::create_mirror_view(p.id);
  auto flags = Kokkos::create_mirror_view(p.flags);
  for (int i = 0; i < n; ++i) {
    x(i, 0) = s.x[i];
    x(i, 1) = s.y[i];
    x(i, 2) = s.z[i];
    radius(i) = s.r[i];
    mass(i) = s.m[i];
    id(i) = s.id[i];
    flags(i) = s.flags[i];
  }
  Kokkos::deep_copy(p.x, x);
  Kokkos::deep_copy(p.radius, radius);
  Kokkos::deep_copy(p.mass, mass);
  Kokkos::deep_copy(p.id, id);
  Kokkos::deep_copy(p.flags, flags);
  for (auto v : {p.v, p.omega, p.force, p.torque, p.x_at_build}) Kokkos::deep_copy(v, 0.0);
  Kokkos::deep_copy(p.type, 1);
  return p;
}

template <class View>
std::vector<typename View::non_const_value_type> host_vector(const View& v, std::size_t n) {
  auto h = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), v);
  return std::vector<typename View::non_const_value_type>(h.data(), h.data() + n);
}

// The wall law takes |dist| for LAMMPS' sqrt(dist^2): the two must agree to the bit
// on the backend, in float and double, over every exponent a contact can have
// (and the fallback covers the squares that would underflow or overflow).
template <class Real>
int plane_distance_mismatches(int samples) {
  int bad = 0;
  Kokkos::parallel_reduce(
      "test::plane_distance", Kokkos::RangePolicy<Exec>(0, samples),
      KOKKOS_LAMBDA(const int k, int& count) {
        // A spread of mantissas (a multiplicative hash) and exponents 2^-40 .. 2^20,
        // both signs, plus a few values whose squares are subnormal or overflow.
        const std::uint32_t h = static_cast<std::uint32_t>(k) * 2654435761u;
        Real x = Real(1) + Real(h % 8388608u) / Real(8388608);
        const int e = k % 61 - 40;
        for (int q = 0; q < (e < 0 ? -e : e); ++q) x = e < 0 ? x / Real(2) : x * Real(2);
        if (k % 2) x = -x;
        if (k % 1009 == 0) x = Real(1e-30);
        if (k % 1013 == 0) x = Real(3e19);
        const Real rsq = x * x;
        if (kdem::kernels::plane_distance(x, rsq) != kdem::compat::sqrt(rsq)) ++count;
      },
      bad);
  return bad;
}

KDEM_BACKEND_TEST(PlaneDistanceIsTheRootOfTheSquare) {
  EXPECT_EQ(plane_distance_mismatches<double>(2000000), 0);
  EXPECT_EQ(plane_distance_mismatches<float>(2000000), 0);
}

// sort_rows sorts every CSR row (empty rows, duplicates and long rows included)
// and keeps each row's entries.
KDEM_BACKEND_TEST(RowSortSortsEveryRow) {
  std::mt19937_64 rng(5);
  std::vector<int> offsets{0};
  std::vector<std::uint64_t> entries;
  for (int r = 0; r < 500; ++r) {
    const int len = r % 11 == 0 ? 0 : static_cast<int>(rng() % (r % 50 == 1 ? 200 : 9));
    for (int k = 0; k < len; ++k) entries.push_back(rng() % 40);  // many duplicates
    offsets.push_back(static_cast<int>(entries.size()));
  }
  Kokkos::View<int*, Mem> d_offsets("test::offsets", offsets.size());
  Kokkos::View<std::uint64_t*, Mem> d_entries("test::entries", entries.size());
  Kokkos::deep_copy(d_offsets, Kokkos::View<int*, Kokkos::HostSpace, Kokkos::MemoryUnmanaged>(
                                   offsets.data(), offsets.size()));
  Kokkos::deep_copy(d_entries, Kokkos::View<std::uint64_t*, Kokkos::HostSpace, Kokkos::MemoryUnmanaged>(
                                   entries.data(), entries.size()));
  kdem::kernels::sort_rows<Exec>(Exec(), "test::sort_rows", d_offsets, d_entries, 500);
  const auto sorted = host_vector(d_entries, entries.size());
  for (int r = 0; r < 500; ++r) {
    std::vector<std::uint64_t> want(entries.begin() + offsets[r], entries.begin() + offsets[r + 1]);
    std::sort(want.begin(), want.end());
    const std::vector<std::uint64_t> got(sorted.begin() + offsets[r], sorted.begin() + offsets[r + 1]);
    EXPECT_EQ(got, want) << "row " << r;
  }
}

// A half list of the spheres by brute force, rows [begin, end) of a block each
// with its partners j > i of the same block within Ri + Rj + skin (CSR over all
// rows; the rows of every block in turn).
struct HostList {
  std::vector<int> offsets{0}, partner;
};

HostList brute_force_list(const HostSpheres& s, const std::vector<int>& block_base, double skin) {
  HostList l;
  for (std::size_t b = 0; b + 1 < block_base.size(); ++b)
    for (int i = block_base[b]; i < block_base[b + 1]; ++i) {
      for (int j = i + 1; j < block_base[b + 1]; ++j) {
        const double dx = s.x[i] - s.x[j], dy = s.y[i] - s.y[j], dz = s.z[i] - s.z[j];
        const double cut = s.r[i] + s.r[j] + skin;
        if (dx * dx + dy * dy + dz * dz <= cut * cut) l.partner.push_back(j);
      }
      l.offsets.push_back(static_cast<int>(l.partner.size()));
    }
  return l;
}

template <class T>
Kokkos::View<T*, Mem> device_vector(const std::vector<T>& v, const char* label) {
  Kokkos::View<T*, Mem> d(std::string(label), v.size());
  Kokkos::deep_copy(d,
                    Kokkos::View<const T*, Kokkos::HostSpace, Kokkos::MemoryUnmanaged>(v.data(), v.size()));
  return d;
}

kdem::PairList<Mem> upload_list(const HostList& l, const std::vector<std::array<double, 3>>& shear) {
  kdem::PairList<Mem> list;
  list.offsets = device_vector(l.offsets, "test::offsets");
  list.partner = device_vector(l.partner, "test::partner");
  list.pairs = static_cast<int>(l.partner.size());
  list.shear = kdem::PairList<Mem>::vec3_view("test::shear", list.pairs);
  list.touch = Kokkos::View<std::uint8_t*, Mem>("test::touch", list.pairs);
  auto h = Kokkos::create_mirror_view(list.shear);
  for (int k = 0; k < list.pairs; ++k)
    for (int d = 0; d < 3; ++d) h(k, d) = shear[k][d];
  Kokkos::deep_copy(list.shear, h);
  return list;
}

// Two replicas of rows [0, n) and [n, 2n) (each block a sphere set; no sentinel
// rows: the history kernels read only the live rows), replica 0 the build's member.
struct TwoReplicas {
  kdem::kernels::RebuildSet<Mem> set;
  std::vector<int> base;
};

TwoReplicas two_replicas(int n) {
  TwoReplicas t;
  t.base = {0, n, 2 * n};
  std::vector<int> replica_of_row(2 * n);
  for (int i = 0; i < 2 * n; ++i) replica_of_row[i] = i < n ? 0 : 1;
  t.set.plan = device_vector(std::vector<int>{kdem::kernels::kRebuild, 0}, "test::plan");
  t.set.base = device_vector(t.base, "test::base");
  t.set.end = device_vector(std::vector<int>{n, 2 * n}, "test::end");
  t.set.replica = device_vector(replica_of_row, "test::replica");
  t.set.lo = 0;
  t.set.hi = 2 * n;
  t.set.replicas = 2;
  return t;
}

// Shear oriented from the row's sphere to its partner (ids a -> c); every third
// pair none.
std::array<double, 3> shear_of(int k, int a, int c) {
  return k % 3 == 0 ? std::array<double, 3>{0, 0, 0}
                    : std::array<double, 3>{1e-3 * a, -1e-3 * c, 1e-6 * (a + c)};
}

// The shear of every touching pair of the member survives save_history, a
// reorder of its rows (reversed, so many pairs change their row owner and the
// sign of their orientation) and restore_history: each pair gets its shear back
// with the sign of its new orientation, pairs without shear get zero and touch =
// 0. The other replica's shear is neither saved nor touched. The map starts far
// too small: the save rehashes and retries.
KDEM_BACKEND_TEST(HistoryOfABuildsMembersSurvivesAReorder) {
  const double skin = 0.3;
  const int n = 500;
  HostSpheres s = random_spheres(n, 3), other = random_spheres(n, 4);
  for (std::size_t i = 0; i < other.size(); ++i) {  // ids unique across the two
    s.x.push_back(other.x[i]), s.y.push_back(other.y[i]), s.z.push_back(other.z[i]);
    s.r.push_back(other.r[i]), s.m.push_back(other.m[i]), s.flags.push_back(other.flags[i]);
    s.id.push_back(other.id[i] + n);
  }
  const TwoReplicas t = two_replicas(n);
  const HostList first = brute_force_list(s, t.base, skin);
  std::vector<std::array<double, 3>> shear;
  std::map<std::pair<int, int>, std::array<double, 3>> stored;  // replica 0: (id i, id j) oriented i -> j
  for (int i = 0; i < 2 * n; ++i)
    for (int k = first.offsets[i]; k < first.offsets[i + 1]; ++k) {
      const int a = s.id[i], c = s.id[first.partner[k]];
      shear.push_back(shear_of(k, a, c));
      if (k % 3 != 0 && i < n) stored[{a, c}] = shear.back();
    }
  const Views p = upload(s);
  kdem::kernels::HistoryMap<Exec, Mem> map(16);
  kdem::kernels::save_history<Exec>(Exec(), p, upload_list(first, shear), t.set, map);
  EXPECT_EQ(map.size(), static_cast<std::uint32_t>(stored.size())) << "replica 0's touching pairs only";
  EXPECT_GT(map.capacity(), 16u) << "the save should have rehashed";

  HostSpheres flipped = s;  // replica 0's rows reversed
  for (auto* v : {&flipped.x, &flipped.y, &flipped.z, &flipped.r, &flipped.m})
    std::reverse(v->begin(), v->begin() + n);
  std::reverse(flipped.id.begin(), flipped.id.begin() + n);
  std::reverse(flipped.flags.begin(), flipped.flags.begin() + n);
  const HostList second = brute_force_list(flipped, t.base, skin);
  ASSERT_EQ(second.partner.size(), first.partner.size()) << "the same spheres have the same pairs";
  const std::array<double, 3> marker{7.0, 8.0, 9.0};  // replica 1's shear in the new list
  std::vector<std::array<double, 3>> before(second.partner.size(), marker);
  const kdem::PairList<Mem> list = upload_list(second, before);
  kdem::kernels::restore_history<Exec>(Exec(), upload(flipped), list, t.set, map);
  const auto touch = host_vector(list.touch, list.pairs);
  auto shear2 = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), list.shear);
  int restored = 0;
  for (int i = 0; i < 2 * n; ++i)
    for (int k = second.offsets[i]; k < second.offsets[i + 1]; ++k) {
      const int a = flipped.id[i], c = flipped.id[second.partner[k]];
      std::array<double, 3> want = i < n ? std::array<double, 3>{0, 0, 0} : marker;
      bool touching = false;
      if (auto it = stored.find({a, c}); it != stored.end()) {
        want = it->second;
        touching = true;
      } else if (auto rev = stored.find({c, a}); rev != stored.end()) {
        for (int d = 0; d < 3; ++d) want[d] = -rev->second[d];  // the other orientation
        touching = true;
      }
      for (int d = 0; d < 3; ++d) EXPECT_EQ(shear2(k, d), want[d]) << "pair " << a << "-" << c;
      EXPECT_EQ(touch[k], touching ? 1 : 0) << (i < n ? "a member's pair" : "replica 1 is not a member");
      restored += touching;
    }
  EXPECT_EQ(restored, static_cast<int>(stored.size()));
}

}  // namespace
