#!/bin/bash
# tools/kdem_depth.py (docs/study.md, "From 2D to 3D"): on a made-up depth study
# (study.h5 replicas and exponents.csv as kdem study writes them), each depth's
# gammas and their differences in combined errors, the depth from which they
# agree, W per unit depth with the seeds' standard error, --plot, and bad input
# named with a non-zero exit.
# Usage: depth_check.sh SOURCE_DIR PYTHON
set -u
src=$1
python=$2
tool="$src/tools/kdem_depth.py"
"$python" -c "import h5py" 2>/dev/null || { echo "depth_check: no h5py: skipped"; exit 77; }
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
fail() { echo "depth_check: $*"; exit 1; }

"$python" - "$dir" <<'PY'
import h5py, os, sys
d = sys.argv[1]
def study(name, cols, csv_text):
    os.makedirs(os.path.join(d, name), exist_ok=True)
    with h5py.File(os.path.join(d, name, "study.h5"), "w") as f:
        for k, v in cols.items():
            f["replicas/" + k] = [float(x) for x in v]
    open(os.path.join(d, name, "exponents.csv"), "w").write(csv_text)
head = "mu_wall,gamma,gamma_err,n_openings,n_seeds,gamma_unweighted,gamma_unweighted_err,hopper.depth,hopper.fill\n"
# Depth 1.2: 1.66 against 1.12 (19 sigma); 3: 0.15 apart with 0.05 combined (3 sigma);
# 8: 0.03 apart with 0.05 (0.6 sigma). So the answer is 8 at 2 sigma, 3 at 4 sigma.
study("deep", {"axis_hopper.depth": [1.2, 1.2, 1.2, 8, 8, 8], "mu_wall": [0, 0, 0.9, 0, 0, 0.9],
               "opening": [10, 10, 10, 10, 10, 10], "seed": [1, 2, 1, 1, 2, 1],
               "flow_rate": [12.0, 13.2, 6.0, 80.0, 88.0, 70.0], "flow_rate_err": [0.3] * 6,
               "analysed": [1, 1, 1, 1, 1, 1]},
      head + "0.0,1.66,0.02,5,2,1.65,0.03,1.2,7700\n0.9,1.12,0.02,5,2,1.11,0.03,1.2,7700\n"
      "0.0,1.50,0.03,5,2,1.5,0.04,3,37000\n0.9,1.35,0.04,5,2,1.35,0.05,3,37000\n"
      "0.0,1.45,0.03,5,2,1.45,0.04,8,92000\n0.9,1.42,0.04,5,2,1.42,0.05,8,92000\n")
study("flat", {"mu_wall": [0], "opening": [10], "seed": [1], "flow_rate": [1.0], "analysed": [1]},
      "mu_wall,gamma,gamma_err,n_openings,n_seeds\n0.0,1.5,0.1,5,2\n")
PY

out=$("$python" "$tool" "$dir/deep") || fail "exit $?: $out"
grep -q '^| 1.2 | 1.660 ± 0.020 | 1.120 ± 0.020 | 0 vs 0.9: -0.540 ± 0.028 (19.1 sigma) |$' <<<"$out" ||
  fail "wrong row for depth 1.2: $out"
grep -q '^| 3 | 1.500 ± 0.030 | 1.350 ± 0.040 | 0 vs 0.9: -0.150 ± 0.050 (3.0 sigma) |$' <<<"$out" ||
  fail "wrong row for depth 3: $out"
grep -q 'From depth 8 on .* within 2 combined errors, and at 3 they do not: the friction dependence disappears between 3 and 8 d' \
  <<<"$out" || fail "wrong answer at 2 sigma: $out"
# W per unit depth: depth 1.2, mu_W 0: seeds 12 and 13.2 -> 10.5 +- 0.5; depth 8, mu_W 0: 10.5 +- 0.5;
# one seed at mu_W 0.9: no error.
grep -q '^| 1.2 | 0 | 10.500 ± 0.500 |$' <<<"$out" || fail "wrong W/depth at 1.2: $out"
grep -q '^| 8 | 0 | 10.500 ± 0.500 |$' <<<"$out" || fail "wrong W/depth at 8: $out"
grep -q '^| 8 | 0.9 | 8.750 |$' <<<"$out" || fail "wrong one-seed W/depth at 8: $out"
out4=$("$python" "$tool" --sigmas 4 "$dir/deep") || fail "--sigmas 4: exit $?"
grep -q 'disappears between 1.2 and 3 d' <<<"$out4" || fail "wrong answer at 4 sigma: $out4"
out30=$("$python" "$tool" --sigmas 30 "$dir/deep") || fail "--sigmas 30: exit $?"
grep -q 'At every swept depth (from 1.2)' <<<"$out30" || fail "wrong answer at 30 sigma: $out30"
out1=$("$python" "$tool" --sigmas 0.5 "$dir/deep") || fail "--sigmas 0.5: exit $?"
grep -q 'At no swept depth' <<<"$out1" || fail "wrong answer at 0.5 sigma: $out1"
if "$python" -c "import matplotlib" 2>/dev/null; then
  "$python" "$tool" --plot "$dir/depth.png" "$dir/deep" >/dev/null || fail "--plot failed"
  [ -s "$dir/depth.png" ] || fail "--plot wrote no figure"
fi
# A study without a depth axis, a missing study and a bad option are refused by name.
err=$("$python" "$tool" "$dir/flat" 2>&1) && fail "a study without hopper.depth was accepted"
grep -q 'no hopper.depth column' <<<"$err" || fail "unclear error for a study without depth: $err"
err=$("$python" "$tool" "$dir/none" 2>&1) && fail "a missing study was accepted"
grep -q 'exponents.csv' <<<"$err" || fail "unclear error for a missing study: $err"
err=$("$python" "$tool" --sigmas -1 "$dir/deep" 2>&1) && fail "--sigmas -1 was accepted"
grep -q 'positive number' <<<"$err" || fail "unclear error for --sigmas -1: $err"
echo "depth_check: all checks passed"
