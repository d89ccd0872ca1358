#!/usr/bin/env bash
# Runs each fuzz target for SECONDS from a scratch copy of its seed corpus (tests/fuzz/corpus/<target>/,
# never written), with its input size, time and memory limits, JOBS targets at a time (each fuzzer is
# one process on one core); fails when any finds a crash, a leak, a timeout or a memory blow-up;
# prints each target's executions and coverage.
# Usage: tests/fuzz/run.sh [--jobs JOBS] BUILD_DIR SECONDS [TARGET...]
#   BUILD_DIR: where the fuzz executables are; no TARGET: every fuzz_* program there.
set -euo pipefail
src="$(cd "$(dirname "$0")" && pwd)"
jobs=1
if [ "${1:-}" = "--jobs" ]; then
  jobs="$2"
  shift 2
fi
bin="$(cd "$1" && pwd)" seconds="$2" # absolute: each target runs in its own folder
shift 2
if [ $# -eq 0 ]; then
  mapfile -t targets < <(find "$bin" -maxdepth 1 -type f -name 'fuzz_*' -perm -u+x -printf '%f\n' | sort)
  if [ ${#targets[@]} -eq 0 ]; then
    echo "run.sh: no fuzz_* program in $bin (build the fuzz targets first)" >&2
    exit 1
  fi
  set -- "${targets[@]}"
fi
work="$bin/fuzz-work"
rm -rf "$work"
mkdir -p "$work"

# -max_len: the largest input worth trying (the HTTP one passes the 16 KiB header limit, the JSON
# one nests 100 000 deep);
# -timeout: seconds one input may take; -rss_limit_mb: the memory one may take.
limits() {
  case "$1" in
    fuzz_stream_decoder) echo "-max_len=4096 -timeout=10 -rss_limit_mb=1024" ;;
    fuzz_modbus_request) echo "-max_len=1024 -timeout=10 -rss_limit_mb=1024" ;;
    fuzz_http_request) echo "-max_len=20480 -timeout=20 -rss_limit_mb=2048" ;;
    fuzz_settings_json) echo "-max_len=8192 -timeout=10 -rss_limit_mb=1024" ;;
    fuzz_image_decode) echo "-max_len=65536 -timeout=20 -rss_limit_mb=2048" ;;
    fuzz_bounded_json) echo "-max_len=131072 -timeout=10 -rss_limit_mb=1024" ;;
    fuzz_sparkplug_ncmd) echo "-max_len=66000 -timeout=10 -rss_limit_mb=1024" ;; # past the 64 KiB limit
    fuzz_fleet_registry) echo "-max_len=65536 -timeout=10 -rss_limit_mb=1024" ;;
    *) echo "-max_len=4096 -timeout=10 -rss_limit_mb=1024" ;;
  esac
}

# The HTTP, settings and fleet registry targets write a store per input: in memory when /dev/shm is there.
if [ -d /dev/shm ] && [ -w /dev/shm ]; then export TMPDIR=/dev/shm; fi
export ASAN_OPTIONS="detect_leaks=1:allocator_may_return_null=1:${ASAN_OPTIONS:-}"
export LSAN_OPTIONS="suppressions=$src/../lsan.supp:print_suppressions=0"
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1"
# One target: its log, its table row and its exit code in $work/$t/.
run_one() {
  local t="$1"
  mkdir -p "$work/$t/corpus"
  if [ -d "$src/corpus/$t" ]; then cp -r "$src/corpus/$t/." "$work/$t/corpus/"; fi
  local seeds log rc=0
  seeds=$(find "$work/$t/corpus" -type f | wc -l)
  log="$work/$t/log"
  echo "== $t: ${seconds} s from $seeds seeds ($(limits "$t"))"
  # shellcheck disable=SC2046
  (cd "$work/$t" && "$bin/$t" $(limits "$t") -max_total_time="$seconds" -print_final_stats=1 \
      -artifact_prefix="$work/$t/" corpus) >"$log" 2>&1 || rc=$?
  local execs rss last cov ft corp result=ok
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
  rss=$(sed -n 's/^stat::peak_rss_mb: *//p' "$log" | tail -1)
  last=$(grep -E '^#[0-9]+' "$log" | tail -1 || true)
  cov=$(sed -n 's/.* cov: \([0-9]*\).*/\1/p' <<<"$last")
  ft=$(sed -n 's/.* ft: \([0-9]*\).*/\1/p' <<<"$last")
  corp=$(sed -n 's/.* corp: \([0-9]*\).*/\1/p' <<<"$last")
  if [ "$rc" -ne 0 ]; then result="FAILED (exit $rc)"; fi
  printf '%-22s %10s %8s %8s %8s %9s  %s\n' "$t" "${execs:-?}" "${cov:-?}" "${ft:-?}" "${corp:-?}" "${rss:-?}" \
    "$result" >"$work/$t/row"
  echo "$rc" >"$work/$t/rc"
}

running=0
for t in "$@"; do
  if [ "$running" -ge "$jobs" ]; then
    wait -n || true
    running=$((running - 1))
  fi
  run_one "$t" &
  running=$((running + 1))
done
wait || true

failed=0
for t in "$@"; do
  rc=$(cat "$work/$t/rc" 2>/dev/null || echo "?")
  if [ "$rc" != 0 ]; then
    failed=1
    echo "-- $t failed (exit $rc); the end of its log ($work/$t/log):"
    tail -60 "$work/$t/log" 2>/dev/null || true
    ls "$work/$t"/crash-* "$work/$t"/leak-* "$work/$t"/timeout-* "$work/$t"/oom-* 2>/dev/null || true
  fi
done
echo
printf '%-22s %10s %8s %8s %8s %9s  %s\n' target execs cov ft corpus "rss (MB)" result
for t in "$@"; do cat "$work/$t/row" 2>/dev/null || printf '%-22s  (no result)\n' "$t"; done
exit $failed
