#!/usr/bin/env bash
# Fuzzes every parser that takes outside bytes: builds the libFuzzer targets of tests/fuzz with
# clang, ASan and UBSan into build-fuzz, then runs each for SECONDS (default 20) from its checked-in
# seed corpus (tests/fuzz/corpus/TARGET, with the dictionary tests/fuzz/TARGET.dict where there is
# one). Prints one line per target:
#   fuzz TARGET: RUNS runs, FINDINGS findings (EXECS/s, coverage EDGES edges)
# and exits 1 on any finding. A finding's input is kept in build-fuzz/findings/TARGET/; replay it
# with build-fuzz/tests/fuzz_TARGET FILE. New inputs found along the way go to
# build-fuzz/corpus/TARGET (not to the checked-in seeds).
set -euo pipefail
seconds=${1:-20}
case $seconds in '' | *[!0-9]*) echo "usage: scripts/fuzz.sh [SECONDS] [TARGET...]" >&2; exit 2 ;; esac
cd "$(dirname "$0")/.."
# Without TARGETs, every target but mat: libmatio's memory grows by about 140 KB a run in
# process (2.5 GB after 18 000 runs, past libFuzzer's 2 GB), which the server never sees (it
# reads MAT files in a short-lived, size-limited child). Run it by name: scripts/fuzz.sh 60 mat.
targets=(http_head dataset job_spec ids model study)
if [ $# -gt 1 ]; then
  shift
  targets=("$@")
  for t in "${targets[@]}"; do
    [ -f "tests/fuzz/fuzz_$t.cpp" ] || { echo "scripts/fuzz.sh: no target '$t' (tests/fuzz/fuzz_$t.cpp)" >&2; exit 2; }
  done
fi
cmake -S . -B build-fuzz -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_COMPILER=clang++ \
  -DCMAKE_C_COMPILER=clang \
  -DJOINTLAB_FUZZ=ON >/dev/null
cmake --build build-fuzz -j "$(nproc 2>/dev/null || echo 2)" --target fuzz_targets >/dev/null
status=0
for t in "${targets[@]}"; do
  work=build-fuzz/corpus/$t
  out=build-fuzz/findings/$t
  log=build-fuzz/fuzz-$t.log
  mkdir -p "$work" "$out"
  rm -f "$out"/*
  dict=()
  if [ -f "tests/fuzz/$t.dict" ]; then dict=("-dict=tests/fuzz/$t.dict"); fi
  set +e
  ASAN_OPTIONS=detect_leaks=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
    "build-fuzz/tests/fuzz_$t" -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 \
    -max_len=65536 -print_final_stats=1 -artifact_prefix="$out/" "${dict[@]}" \
    "$work" "tests/fuzz/corpus/$t" >"$log" 2>&1
  rc=$?
  set -e
  runs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
  speed=$(sed -n 's/^stat::average_exec_per_sec: *//p' "$log" | tail -1)
  edges=$(grep -o 'cov: [0-9]*' "$log" | tail -1 | cut -d' ' -f2)
  findings=$(find "$out" -type f | wc -l)
  if [ "$rc" -ne 0 ] && [ "$findings" -eq 0 ]; then findings=1; fi  # it stopped without saving
  echo "fuzz $t: ${runs:-0} runs, $findings findings (${speed:-0}/s, coverage ${edges:-0} edges)"
  if [ "$findings" -ne 0 ]; then
    status=1
    grep -m 5 -E 'ERROR|runtime error|SUMMARY' "$log" | sed 's/^/  /' || true
    echo "  inputs: $out (log: $log)"
  fi
done
exit "$status"
