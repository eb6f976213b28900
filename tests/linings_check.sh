#!/bin/bash
# tools/kdem_linings.py (docs/study.md, "Hybrid linings"): the table of linings,
# each hybrid's distance from the uniform linings of its band and of its bulk in
# combined standard errors, the verdict either way, --openings, --plot, and bad
# input named with a non-zero exit.
# Usage: linings_check.sh SOURCE_DIR PYTHON
set -u
src=$1
python=$2
tool="$src/tools/kdem_linings.py"
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
fail() { echo "linings_check: $*"; exit 1; }

cat > "$dir/uniform.csv" <<'CSV'
mu_wall,gamma,gamma_err,n_openings,n_seeds
0.3,1.46,0.015,5,2
0.6,1.20,0.018,5,2
0.6,1.30,0.02,3,1
CSV
# One hybrid near its band's uniform gamma, one near its bulk's.
cat > "$dir/hybrid.csv" <<'CSV'
mu_wall,gamma,gamma_err,n_openings,n_seeds,hopper.band_mu
0.3,1.177,0.006,5,2,0.6
0.3,1.43,0.004,5,2,0.6
CSV
out=$("$python" "$tool" --openings 5 "$dir/uniform.csv" "$dir/hybrid.csv") || fail "exit $?: $out"
grep -q '^| 0.3 | 0.3 | 1.460 ± 0.015 | 5 | 2 |' <<<"$out" || fail "no uniform 0.3 row: $out"
grep -q '| 1.300 ±' <<<"$out" && fail "--openings 5 kept a 3-opening row: $out"
# |1.177 - 1.20| / hypot(0.006, 0.018) = 1.21; |1.177 - 1.46| / hypot(0.006, 0.015) = 17.5;
# |1.43 - 1.20| / hypot(0.004, 0.018) = 12.5; |1.43 - 1.46| / hypot(0.004, 0.015) = 1.93
grep -q 'gamma 1.177 +- 0.006 is 1.2 sigma from the uniform 0.6 (the band.s) and 17.5 sigma from the uniform 0.3 (the bulk.s): closer to the opening.s friction' <<<"$out" ||
  fail "wrong verdict for the band-like hybrid: $out"
grep -q 'gamma 1.430 +- 0.004 is 12.5 sigma from the uniform 0.6 (the band.s) and 1.9 sigma from the uniform 0.3 (the bulk.s): closer to the bulk.s friction' <<<"$out" ||
  fail "wrong verdict for the bulk-like hybrid: $out"
if "$python" -c "import matplotlib" 2>/dev/null; then
  "$python" "$tool" --plot "$dir/linings.png" "$dir/uniform.csv" "$dir/hybrid.csv" >/dev/null || fail "--plot failed"
  [ -s "$dir/linings.png" ] || fail "--plot wrote no figure"
fi
printf 'mu_wall,gamma\n0.3,1.4\n' > "$dir/bad.csv"
err=$("$python" "$tool" "$dir/bad.csv" 2>&1) && fail "a file without gamma_err was read"
grep -q "bad.csv" <<<"$err" || fail "the error does not name the file: $err"
err=$("$python" "$tool" --openings five "$dir/uniform.csv" 2>&1) && fail "--openings five was read"
grep -q "whole number" <<<"$err" || fail "no clear error for --openings five: $err"
echo "linings_check: ok"
