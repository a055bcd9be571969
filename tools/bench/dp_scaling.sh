#!/usr/bin/env bash
# Scaling of the data-parallel student on this machine's CPUs (issue 12, the bench's CPU part;
# the GPU rows need a machine with several GPUs). Stage 2 of the demo configuration (mode colon3r:
# 3 source + 1 target microbatch, teacher, reliability, gate) for a few updates, as
#   1 rank x T threads for T = 1 .. CORES, and RANKS Gloo ranks x 1 thread
# from the demo's Theta_0, and prints updates/s, the speed-up and efficiency against 1 rank x 1
# thread (linear = the cores used), and where a rank's time went: the all-reduces (including the
# wait for the slowest rank: rank 0 carries the target microbatch) and the rest (compute).
# Builds nothing; needs runs/demo/checkpoints/theta0.safetensors (bash tools/demo.sh).
#
#   tools/bench/dp_scaling.sh [UPDATES (default 12)] [RANKS (default: the cores, at least 2)]
#   COLON3R_BUILD_DIR (build), COLON3R_BENCH_DIR (/tmp/colon3r-dp-bench: run folders, logs)
set -euo pipefail
cd "$(dirname "$0")/../.."
UPDATES=${1:-12}
CORES=$(nproc)
RANKS=${2:-$(( CORES > 2 ? CORES : 2 ))}
BIN=${COLON3R_BUILD_DIR:-build}/bin/colon3r
W=${COLON3R_BENCH_DIR:-/tmp/colon3r-dp-bench}
INIT=runs/demo/checkpoints/theta0.safetensors
[ -x "$BIN" ] || { echo "dp_scaling: $BIN missing (build first)" >&2; exit 1; }
[ -f "$INIT" ] || { echo "dp_scaling: $INIT missing (run bash tools/demo.sh first)" >&2; exit 1; }
rm -rf "$W" && mkdir -p "$W"

# configs/demo.pbtxt with UPDATES updates, its own run folder, T threads and R ranks.
config() {  # name threads ranks port
  sed -e "s|^  updates: 60|  updates: $UPDATES|" \
      -e "s|^run { dir: \"runs/demo\"|run { dir: \"$W/$1\" threads: $2|" \
      -e "s|^  mode: \"lockstep\"|  mode: \"lockstep\"\n  data_parallel { ranks: $3 store: \"127.0.0.1:$4\" timeout_s: 300 }|" \
      configs/demo.pbtxt > "$W/$1.pbtxt"
  grep -q "updates: $UPDATES" "$W/$1.pbtxt" && grep -q "threads: $2" "$W/$1.pbtxt" ||
    { echo "dp_scaling: configs/demo.pbtxt changed shape; update this script" >&2; exit 1; }
}
port() { python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'; }
field() { sed -n "s/.*$2 .* $3=\([0-9.]*\).*/\1/p" "$1" | tail -1; }  # log line field

rows=()
base=""
run_case() {  # name threads ranks
  local name=$1 threads=$2 ranks=$3 p
  p=$(port)
  config "$name" "$threads" "$ranks" "$p"
  local pids=()
  for ((r = 0; r < ranks; ++r)); do
    "$BIN" adapt --config "$W/$name.pbtxt" --init "$INIT" --fresh --rank "$r" \
      > "$W/$name.rank$r.log" 2>&1 &
    pids+=($!)
  done
  for pid in "${pids[@]}"; do wait "$pid" || { echo "dp_scaling: $name failed, see $W/$name.rank*.log" >&2; exit 1; }; done
  local secs ar rate
  secs=$(field "$W/$name.rank0.log" "adapt done" seconds)
  ar="-"
  if [ "$ranks" -gt 1 ]; then
    ar=""
    for ((r = 0; r < ranks; ++r)); do
      ar+="$(awk -v a="$(field "$W/$name.rank$r.log" "data_parallel done" all_reduce_seconds)" \
        -v s="$(field "$W/$name.rank$r.log" "data_parallel done" seconds)" 'BEGIN { printf "%.0f%%", 100 * a / s }')"
      [ $r -lt $((ranks - 1)) ] && ar+=" / "
    done
  fi
  rate=$(awk -v u="$UPDATES" -v s="$secs" 'BEGIN { printf "%.3f", u / s }')
  [ -n "$base" ] || base=$rate
  local cores=$(( threads * ranks ))
  rows+=("| $ranks | $threads | $cores | $secs | $rate | $(awk -v r="$rate" -v b="$base" 'BEGIN { printf "%.2f", r / b }') | $(awk -v r="$rate" -v b="$base" -v c="$cores" 'BEGIN { printf "%.0f%%", 100 * r / b / c }') | $ar |")
  echo "dp_scaling: $name done: $rate updates/s" >&2
}

for ((t = 1; t <= CORES; t *= 2)); do run_case "r1t$t" "$t" 1; done
run_case "r${RANKS}t1" 1 "$RANKS"
echo "Data-parallel student, stage 2 of configs/demo.pbtxt (colon3r, 3 + 1 microbatches), $UPDATES updates from the demo's Theta_0; $(nproc) cores ($(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'))"
echo
echo "| ranks | threads / rank | cores used | seconds | updates / s | speed-up | efficiency vs linear | all-reduce + wait, per rank |"
echo "|---|---|---|---|---|---|---|---|"
printf '%s\n' "${rows[@]}"
