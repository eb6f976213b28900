#!/bin/bash
# tools/kdem_band_height.py (docs/study.md, "The open questions"): on two made-up
# studies (a band-height sweep and its uniform linings, as kdem study writes
# study.h5 and exponents.csv), the fraction f of the band's effect per opening
# with its propagated error, the gammas beside the uniform ones, the band
# friction read from replica.json, --plot, and bad input named with a non-zero exit.
# Usage: band_height_check.sh SOURCE_DIR PYTHON
set -u
src=$1
python=$2
tool="$src/tools/kdem_band_height.py"
"$python" -c "import h5py" 2>/dev/null || { echo "band_height_check: no h5py: skipped"; exit 77; }
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
fail() { echo "band_height_check: $*"; exit 1; }

"$python" - "$dir" <<'PY'
import h5py, json, os, sys
d = sys.argv[1]
def study(name, cols, csv_text):
    os.makedirs(os.path.join(d, name), exist_ok=True)
    with h5py.File(os.path.join(d, name, "study.h5"), "w") as f:
        for k, v in cols.items():
            f["replicas/" + k] = [float(x) for x in v]
    open(os.path.join(d, name, "exponents.csv"), "w").write(csv_text)
# Uniform 0.3 and 0.6 at openings 6 and 22, seed 1.
study("uniform", {"mu_wall": [0.3, 0.3, 0.6, 0.6], "opening": [6, 22, 6, 22], "seed": [1, 1, 1, 1],
                  "flow_rate": [8.0, 60.0, 5.0, 40.0], "flow_rate_err": [0.3, 0.4, 0.4, 0.3],
                  "analysed": [1, 1, 1, 1]},
      "mu_wall,gamma,gamma_err,n_openings,n_seeds\n0.3,1.42,0.01,2,1\n0.6,1.20,0.02,2,1\n")
# The band (0.6 below the height, 0.3 above) at heights 6 and 44; one run not analysed.
study("band", {"mu_wall": [0.3] * 5, "axis_hopper.band_height": [6, 6, 44, 44, 44],
               "opening": [6, 22, 6, 22, 14], "seed": [1] * 5,
               "flow_rate": [6.5, 50.0, 5.0, 41.0, 99.0], "flow_rate_err": [0.2, 0.5, 0.2, 0.5, 1.0],
               "analysed": [1, 1, 1, 1, 0]},
      "mu_wall,gamma,gamma_err,n_openings,n_seeds,hopper.band_height\n0.3,1.30,0.03,2,1,6\n0.3,1.21,0.02,2,1,44\n")
os.makedirs(os.path.join(d, "band", "replicas", "r1"))
json.dump({"overrides": ["hopper.mu_wall=0.3", "hopper.band_mu=0.6"]},
          open(os.path.join(d, "band", "replicas", "r1", "replica.json"), "w"))
PY

out=$("$python" "$tool" "$dir/band" "$dir/uniform") || fail "exit $?: $out"
# Height 6, a = 6: f = (6.5 - 8) / (5 - 8) = 0.5, error sqrt(0.2^2 + 0.5^2 0.3^2 + 0.5^2 0.4^2) / 3 = 0.1093.
grep -q '^| 6 | 6.50 ± 0.20, f = 0.50 ± 0.11 | 50.00 ± 0.50, f = 0.50 ± 0.03 | 1.300 ± 0.030 (2 openings, 1 seed(s)) |$' \
  <<<"$out" || fail "wrong row for height 6: $out"
# Height 44: a = 6, f = 1 +- sqrt(0.2^2 + 0.4^2) / 3 = 0.149; a = 22, f = (41 - 60) / (40 - 60)
# = 0.95. The unanalysed a = 14 run is left out.
grep -q '^| 44 | 5.00 ± 0.20, f = 1.00 ± 0.15 | 41.00 ± 0.50, f = 0.95 ± 0.03 | 1.210 ± 0.020' <<<"$out" ||
  fail "wrong row for height 44: $out"
grep -q '^| 0 (uniform 0.3) | 8.00 ± 0.30, f = 0 | 60.00 ± 0.40, f = 0 | 1.420 ± 0.010' <<<"$out" ||
  fail "wrong row for the uniform bulk lining: $out"
grep -q '^| top (uniform 0.6) | 5.00 ± 0.40, f = 1 | 40.00 ± 0.30, f = 1 | 1.200 ± 0.020' <<<"$out" || fail "wrong row for the uniform band lining: $out"
grep -q 'a = 14' <<<"$out" && fail "an unanalysed replica was tabulated: $out"
if "$python" -c "import matplotlib" 2>/dev/null; then
  "$python" "$tool" --plot "$dir/band.png" "$dir/band" "$dir/uniform" >/dev/null || fail "--plot failed"
  [ -s "$dir/band.png" ] || fail "--plot wrote no figure"
fi
# A uniform study without the band's friction, a study that sweeps no band height,
# and a missing band friction are refused, each naming what is wrong.
err=$("$python" "$tool" --band 0.9 "$dir/band" "$dir/uniform" 2>&1) && fail "a missing uniform lining was accepted"
grep -q 'no uniform mu_wall 0.3 and 0.9 run' <<<"$err" || fail "unclear error for a missing lining: $err"
err=$("$python" "$tool" "$dir/uniform" "$dir/uniform" 2>&1) && fail "a study without band heights was accepted"
grep -q 'uniform: no hopper.band_mu\|sweeps no hopper.band_height' <<<"$err" || fail "unclear error: $err"
cp "$dir/band/exponents.csv" "$dir/exponents.csv.kept"
echo "0.6,1.1,0.02,2,1,44" >> "$dir/band/exponents.csv"
err=$("$python" "$tool" "$dir/band" "$dir/uniform" 2>&1) && fail "two series at one band height were accepted"
grep -q 'more than one series at hopper.band_height = 44' <<<"$err" || fail "unclear error for two series: $err"
mv "$dir/exponents.csv.kept" "$dir/band/exponents.csv"
rm -r "$dir/band/replicas"
err=$("$python" "$tool" "$dir/band" "$dir/uniform" 2>&1) && fail "a band study without band_mu was accepted"
grep -q 'give it with --band' <<<"$err" || fail "unclear error for a missing band friction: $err"
err=$("$python" "$tool" --band x "$dir/band" "$dir/uniform" 2>&1) && fail "--band x was accepted"
grep -q 'a number' <<<"$err" || fail "unclear error for --band x: $err"
echo "band_height_check: ok"
