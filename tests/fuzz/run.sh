#!/usr/bin/env bash
# Runs each fuzz target for SECONDS from a scratch copy of its seed corpus (tests/fuzz/corpus/<target>/,
# never written), with its input size, time and memory limits; fails when any finds a crash, a leak,
# a timeout or a memory blow-up; prints each target's executions and coverage.
# Usage: tests/fuzz/run.sh BUILD_DIR SECONDS TARGET...   (BUILD_DIR: where the fuzz executables are)
set -euo pipefail
src="$(cd "$(dirname "$0")" && pwd)"
bin="$1" seconds="$2"
shift 2
work="$bin/fuzz-work"
rm -rf "$work"
mkdir -p "$work"

# -max_len: the largest input worth trying (the HTTP one passes the 16 KiB header limit);
# -timeout: seconds one input may take; -rss_limit_mb: the memory one may take.
limits() {
  case "$1" in
    fuzz_stream_decoder) echo "-max_len=4096 -timeout=10 -rss_limit_mb=1024" ;;
    fuzz_modbus_request) echo "-max_len=1024 -timeout=10 -rss_limit_mb=1024" ;;
    fuzz_http_request) echo "-max_len=20480 -timeout=20 -rss_limit_mb=2048" ;;
    fuzz_settings_json) echo "-max_len=8192 -timeout=10 -rss_limit_mb=1024" ;;
    fuzz_image_decode) echo "-max_len=65536 -timeout=20 -rss_limit_mb=2048" ;;
    *) echo "-max_len=4096 -timeout=10 -rss_limit_mb=1024" ;;
  esac
}

# The HTTP and settings targets make a store per input: in memory when /dev/shm is there.
if [ -d /dev/shm ] && [ -w /dev/shm ]; then export TMPDIR=/dev/shm; fi
export ASAN_OPTIONS="detect_leaks=1:allocator_may_return_null=1:${ASAN_OPTIONS:-}"
export LSAN_OPTIONS="suppressions=$src/../lsan.supp:print_suppressions=0"
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1"
failed=0
rows=()
for t in "$@"; do
  mkdir -p "$work/$t/corpus"
  if [ -d "$src/corpus/$t" ]; then cp -r "$src/corpus/$t/." "$work/$t/corpus/"; fi
  seeds=$(find "$work/$t/corpus" -type f | wc -l)
  log="$work/$t/log"
  echo "== $t: ${seconds} s from $seeds seeds ($(limits "$t"))"
  rc=0
  # shellcheck disable=SC2046
  (cd "$work/$t" && "$bin/$t" $(limits "$t") -max_total_time="$seconds" -print_final_stats=1 \
      -artifact_prefix="$work/$t/" corpus) >"$log" 2>&1 || rc=$?
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
  rss=$(sed -n 's/^stat::peak_rss_mb: *//p' "$log" | tail -1)
  last=$(grep -E '^#[0-9]+' "$log" | tail -1 || true)
  cov=$(sed -n 's/.* cov: \([0-9]*\).*/\1/p' <<<"$last")
  ft=$(sed -n 's/.* ft: \([0-9]*\).*/\1/p' <<<"$last")
  corp=$(sed -n 's/.* corp: \([0-9]*\).*/\1/p' <<<"$last")
  result=ok
  if [ "$rc" -ne 0 ]; then
    result="FAILED (exit $rc)"
    failed=1
    echo "-- $t failed; the end of its log ($log):"
    tail -60 "$log"
    ls "$work/$t"/crash-* "$work/$t"/leak-* "$work/$t"/timeout-* "$work/$t"/oom-* 2>/dev/null || true
  fi
  rows+=("$(printf '%-22s %10s %8s %8s %8s %9s  %s' "$t" "${execs:-?}" "${cov:-?}" "${ft:-?}" "${corp:-?}" "${rss:-?}" "$result")")
done
echo
printf '%-22s %10s %8s %8s %8s %9s  %s\n' target execs cov ft corpus "rss (MB)" result
printf '%s\n' "${rows[@]}"
exit $failed
