// The 3D silo (hopper.orifice = "circle", docs/hopper.md "The circular
// orifice"): the base leaves a clear disc of diameter D and no gap elsewhere, the
// deep fill equals sequential deletion done by brute force, the measurement
// boxes are discs about the axis, bad keys are refused, and a small silo drains
// through its orifice with the measurements of a hopper.
#include <gtest/gtest.h>

#include <Kokkos_Core.hpp>
#include <algorithm>
#include <array>
#include <cmath>
#include <nlohmann/json.hpp>
#include <random>
#include <string>
#include <vector>

#include "hopper/detail.hpp"
#include "hopper/kernels.hpp"
#include "kdem/h5.hpp"
#include "kdem/hopper.hpp"
#include "kdem/scene.hpp"
#include "kdem/types.hpp"
#include "run_outputs.hpp"
#include "test_util.hpp"
#include "tiny_hopper.hpp"

namespace {

namespace fs = std::filesystem;
using nlohmann::json;

kdem::HopperConfig small_silo(double opening, double spacing) {
  kdem::HopperConfig h;
  h.orifice = kdem::Orifice::Circle;
  h.width = 10.0;
  h.depth = 9.0;  // not square: the axis is at (width/2, depth/2) for any cross-section
  h.height = 8.0;
  h.opening = opening;
  h.base_spacing = spacing;
  h.fill = 1500;
  return h;
}

double nearest_base2(const kdem::HopperBuild& b, double x, double z) {
  double nearest = 1e300;
  for (int i = 0; i < b.base_count; ++i) {
    const double dx = x - b.particles.x[i][0], dz = z - b.particles.x[i][2];
    nearest = std::min(nearest, dx * dx + dz * dz);
  }
  return nearest;
}

// The clear diameter is exactly D (the nearest base centre is D/2 + r from the
// axis, none nearer), a sphere centred anywhere in the base plane between the
// walls outside the disc overlaps a base sphere, and one centred up to D/2 - r
// from the axis touches none (it can fall through).
TEST(SiloFill, TheBaseLeavesAClearDiscOfDiameterDAndNoGap) {
  for (double opening : {3.0, 4.5})
    for (double spacing : {0.25, 0.5}) {
      const kdem::HopperConfig h = small_silo(opening, spacing);
      SCOPED_TRACE("D " + std::to_string(opening) + ", spacing " + std::to_string(spacing));
      const kdem::HopperBuild b = kdem::build_hopper(h, 3);
      const double r = 0.5 * h.diameter, xc = 0.5 * h.width, zc = 0.5 * h.depth;
      ASSERT_EQ(b.base_count, kdem::hopper_base_count(h));
      double min_rho = 1e300;
      for (int i = 0; i < b.base_count; ++i) {
        EXPECT_EQ(b.particles.type[i], 2);
        EXPECT_EQ(b.particles.x[i][1], 0.0);
        min_rho = std::min(min_rho, std::hypot(b.particles.x[i][0] - xc, b.particles.x[i][2] - zc));
      }
      EXPECT_NEAR(min_rho, 0.5 * opening + r, 1e-12);
      int open = 0;
      for (double x = r; x <= h.width - r; x += 0.05)
        for (double z = r; z <= h.depth - r + 1e-12; z += 0.05) {
          if (std::hypot(x - xc, z - zc) < 0.5 * opening) continue;  // the orifice
          if (nearest_base2(b, x, z) >= 4 * r * r && open++ < 3)
            ADD_FAILURE() << "a sphere passes the base at x=" << x << " z=" << z;
        }
      EXPECT_EQ(open, 0);
      for (int k = 0; k < 64; ++k) {  // the largest circle a sphere's centre can pass through
        const double phi = 2 * 3.14159265358979323846 * k / 64, rho = 0.5 * opening - r - 1e-9;
        EXPECT_GE(nearest_base2(b, xc + rho * std::cos(phi), zc + rho * std::sin(phi)), 4 * r * r - 1e-9)
            << k;
      }
    }
}

// Sequential deletion in insertion order, by brute force over every kept sphere,
// keeps exactly the fill's spheres in a deep scene (where the fill's cells are 3D).
TEST(SiloFill, DeepFillIsSequentialDeletion) {
  const kdem::HopperConfig h = small_silo(4.0, 0.5);
  const kdem::HopperBuild b = kdem::build_hopper(h, 5);
  // The same draws as the fill (hopper.md: x, y, z per insertion from mt19937_64).
  std::mt19937_64 rng(5);
  auto u01 = [&] { return static_cast<double>(rng() >> 11) * 0x1.0p-53; };
  const double d = h.diameter, r = 0.5 * d;
  std::vector<std::array<double, 3>> kept;
  for (std::int64_t k = 0; k < h.fill; ++k) {
    const double x = r + (h.width - d) * u01(), y = d + (h.height - r - d) * u01(),
                 z = r + (h.depth - d) * u01();
    bool free = true;
    for (const auto& q : kept)
      if ((x - q[0]) * (x - q[0]) + (y - q[1]) * (y - q[1]) + (z - q[2]) * (z - q[2]) < d * d) {
        free = false;
        break;
      }
    if (free) kept.push_back({x, y, z});
  }
  ASSERT_EQ(b.particles.size() - b.base_count, kept.size());
  for (std::size_t k = 0; k < kept.size(); ++k) EXPECT_EQ(b.particles.x[b.base_count + k], kept[k]) << k;
}

// The bulk packing of a simple cubic lattice of spacing d is pi/6 in any box (the
// box's faces fall between centres or halve a layer exactly), in a deep silo (the
// box 2 d from every wall) and in the quasi-2D slot (the box spans the depth, one
// sphere per d x d x depth cell: pi/6 / 1.2).
TEST(SiloFill, BulkPackingOfACubicLatticeIsItsVolumeFraction) {
  for (double depth : {12.0, 1.2}) {
    SCOPED_TRACE("depth " + std::to_string(depth));
    kdem::HopperConfig h = small_silo(4.0, 0.5);
    h.width = 12.0;
    h.depth = depth;
    kdem::HostParticles p;
    std::int64_t id = 1;
    const int nz = depth > 6 ? 12 : 1;
    for (int y = 0; y < 20; ++y)
      for (int z = 0; z < nz; ++z)
        for (int x = 0; x < 12; ++x) p.push(id++, 1, 1.0, 1.0, {x + 0.5, y + 0.5, nz == 1 ? 0.6 : z + 0.5});
    const double pi = 3.14159265358979323846;
    EXPECT_NEAR(kdem::hopper_detail::bulk_packing(p, h), depth > 6 ? pi / 6 : pi / 6 / 1.2, 1e-12);
    kdem::HostParticles shallow;  // 6 layers: no box between 4 d up and 2 d under the surface
    for (std::size_t i = 0; i < p.size() && p.x[i][1] < 6; ++i) shallow.push(p.id[i], 1, 1.0, 1.0, p.x[i]);
    EXPECT_TRUE(std::isnan(kdem::hopper_detail::bulk_packing(shallow, h)));
  }
}

struct Sphere {
  double x, y, z;
  bool frozen;
};

kdem::ParticleViews<kdem::MemSpace> views_of(const std::vector<Sphere>& s) {
  kdem::ParticleViews<kdem::MemSpace> p;
  p.allocate(static_cast<int>(s.size()), 0, false, "silo::");
  p.count = static_cast<int>(s.size());
  auto x = Kokkos::create_mirror_view(p.x), v = Kokkos::create_mirror_view(p.v);
  auto radius = Kokkos::create_mirror_view(p.radius);
  auto flags = Kokkos::create_mirror_view(p.flags);
  for (std::size_t i = 0; i < s.size(); ++i) {
    x(i, 0) = s[i].x;
    x(i, 1) = s[i].y;
    x(i, 2) = s[i].z;
    for (int c = 0; c < 3; ++c) v(i, c) = c == 1 ? -1.0 : 0.0;
    radius(i) = 0.5;
    flags(i) = s[i].frozen ? kdem::kFrozen : 0u;
  }
  Kokkos::deep_copy(p.x, x);
  Kokkos::deep_copy(p.v, v);
  Kokkos::deep_copy(p.radius, radius);
  Kokkos::deep_copy(p.flags, flags);
  return p;
}

kdem::kernels::HopperProbe probe_at(bool circle) {
  kdem::kernels::HopperProbe pr{};
  pr.xc = 5.0;
  pr.zc = 5.0;
  pr.half_open = 2.0;
  pr.circle = circle ? 1 : 0;
  pr.box_lo_y = -0.5;
  pr.box_hi_y = 0.5;
  pr.exit_bin = 0.25;
  pr.exit_bins = circle ? 8 : 16;
  pr.cell = 1.0;
  pr.field_nx = 10;
  pr.field_ny = 10;
  pr.centre_ny = 10;
  pr.g = 1.0;
  return pr;
}

// The packing box and the exit profile: a disc of diameter D about the axis for
// the orifice, the slot's full-depth strip otherwise; the centre column is
// bounded in z only for the orifice. Volumes against the sphere's exact parts.
TEST(SiloKernels, TheOrificesBoxesAreDiscsAboutTheAxis) {
  const std::vector<Sphere> spheres = {
      {5.0, 0.0, 5.0, false},  // on the axis, wholly in the box
      {6.9, 0.0, 5.0, false},  // 1.9 from the axis: in the disc
      {6.5, 0.0, 6.5, false},  // 2.12 from the axis: outside the disc, inside the slot's strip
      {5.0, 0.5, 5.0, false},  // half above the box (its centre on the box's top: not in the profile)
      {5.0, 0.0, 5.2, true},   // frozen: never counted
      {5.2, 3.5, 5.3, false},  // in the centre column
      {5.2, 4.5, 6.0, false},  // in the slot's centre column only
  };
  const auto p = views_of(spheres);
  const double sphere = 3.14159265358979323846 / 6.0;
  for (bool circle : {true, false}) {
    SCOPED_TRACE(circle ? "circle" : "slot");
    const auto pr = probe_at(circle);
    const long long fixed =
        kdem::kernels::opening_volume_fixed<kdem::ExecSpace>(kdem::ExecSpace(), p, 0, p.count, pr, -0.5, 0.5);
    const double volume = static_cast<double>(fixed) / kdem::kernels::kFixedScale;
    EXPECT_NEAR(volume, (circle ? 2.5 : 3.5) * sphere, 8 / kdem::kernels::kFixedScale);  // 1 ulp of each sum
    kdem::kernels::FlowAccumulators<kdem::MemSpace> acc;
    acc.allocate(pr);
    kdem::kernels::accumulate_flow<kdem::ExecSpace>(kdem::ExecSpace(), p, 0, p.count, pr, acc);
    auto count = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), acc.exit_count);
    auto centre = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), acc.centre_count);
    std::vector<long long> bins(count.data(), count.data() + count.extent(0));
    if (circle) {  // radii 0 and 1.9: bins 0 and 7
      EXPECT_EQ(bins, (std::vector<long long>{1, 0, 0, 0, 0, 0, 0, 1}));
    } else {  // x from the slot's edge at 3: 2, 3.9, 3.5 -> bins 8, 15, 14
      std::vector<long long> want(16, 0);
      want[8] = want[15] = want[14] = 1;
      EXPECT_EQ(bins, want);
    }
    EXPECT_EQ(centre(3), 1);
    EXPECT_EQ(centre(4), circle ? 0 : 1);
    Kokkos::View<double* [2], kdem::MemSpace> samples("silo::samples", 8);
    const int n =
        kdem::kernels::collect_exit_samples<kdem::ExecSpace>(kdem::ExecSpace(), p, 0, p.count, pr, samples);
    EXPECT_EQ(n, circle ? 2 : 3);
    auto s = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), samples);
    EXPECT_NEAR(s(1, 0), 1.9, 1e-12);  // the second sphere's radius, or its x from the centre
    EXPECT_NEAR(s(1, 1), 0.5, 1e-12);  // h = v^2 / 2g
  }
}

