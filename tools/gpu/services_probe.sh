#!/usr/bin/env bash
# Run ON THE GPU MACHINE after tools/gpu/build.sh: the distributed overhead of stage 2 with the
# teacher and the student as separate processes on the GPU, against the single process: one
# configuration (`small` preset at 224 px, from a short stage 1), `colon3r adapt`, then
# `colon3r launch` lockstep and pipelined with teacher / student / reliability on cuda:0.
# Prints the updates per second of each (the trainer's own progress line: start-up excluded).
set -euo pipefail
unset COLON3R_LOG_LEVEL  # the rates are read from the info-level progress lines
cd "$(dirname "$0")/../.."
BIN=${COLON3R_BUILD_DIR:-build-gpu}/bin/colon3r
D=${OUT:-/tmp}/probe
UPDATES=${COLON3R_PROBE_UPDATES:-40}
mkdir -p "$D"
for s in "phantom c3vd 1" "synthetic simcol3d 2" "invivo video 3"; do
  set -- $s
  "$BIN" simulate --domain "$1" --format "$2" --frames 24 --seed "$3" --size 280x224 --out "$D/data/$1" >/dev/null
done
cfg() {  # run_dir device
  cat <<CFG
logging { level: "info" }
seed: 1
window { frames: 8 }
model { preset: "small" image_size: 224 }
source { updates: 10 optimizer { peak_lr: 1e-3 warmup_updates: 2 } }
optimizer { peak_lr: 3e-4 warmup_updates: 5 }
lora { rank: 8 alpha: 8 last_global_blocks: 4 }
adaptation { updates: $UPDATES source_microbatches: 3 mode: "colon3r"
  gate { hold_updates: 5 ema_momentum: 0.95 tau_sup: 0.01 } }
data {
  source { format: "c3vd" root: "$D/data/phantom" stride: 4 }
  source { format: "simcol3d" root: "$D/data/synthetic" stride: 4 }
  target { format: "video" root: "$D/data/invivo" stride: 4 }
}
run { dir: "$1" checkpoint_every: 1000 device: "$2" }
pipeline { domain_id: 31 profile: "deploy/cyclonedds/loopback.xml" request_timeout_s: 30
  prefetch: 2 max_staleness: 3 teacher_sync_every: 1
  teacher { device: "cuda:0" } student { device: "cuda:0" } reliability { device: "cuda:0" } }
CFG
}
cfg "$D/theta0" cuda > "$D/theta0.pbtxt"
"$BIN" train-source --config "$D/theta0.pbtxt" > "$D/train.log" 2>&1
python3 tools/gpu/fix_camera.py "$D/theta0/checkpoints/theta0.safetensors" "$D/theta0.safetensors"
rate() { { grep -o "$UPDATES/$UPDATES (100%) [0-9.]* upd/s" "$1" || true; } | tail -1 | awk '{print $3}'; }
cfg "$D/single" cuda > "$D/single.pbtxt"
"$BIN" adapt --config "$D/single.pbtxt" --init "$D/theta0.safetensors" > "$D/single.log" 2>&1
cfg "$D/lockstep" cuda > "$D/lockstep.pbtxt"
"$BIN" launch --config "$D/lockstep.pbtxt" --init "$D/theta0.safetensors" > "$D/lockstep.log" 2>&1
cfg "$D/pipelined" cuda > "$D/pipelined.pbtxt"
"$BIN" launch --config "$D/pipelined.pbtxt" --mode pipelined --init "$D/theta0.safetensors" > "$D/pipelined.log" 2>&1
same=$(cmp -s "$D/single/checkpoints/colon3r.safetensors" "$D/lockstep/checkpoints/colon3r.safetensors" && echo yes || echo no)
echo "| run | updates/s | s/update |"
echo "|---|---|---|"
for r in single lockstep pipelined; do
  f="$D/$r.log"; [ "$r" != single ] && f="$D/$r/logs/services/student.log"
  u=$(rate "$f"); echo "| $r | $u | $(python3 -c "print(f'{1/float(\"$u\"):.3f}')" 2>/dev/null || echo ?) |"
done
echo "lockstep checkpoint equals the single process on the GPU: $same (bit-exactness is a CPU property)"
grep -o '"staleness":[0-9]*' "$D/pipelined/logs/colon3r.jsonl" | sort | uniq -c || true
nvidia-smi --query-gpu=name,memory.used --format=csv,noheader || true
