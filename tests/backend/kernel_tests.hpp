// Engine kernels on one backend (Cabana's harness: tests/CMakeLists.txt compiles
// this file once per execution space the Kokkos build has, with
// KDEM_TEST_EXECSPACE and KDEM_TEST_BACKEND set): the half pair list against a
// brute-force search, the CSR row sort against std::sort, and the contact
// history's save/restore across a reorder of the particles, with a hash map too
// small at first (the failed_insert() rehash-and-retry path).
#include <gtest/gtest.h>

#include <Kokkos_Core.hpp>
#include <algorithm>
#include <array>
#include <cstdint>
#include <map>
#include <random>
#include <set>
#include <utility>
#include <vector>

#include "core/kernels/contact_law.hpp"
#include "core/kernels/history.hpp"
#include "core/kernels/neighbors.hpp"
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

HostSpheres download(const Views& p) {
  auto x = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), p.x);
  auto radius = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), p.radius);
  auto mass = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), p.mass);
  auto id = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), p.id);
  auto flags = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), p.flags);
  HostSpheres s;
  for (int i = 0; i < p.count; ++i) {
    s.x.push_back(x(i, 0));
    s.y.push_back(x(i, 1));
    s.z.push_back(x(i, 2));
    s.r.push_back(radius(i));
    s.m.push_back(mass(i));
    s.id.push_back(id(i));
    s.flags.push_back(flags(i));
  }
  return s;
}

// As the engine's list build: sort the particles by cell (into `sorted`), then
// build the half list over the sorted order.
struct BuiltList {
  Views sorted;
  kdem::PairList<Mem> list;
};

BuiltList sort_and_build(const Views& p, double skin) {
  const kdem::kernels::Box box = kdem::kernels::particle_bounds<Exec>(Exec(), p);
  const kdem::kernels::BinGrid grid = kdem::kernels::make_grid(box, 2 * 0.6 + skin, 1L << 16);
  kdem::kernels::BinStorage<Mem> bins;
  kdem::kernels::bin_sort_order<Exec>(Exec(), p, grid, bins);
  BuiltList b;
  b.sorted.allocate(p.count, 0, true, "test::sorted::");
  kdem::kernels::gather_particles<Exec>(Exec(), p, b.sorted, bins.order, p.count);
  kdem::kernels::build_pair_list<Exec>(Exec(), b.sorted, grid, bins, skin, true, b.list);
  return b;
}

template <class View>
std::vector<typename View::non_const_value_type> host_vector(const View& v, std::size_t n) {
  auto h = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), v);
  return std::vector<typename View::non_const_value_type>(h.data(), h.data() + n);
}

// k -> n - 1 - k: the particles in reverse order.
Kokkos::View<int*, Mem> reverse_order(int n) {
  Kokkos::View<int*, Mem> order(Kokkos::view_alloc(Kokkos::WithoutInitializing, "test::reversed"), n);
  Kokkos::parallel_for(
      "test::reverse", Kokkos::RangePolicy<Exec>(0, n), KOKKOS_LAMBDA(const int k) { order(k) = n - 1 - k; });
  return order;
}

// The pair list holds exactly the pairs within Ri + Rj + skin that are not both
// frozen, each once, in the row of its lower index; each particle's gather row
// holds exactly its pairs, sorted by partner id.
KDEM_BACKEND_TEST(PairListMatchesBruteForce) {
  const double skin = 0.3;
  const BuiltList b = sort_and_build(upload(random_spheres(600, 11)), skin);
  const HostSpheres s = download(b.sorted);
  const int n = static_cast<int>(s.size());
  std::set<std::pair<int, int>> expected;  // (lower index, higher index) in the sorted order
  for (int i = 0; i < n; ++i)
    for (int j = i + 1; j < n; ++j) {
      const double dx = s.x[i] - s.x[j], dy = s.y[i] - s.y[j], dz = s.z[i] - s.z[j];
      const double cut = s.r[i] + s.r[j] + skin;
      if (dx * dx + dy * dy + dz * dz <= cut * cut &&
          !((s.flags[i] & kdem::kFrozen) && (s.flags[j] & kdem::kFrozen)))
        expected.insert({i, j});
    }
  ASSERT_GT(expected.size(), static_cast<std::size_t>(n)) << "the scene must have several pairs per sphere";
  const auto offsets = host_vector(b.list.offsets, n + 1);
  const auto partner = host_vector(b.list.partner, b.list.pairs);
  const auto owner = host_vector(b.list.owner, b.list.pairs);
  std::set<std::pair<int, int>> listed;
  for (int i = 0; i < n; ++i)
    for (int k = offsets[i]; k < offsets[i + 1]; ++k) {
      EXPECT_EQ(owner[k], i);
      EXPECT_GT(partner[k], i) << "a half list row holds partners j > i";
      EXPECT_TRUE(listed.insert({i, partner[k]}).second) << "pair listed twice";
    }
  EXPECT_EQ(b.list.pairs, static_cast<int>(expected.size()));
  EXPECT_EQ(listed, expected);
  // Each pair's reduced radius and mass, stored at the build, are exactly what the
  // law computed per contact before (and LAMMPS computes): frozen partners count
  // with the mobile one's mass.
  auto reduced = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), b.list.reduced);
  for (int k = 0; k < b.list.pairs; ++k) {
    const int i = owner[k], j = partner[k];
    const bool fi = s.flags[i] & kdem::kFrozen, fj = s.flags[j] & kdem::kFrozen;
    EXPECT_EQ(reduced(k, 0), s.r[i] * s.r[j] / (s.r[i] + s.r[j])) << "pair " << k;
    EXPECT_EQ(reduced(k, 1), fi ? s.m[j] : (fj ? s.m[i] : s.m[i] * s.m[j] / (s.m[i] + s.m[j])))
        << "pair " << k;
  }

  const auto g_offsets = host_vector(b.list.gather_offsets, n + 1);
  const auto gather = host_vector(b.list.gather, 2 * b.list.pairs);
  std::vector<std::multiset<int>> partners_of(n);
  for (const auto& [i, j] : expected) {
    partners_of[i].insert(s.id[j]);
    partners_of[j].insert(s.id[i]);
  }
  for (int i = 0; i < n; ++i) {
    std::multiset<int> seen;
    for (int q = g_offsets[i]; q < g_offsets[i + 1]; ++q) {
      seen.insert(static_cast<int>(gather[q] >> 32));
      if (q > g_offsets[i]) {
        EXPECT_LT(gather[q - 1], gather[q]) << "gather row " << i << " not sorted";
      }
      const int code = static_cast<int>(gather[q] & 0xffffffffu), pair = code / 2, side = code % 2;
      EXPECT_EQ(side == 0 ? owner[pair] : partner[pair], i) << "gather entry of another particle";
    }
    EXPECT_EQ(seen, partners_of[i]) << "gather row of particle " << i;
  }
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