class SiloInput : public ::testing::Test {
 protected:
  fs::path dir = kdem_test::scratch_dir();
  void SetUp() override { kdem_test::write_text(dir / "scene.toml", kdem_test::kTinyHopperScene); }
};

TEST_F(SiloInput, OrificeKeysAreChecked) {
  const std::pair<std::string, std::string> cases[] = {
      {"--set 'hopper.orifice=\"square\"'", "hopper.orifice must be \"slot\""},
      {"--set hopper.orifice=1", "hopper.orifice"},
      // the tiny scene is 1.2 d deep: no circle fits with a diameter of base around it
      {"--set 'hopper.orifice=\"circle\"'", "hopper.opening"},
      {"--set 'hopper.orifice=\"circle\"' --set hopper.depth=8 --set hopper.opening=6.5",
       "min(width, depth)"},
  };
  for (const auto& [set, expected] : cases) {
    const auto r = kdem_test::kdem_in(dir, "run scene.toml " + set, 1, 60);
    EXPECT_EQ(r.exit_code, 2) << set << "\n" << r.output;
    EXPECT_NE(r.output.find(expected), std::string::npos) << set << ": expected '" << expected << "' in\n"
                                                          << r.output;
    EXPECT_FALSE(fs::exists(dir / "out" / "summary.json")) << set;
  }
}

