#!/bin/bash
# tools/kdem_refit_points.py (docs/study-fits.md "Errors with few seeds"): the
# power law refitted from a fits.md points table, older (W as mean ± sem) and
# newer (W ± pooled error, then the sem), with a point whose two seeds agree
# exactly; and bad input named with a non-zero exit.
# Usage: refit_points_check.sh SOURCE_DIR PYTHON
set -u
src=$1
python=$2
tool="$src/tools/kdem_refit_points.py"
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
fail() { echo "refit_points_check: $*"; exit 1; }
"$python" -c "import numpy" 2>/dev/null || { echo "refit_points_check: no numpy (python3-numpy), skipped"; exit 77; }

# W = 2 (a - 1)^1.5 exactly at a = 2, 3, 5; seed errors of 2% of W, 0 at a = 3.
# By hand: ln(a - 1) = 0, ln 2, ln 4; r^2 = (2 (0.02^2) 2 1) / 3 (sum of n (n-1) (sem/W)^2
# over dof 3) = 0.0005333, sigma of ln W = r / sqrt 2 = 0.01633 at every point;
# gamma's error = sigma / sqrt(Sxx), Sxx = sum (x - mean x)^2 = 0.96091 -> 0.016660.
cat > "$dir/older.md" <<'MD'
# Study made-up

## Flow rate per sweep point (mean ± standard error over seeds)

| point | a | seeds | W (spheres/tau) | packing fraction |
|---|---|---|---|---|
| mu_wall=0.0, opening=2.0 | 2 | 2 | 2 ± 0.04 | 0.3 ± 0.001 |
| mu_wall=0.0, opening=3.0 | 3 | 2 | 5.656854249492381 ± 0 | 0.3 ± 0.001 |
| mu_wall=0.0, opening=5.0 | 5 | 2 | 16 ± 0.32 | 0.3 ± 0.001 |

## Power law W = C (a - d)^gamma
MD
out=$("$python" "$tool" "$dir/older.md") || fail "exit $?: $out"
row=$(grep '^| mu_wall=0.0 |' <<<"$out") || fail "no series row: $out"
# A zero sem cannot weigh: no sem-weighted fit; pooled and unweighted recover 1.5.
# r = sqrt(0.0005333) = 0.02309; the unweighted fit's residuals are rounding only.
grep -Eq '^\| mu_wall=0\.0 \| 3 \| 2 \| - \| 1\.5000 ± 0\.017 \([^)]*\) \| 0\.02309 \| 1\.5000 ± [0-9.]+e-1[0-9] \|$' <<<"$row" ||
  fail "wrong refit (want no sem fit, pooled 1.5000 ± 0.017, r 0.02309, unweighted 1.5000): $row"
# The newer table: the sem is its own column (W's ± is the pooled error, not used).
sed -e 's/| W (spheres\/tau) | packing fraction |/| W (spheres\/tau) | W: sem over seeds | packing fraction | phi: sem over seeds |/' \
    -e 's/| 2 ± 0.04 |/| 2 ± 9 | 0.04 |/' -e 's/| 5.656854249492381 ± 0 |/| 5.656854249492381 ± 9 | 0 |/' \
    -e 's/| 16 ± 0.32 |/| 16 ± 9 | 0.32 |/' "$dir/older.md" > "$dir/newer.md"
out2=$("$python" "$tool" "$dir/newer.md") || fail "exit $?: $out2"
[ "$(grep '^| mu_wall' <<<"$out2")" = "$row" ] || fail "the newer table gives another row: $out2 against $row"
printf '# no table\n' > "$dir/none.md"
if err=$("$python" "$tool" "$dir/none.md" 2>&1); then fail "a fits.md without the table passed: $err"; fi
grep -q "has no 'Flow rate per sweep point' table" <<<"$err" || fail "unclear error: $err"
if err=$("$python" "$tool" "$dir/missing.md" 2>&1); then fail "a missing file passed"; fi
grep -q "missing.md" <<<"$err" || fail "the missing file is not named: $err"
echo "refit_points_check: ok"