// The shear of every touching pair survives save_history, a reorder of the
// particles (reversed, so many pairs change their row owner and the sign of
// their orientation) and restore_history: each pair gets its shear back with
// the sign of its new orientation, and pairs without shear get zero and
// touch = 0. The map starts far too small: the save rehashes and retries.
KDEM_BACKEND_TEST(HistorySurvivesAReorder) {
  const double skin = 0.3;
  const BuiltList first = sort_and_build(upload(random_spheres(500, 3)), skin);
  const int n = first.sorted.count, pairs = first.list.pairs;
  const auto id = host_vector(first.sorted.id, n);
  const auto owner = host_vector(first.list.owner, pairs);
  const auto partner = host_vector(first.list.partner, pairs);
  // Shear oriented from the row owner to its partner; every third pair none.
  auto shear = Kokkos::create_mirror_view(first.list.shear);
  std::map<std::pair<int, int>, std::array<double, 3>> stored;  // (id i, id j) oriented i -> j
  for (int k = 0; k < pairs; ++k) {
    const int a = id[owner[k]], c = id[partner[k]];
    const std::array<double, 3> s = k % 3 == 0 ? std::array<double, 3>{0, 0, 0}
                                               : std::array<double, 3>{1e-3 * a, -1e-3 * c, 1e-6 * (a + c)};
    for (int d = 0; d < 3; ++d) shear(k, d) = s[d];
    if (k % 3 != 0) stored[{a, c}] = s;
  }
  Kokkos::deep_copy(first.list.shear, shear);
  kdem::kernels::HistoryMap<Exec, Mem> map(16);
  kdem::kernels::save_history<Exec>(Exec(), first.sorted, first.list, map);
  EXPECT_EQ(map.size(), static_cast<std::uint32_t>(stored.size()));
  EXPECT_GT(map.capacity(), 16u) << "the save should have rehashed";

  Views flipped;
  flipped.allocate(n, 0, true, "test::flipped::");
  kdem::kernels::gather_particles<Exec>(Exec(), first.sorted, flipped, reverse_order(n), n);
  BuiltList second = sort_and_build(flipped, skin);
  kdem::kernels::restore_history<Exec>(Exec(), second.sorted, second.list, map);
  const int pairs2 = second.list.pairs;
  EXPECT_EQ(pairs2, pairs) << "the same spheres have the same pairs";
  const auto id2 = host_vector(second.sorted.id, n);
  const auto owner2 = host_vector(second.list.owner, pairs2);
  const auto partner2 = host_vector(second.list.partner, pairs2);
  const auto touch2 = host_vector(second.list.touch, pairs2);
  auto shear2 = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), second.list.shear);
  int restored = 0;
  for (int k = 0; k < pairs2; ++k) {
    const int a = id2[owner2[k]], c = id2[partner2[k]];
    std::array<double, 3> want{0, 0, 0};
    bool touching = false;
    if (auto it = stored.find({a, c}); it != stored.end()) {
      want = it->second;
      touching = true;
    } else if (auto rev = stored.find({c, a}); rev != stored.end()) {
      for (int d = 0; d < 3; ++d) want[d] = -rev->second[d];  // the other orientation
      touching = true;
    }
    for (int d = 0; d < 3; ++d) EXPECT_EQ(shear2(k, d), want[d]) << "pair " << a << "-" << c;
    EXPECT_EQ(touch2[k], touching ? 1 : 0);
    restored += touching;
  }
  EXPECT_EQ(restored, static_cast<int>(stored.size()));
}

}  // namespace