// A silo of 9 x 9 d with a 5 d orifice and a column of about 11 d (779
// spheres): it drains through the orifice, and its measurements are about the
// axis. dt 4e-4 is t_c/41 for this contact law (the [dt] line).
TEST_F(SiloInput, ASmallSiloDrainsThroughItsOrifice) {
  const auto r = kdem_test::kdem_in(dir,
                                    "run scene.toml --set 'hopper.orifice=\"circle\"' --set hopper.width=9 "
                                    "--set hopper.depth=9 --set hopper.height=24 --set hopper.opening=5 "
                                    "--set hopper.fill=6000 --set hopper.base_spacing=0.5 --set run.dt=4e-4 "
                                    "--set hopper.settle_ke=1e-3 --set hopper.settle_max_time=30 "
                                    "--set hopper.drain_max_time=1e6 --set hopper.drain_stop_fraction=0.2 "
                                    "--set hopper.track_every=100 --set hopper.field_height=20",
                                    1, 600);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const json s = kdem_test::read_json(dir / "out" / "summary.json");
  EXPECT_EQ(s["orifice"].get<std::string>(), "circle");
  const double n0 = s["particles_initial"].get<double>();
  EXPECT_GT(n0, 600);
  EXPECT_EQ(s["end_reason"].get<std::string>(), "stop_fraction") << "a 5 d orifice drains 80% of the silo";
  // 3D Beverloo's order of magnitude: W = C phi (6/pi) sqrt(g) (D - k d)^(5/2)
  // spheres per tau with C ~ 0.58, k ~ 1.5, phi ~ 0.6: about 15 for D = 5.
  const double w = s["flow_rate"].get<double>(), beverloo = 0.58 * 0.6 * 6 / 3.14159265 * std::pow(3.5, 2.5);
  EXPECT_GT(w / beverloo, 0.5) << w;
  EXPECT_LT(w / beverloo, 2.0) << w;
  // The pile's body at rest: a random packing of frictional spheres, between
  // random loose (0.55) and close (0.64) packing, give or take this small box's
  // sampling error (5 x 5 x 2.5 d: about 80 spheres, sd ~0.02).
  const double bulk = s["bulk_packing"].get<double>();
  EXPECT_GT(bulk, 0.50);
  EXPECT_LT(bulk, 0.70);
  kdem::h5::File f((dir / "out" / "run.h5").string(), kdem::h5::File::Mode::Read);
  EXPECT_EQ(f.attr_double("/packing", "bulk"), bulk);
  EXPECT_EQ(f.attr_string("/parameters", "orifice"), "circle");
  const auto x = f.read_double("/exit/x"), n = f.read_double("/exit/count");
  ASSERT_EQ(x.size(), 10u);  // D/2 / exit_bin
  for (std::size_t b = 0; b < x.size(); ++b) EXPECT_NEAR(x[b], 0.25 * b + 0.125, 1e-12);
  const auto sx = f.read_double("/exit/samples_x");
  ASSERT_FALSE(sx.empty());
  for (double v : sx) {
    EXPECT_GE(v, 0.0);
    EXPECT_LT(v, 2.5);
  }
  // More spheres cross the outer rings than the axis (the rings' area grows with r).
  double inner = 0, outer = 0;
  for (std::size_t b = 0; b < n.size(); ++b) (b < 2 ? inner : outer) += n[b];
  EXPECT_GT(outer, inner);
  const auto phi = f.read_double("/packing/phi");
  ASSERT_GE(phi.size(), 3u);
  double mean = 0;
  for (double v : phi) mean += v / phi.size();
  EXPECT_GT(mean, 0.15);  // spheres leaving at the base's level
  EXPECT_LT(mean, 0.6);
  const auto lag = f.read_double("/centreline/ay_lagrangian");
  EXPECT_FALSE(lag.empty());
}

