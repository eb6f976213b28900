#!/usr/bin/env bash
# The libFuzzer targets of tests/fuzz/ (docs/reliability.md): configures and builds
# build-fuzz/ (clang, -DKDEM_FUZZ=ON: host readers only, AddressSanitizer and
# UBSan), then runs every target for SECONDS_PER_TARGET (default 60) on a scratch
# copy of its seed corpus (the checked-in corpus never grows), one at a time.
# A crash, leak, hang (-timeout=10), out-of-memory (-rss_limit_mb=2048) or
# sanitizer report fails the script; the input is left in build-fuzz/findings/.
#
#   bash scripts/fuzz.sh [SECONDS_PER_TARGET]
#
# Environment: KDEM_FUZZ_TARGETS (default: all six), KDEM_FUZZ_CXX (clang++-14).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
seconds=${1:-60}
[[ "$seconds" =~ ^[0-9]+$ ]] || { echo "scripts/fuzz.sh: SECONDS_PER_TARGET must be a whole number, got '$seconds'" >&2; exit 2; }
targets=(${KDEM_FUZZ_TARGETS:-fuzz_scene fuzz_study fuzz_data_file fuzz_run_h5 fuzz_sealed_h5 fuzz_lammps})
cxx=${KDEM_FUZZ_CXX:-clang++-14}
build="$root/build-fuzz"

cmake -S "$root" -B "$build" -DKDEM_FUZZ=ON -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_COMPILER="$cxx" \
  -DCMAKE_C_COMPILER="${cxx/clang++/clang}" >/dev/null
cmake --build "$build" -j "${KDEM_FUZZ_JOBS:-1}" --target "${targets[@]}" >/dev/null

mkdir -p "$build/findings"
export ASAN_OPTIONS=detect_leaks=1:abort_on_error=0 UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1
# Leaks inside Debian's HDF5 on malformed files are known and reported (tests/fuzz/lsan.supp).
export LSAN_OPTIONS=suppressions="$root/tests/fuzz/lsan.supp":print_suppressions=0
failed=0
printf '%-16s %5s %12s %8s %8s  %s\n' target secs executions cov ft result
for t in "${targets[@]}"; do
  work="$build/fuzz-run/$t"
  rm -rf "$work" && mkdir -p "$work/corpus"
  cp "$root/tests/fuzz/corpus/$t/"* "$work/corpus/"
  dict=(); [ -f "$root/tests/fuzz/$t.dict" ] && dict=(-dict="$root/tests/fuzz/$t.dict")
  status=0
  (cd "$work" && "$build/tests/fuzz/$t" -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 \
     -detect_leaks=1 -print_final_stats=1 -artifact_prefix="$build/findings/$t-" "${dict[@]}" corpus) \
    > "$work/log" 2>&1 || status=$?
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$work/log" | tail -n 1)
  last=$(grep -E '^#[0-9]+' "$work/log" | tail -n 1 || true)
  cov=$(sed -n 's/.* cov: \([0-9]*\).*/\1/p' <<<"$last")
  ft=$(sed -n 's/.* ft: \([0-9]*\).*/\1/p' <<<"$last")
  result=ok
  if [ "$status" -ne 0 ] || grep -qE 'ERROR: (AddressSanitizer|LeakSanitizer|libFuzzer)|runtime error:' "$work/log"; then
    result="FINDING (log: ${work#$root/}/log; input: build-fuzz/findings/$t-*)"
    failed=1
  fi
  printf '%-16s %5s %12s %8s %8s  %s\n' "$t" "$seconds" "${execs:-?}" "${cov:-?}" "${ft:-?}" "$result"
  [ "$result" = ok ] || grep -m 1 -A 12 -E 'ERROR:|runtime error:|kdem fuzz:' "$work/log" | sed 's/^/    /'
done
exit "$failed"
