#!/usr/bin/env bash
# Runs every fuzz target (or those named) one after another, each for a bounded number of
# executions, and prints per target: executions, wall time, exec/s, corpus size.
#
#   fuzz/run.sh [-r RUNS] [-t SECONDS] [target...]
#
# -r RUNS     executions per target (default 10000000); -t SECONDS caps each run's wall time
#             instead (libFuzzer's -max_total_time; default none). Needs a nightly toolchain
#             and cargo-fuzz (`cargo +nightly install cargo-fuzz`); without them it says so and
#             exits 0, so CI (stable only) never depends on it. One fuzz process at a time:
#             it runs under `nice -n 10` so that builds and tests beside it keep their cores.
#
# The working corpus is fuzz/work/<target> (git-ignored), seeded from fuzz/corpus/<target> and
# fuzz/reproducers/<target>; a finding lands in fuzz/artifacts/<target>/ (docs/fuzzing.md says
# what to do with it). Logs go to fuzz/work/<target>.log.
set -euo pipefail
cd "$(dirname "$0")"

runs=10000000
max_time=0
while getopts "r:t:" opt; do
  case "$opt" in
    r) runs="$OPTARG" ;;
    t) max_time="$OPTARG" ;;
    *) echo "usage: $0 [-r RUNS] [-t SECONDS] [target...]" >&2; exit 2 ;;
  esac
done
shift $((OPTIND - 1))

if ! cargo +nightly --version >/dev/null 2>&1 || ! cargo +nightly fuzz --version >/dev/null 2>&1; then
  echo "fuzz/run.sh: needs nightly and cargo-fuzz (cargo +nightly install cargo-fuzz); skipping" >&2
  exit 0
fi

targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
  mapfile -t targets < <(cargo +nightly fuzz list)
fi

# Release build with debug assertions (overflow checks); no sanitizer: robocap's parsers are
# safe Rust, so ASan would only halve the executions per second.
build_flags=(-a -s none)
nice -n 10 cargo +nightly fuzz build "${build_flags[@]}"

# wall_s includes the (incremental) build of the run; fuzz_s and exec/s are libFuzzer's own.
printf '%-16s %12s %8s %8s %9s %8s  %s\n' target executions wall_s fuzz_s exec/s corpus date
status=0
for t in "${targets[@]}"; do
  mkdir -p "work/$t" "corpus/$t"
  seeds=("work/$t" "corpus/$t")
  [ -d "reproducers/$t" ] && seeds+=("reproducers/$t")
  log="work/$t.log"
  # Inputs no longer than the structure they exercise (a stream decoder's state fits in 64
  # bytes, a Modbus frame in 256): short inputs run many times faster for the same coverage.
  case "$t" in
    modbus | teensy_grid) max_len=512 ;;
    teensy_binary | teensy_text | scale_lines | xarm_report) max_len=1024 ;;
    xarm_command) max_len=2048 ;;
    robocap_toml | rig_config | owe_calibration) max_len=4096 ;;
    *) max_len=16384 ;;
  esac
  start=$(date +%s.%N)
  if ! nice -n 10 cargo +nightly fuzz run "${build_flags[@]}" "$t" "${seeds[@]}" -- \
      -runs="$runs" -max_total_time="$max_time" -timeout=10 -rss_limit_mb=2048 \
      -max_len="$max_len" -print_final_stats=1 >"$log" 2>&1; then
    echo "$t: FAILED (see fuzz/$log and fuzz/artifacts/$t/)" >&2
    status=1
  fi
  end=$(date +%s.%N)
  execs=$(grep -ao 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' || echo 0)
  rate=$(grep -ao 'stat::average_exec_per_sec: *[0-9]*' "$log" | grep -o '[0-9]*$' || echo 0)
  fuzz_s=$(grep -ao 'Done [0-9]* runs in [0-9]* second' "$log" | grep -o 'in [0-9]*' | grep -o '[0-9]*' || echo -)
  wall=$(echo "$end - $start" | bc)
  files=$(find "work/$t" -type f | wc -l)
  printf '%-16s %12s %8.0f %8s %9s %8s  %s\n' "$t" "$execs" "$wall" "$fuzz_s" "$rate" "$files" \
    "$(date -u +%F)"
done
exit "$status"