// The study's Beverloo fit of an orifice series is the 5/2 law, and Beverloo's C
// comes from the runs' bulk packing, one value per seed (the drains of a shared
// pile all measure that pile). A tiny silo study (3 diameters, 2 seeds, shared
// piles) is run, its summaries are rewritten with W = 0.9 (D - 1.4)^(5/2) and
// the bulk packings 0.60 (seed 1) and 0.62 (seed 2), and analysed again.
TEST_F(SiloInput, TheStudyFitsBeverloosFiveHalvesLawAndC) {
  kdem_test::write_text(dir / "study.toml", R"([study]
name = "tiny-silo"
base = "scene.toml"
seeds = 2
share_settle = true
[scene.run]
dt = 4e-4
[scene.hopper]
orifice = "circle"
width = 9.0
depth = 9.0
height = 14.0
fill = 3000
base_spacing = 0.5
settle_ke = 1e-3
settle_max_time = 8.0
drain_max_time = 3.0
field_every = 0
[sweep.hopper]
opening = [4.0, 5.0, 6.0]
[output]
dir = "S"
)");
  ASSERT_EQ(kdem_test::kdem_in(dir, "study study.toml", 2, 900).exit_code, 0);
  for (const fs::path& rep : fs::directory_iterator(dir / "S" / "replicas")) {
    json j = kdem_test::read_json(rep / "summary.json");
    const double a = j["opening"].get<double>();
    j["flow_rate"] = 0.9 * std::pow(a - 1.4, 2.5);
    j["flow_rate_err"] = 0.01 * j["flow_rate"].get<double>();
    j["bulk_packing"] = rep.filename().string().find("seed1") != std::string::npos ? 0.60 : 0.62;
    std::ofstream(rep / "summary.json") << j.dump(2);
  }
  const auto r = kdem_test::kdem_in(dir, "study study.toml --analyse", 2, 300);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  kdem::h5::File h((dir / "S" / "study.h5").string(), kdem::h5::File::Mode::Read);
  EXPECT_EQ(h.attr_string("/series/0", "orifice"), "circle");
  EXPECT_EQ(h.attr_double("/series/0/beverloo", "exponent"), 2.5);
  EXPECT_NEAR(h.attr_double("/series/0/beverloo", "W0"), 0.9, 1e-6);
  EXPECT_NEAR(h.attr_double("/series/0/beverloo", "k"), 1.4, 1e-6);
  EXPECT_NEAR(h.attr_double("/series/0", "bulk_packing"), 0.61, 1e-12);
  EXPECT_NEAR(h.attr_double("/series/0", "bulk_packing_sem"), 0.01, 1e-12) << "two seeds, not six runs";
  const double g = 1.0, c = 0.9 * 3.14159265358979323846 / (6 * 0.61 * std::sqrt(g));
  EXPECT_NEAR(h.attr_double("/series/0/beverloo", "C"), c, 1e-6 * c);
  const std::string md = kdem_test::read_text(dir / "S" / "fits.md");
  EXPECT_NE(md.find("(D - k d)^(5/2), circular orifice"), std::string::npos) << md;
  EXPECT_EQ(md.find("(a - k d)^(3/2)"), std::string::npos) << "no slot series, no slot table";
}

}  // namespace
