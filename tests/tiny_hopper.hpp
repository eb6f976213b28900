// The tiny quasi-2D hopper scene shared by the hopper and stress tests (see the
// comment at its use in tests/test_hopper.cpp) and the study fuzzer's base scene
// (tests/fuzz/fuzz_study.cpp), and the small study of it that tests/test_study.cpp
// and scripts/compare-backends.sh run (the script reads both raw strings from this
// file).
#pragma once

namespace kdem_test {

inline const char* const kTinyHopperScene = R"(# tiny quasi-2D hopper for the tests
[run]
dt = 1e-4
seed = 7
thermo_every = 1000000

[hopper]
width = 14.0
height = 16.0
depth = 1.2
opening = 5.0
fill = 400
mu_wall = 0.3
mu_side = 0.3
settle_ke = 1e-9
settle_max_time = 4.0
clog_time = 5.0
drain_max_time = 10.0
sample_every = 500
packing_every = 1000
field_every = 50
field_cell = 1.0
field_height = 12.0

[contact]
kn = 2.0e5
gamma_n = 50.0
gamma_t = 0.0
mu = 0.86

[output]
dir = "out"
)";

// Six replicas (3 openings x 2 wall frictions, 1 seed) of the tiny hopper,
// written beside it as base.toml.
inline const char* const kTinyStudy = R"([study]
name = "tiny"
base = "base.toml"
seeds = 1
[scene.hopper]
fill = 380
settle_max_time = 3.0
clog_time = 4.0
drain_max_time = 6.0
field_every = 100
[sweep.hopper]
opening = [4.0, 5.0, 6.5]
mu_wall = [0.0, 0.9]
[output]
dir = "S"
)";

}  // namespace kdem_test
