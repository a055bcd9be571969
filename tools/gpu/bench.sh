#!/usr/bin/env bash
# Run ON THE GPU MACHINE after tools/gpu/build.sh (targets colon3r at least): the speed table of
# the GPU issue in one device call, as Markdown on stdout and JSON under $OUT:
#   predict  VGGT-1B forward, 1 / 8 / 32 frames of 518 x 518, per precision (official bf16
#            autocast; bf16 weights; bf16 DPT heads too), SDPA backend and CUDA graph, each
#            checked against the float32 forward of the same random weights;
#   update   one stage-2 update (Colon3R mode: teacher, reliability, 3 source + 1 target
#            microbatch of 8 frames, gate) with the `small` preset at 224 px and with VGGT-1B at
#            518 px (LoRA r16 on the last 12 global blocks), random Theta_0, each in float32 and
#            in bf16 autocast (run.precision); VGGT-1B's bf16 once more with
#            run.activation_checkpointing (the student card's peak memory); COLON3R_BENCH_UPDATES
#            picks variants (default: small small-bf16 vggt_1b vggt_1b-bf16 vggt_1b-bf16-ckpt;
#            `small` runs with run.batch_source_microbatches, a *-seq variant without it, a
#            *-graph variant with run.cuda_graph_training, a *-eagerloss one with its source
#            losses eager (COLON3R_CUDA_GRAPH_SOURCE_LOSSES=off: the A/B), a *-eagerrel one with
#            the teacher reliability eager (COLON3R_CUDA_GRAPH_RELIABILITY=off), *-bf16h the precision
#            bf16-heads (the DPT heads under autocast too), *-cudnnb cuDNN's benchmark mode
#            (COLON3R_CUDNN_BENCHMARK=on), *-overlap the teacher beside the student's source terms
#            (COLON3R_OVERLAP_TEACHER=on), *-trheads the student's heads on three streams in the
#            forward and the backward (COLON3R_CONCURRENT_TRAINING_HEADS=on; off in the other
#            variants, for the A/B), *-trace a trace of that variant alone; COLON3R_BENCH_TRACE=1
#            adds a Kineto trace of one more update per variant, summarised by
#            tools/gpu/trace_summary.py);
#   heads    the bf16-heads + graph forward (attention auto) at 1 / 8 / 32 frames with the heads'
#            two switches (off by default until measured) off, then the three heads on three
#            CUDA streams (COLON3R_CONCURRENT_HEADS), channels-last token maps in the DPT heads
#            (COLON3R_CHANNELS_LAST_HEADS), both: the A/B;
#   kernel   the bf16-heads + graph forward (attention auto) at 1 / 8 / 32 frames, the A/B of the
#            newest inference switches, COLON3R_BENCH_KERNEL_SWITCHES (one or two; default the
#            heads' convolution epilogue kernel COLON3R_FUSED_HEAD_EPILOGUE and the folded
#            LayerScale COLON3R_FOLD_LAYER_SCALE): both off, each alone, both on (earlier the A/B
#            of the NHWC resize, COLON3R_FAST_UPSAMPLE, and of the vectorised q/k kernel);
#   split    the whole forward at 1 / 8 / 32 frames, bf16-heads + graph, with the fused q/k norm +
#            RoPE kernel on and off (its gain, and its error against float32), then the
#            aggregator alone (no head): the heads are the difference;
#   reliability  METHOD.md §5 reliability of one 8-frame 518 x 518 window (56 pairs), CUDA (the
#            one-pass pixel terms, then the operator path: COLON3R_FUSED_RELIABILITY=off) and CPU;
#   ceiling  tools/gpu/block_ceiling.py: one VGGT block's operators in PyTorch at the same shapes.
# COLON3R_BENCH_PARTS="predict update" selects parts (default: all); COLON3R_BENCH_ITERS the timed runs;
# COLON3R_BENCH_PRECISIONS / COLON3R_BENCH_ATTENTION narrow predict's matrix (a call's time is short),
# COLON3R_BENCH_FRAMES the frame counts of heads (default 1,8,32).
set -euo pipefail
cd "$(dirname "$0")/../.."
BIN=${COLON3R_BUILD_DIR:-build-gpu}/bin/colon3r
R=${OUT:-/tmp}
D=/tmp/colon3r-bench
ITERS=${COLON3R_BENCH_ITERS:-10}
# The fused-kernel A/B: both, unless COLON3R_FUSED_QK_NORM_ROPE switched the kernel off.
case "${COLON3R_FUSED_QK_NORM_ROPE:-on}" in off|0) FUSED=off ;; *) FUSED=on,off ;; esac
mkdir -p "$D"
for part in ${COLON3R_BENCH_PARTS:-predict heads kernel split update reliability ceiling}; do
  case "$part" in
    predict)
      "$BIN" bench-predict --config vggt_1b --frames 1,8,32 --device cuda \
        --precision "${COLON3R_BENCH_PRECISIONS:-autocast,bf16,bf16-heads}" \
        --attention "${COLON3R_BENCH_ATTENTION:-flash_or_efficient,auto}" --graph \
        --iters "$ITERS" --warmup 3 --json "$R/bench-predict.json" | tee "$R/bench-predict.md"
      ;;
    heads)
      # The A/B of the heads' two switches in one part: one after the other (both off), on three
      # streams, with channels-last token maps, both.
      # A switch set to off beforehand (a failed GPU test, tools/gpu/session.sh) stays off.
      for combo in "off off" "on off" "off on" "on on"; do
        set -- $combo
        if { [ "$1" = on ] && [ "${COLON3R_CONCURRENT_HEADS:-}" = off ]; } ||
           { [ "$2" = on ] && [ "${COLON3R_CHANNELS_LAST_HEADS:-}" = off ]; }; then
          echo "heads: $combo skipped (switched off)"; continue
        fi
        echo "heads: COLON3R_CONCURRENT_HEADS=$1 COLON3R_CHANNELS_LAST_HEADS=$2"
        COLON3R_CONCURRENT_HEADS=$1 COLON3R_CHANNELS_LAST_HEADS=$2 "$BIN" bench-predict \
          --config vggt_1b --frames "${COLON3R_BENCH_FRAMES:-1,8,32}" --device cuda \
          --precision bf16-heads --attention auto \
          --graph --iters "$ITERS" --warmup 3 --json "$R/bench-heads-$1-$2.json"
      done | tee "$R/bench-heads.md"
      ;;
    kernel)
      # The A/B of the newest inference switches (default: the heads' epilogue kernel, the folded
      # LayerScale), both off, each alone, both on. A switch set to off beforehand (its GPU test
      # failed, tools/gpu/session.sh) stays off: the runs that need it on are skipped.
      read -r -a sw <<< "${COLON3R_BENCH_KERNEL_SWITCHES:-COLON3R_FUSED_HEAD_EPILOGUE COLON3R_FOLD_LAYER_SCALE}"
      for combo in "off off" "on off" "off on" "on on"; do
        set -- $combo
        if { [ "$1" = on ] && [ "${!sw[0]:-}" = off ]; } ||
           { [ "$2" = on ] && [ "${sw[1]:-}" != "" ] && [ "${!sw[1]:-}" = off ]; }; then
          echo "kernel: $combo skipped (switched off)"; continue
        fi
        [ -z "${sw[1]:-}" ] && [ "$2" = on ] && continue
        echo "kernel: ${sw[0]}=$1${sw[1]:+ ${sw[1]}=$2}"
        env "${sw[0]}=$1" ${sw[1]:+"${sw[1]}=$2"} "$BIN" bench-predict --config vggt_1b \
          --frames "${COLON3R_BENCH_FRAMES:-1,8,32}" --device cuda --precision bf16-heads \
          --attention auto --graph --iters "$ITERS" --warmup 3 \
          --json "$R/bench-kernel-$1-$2.json"
      done | tee "$R/bench-kernel.md"
      ;;
    split)
      "$BIN" bench-predict --config vggt_1b --frames 1,8,32 --device cuda --precision bf16-heads \
        --graph --fused "$FUSED" --iters "$ITERS" --warmup 3 --json "$R/bench-fused.json" |
        tee "$R/bench-fused.md"
      "$BIN" bench-predict --config vggt_1b --frames 1,8,32 --device cuda --precision bf16-heads \
        --graph --parts aggregator --iters "$ITERS" --warmup 3 --json "$R/bench-split.json" |
        tee "$R/bench-split.md"
      ;;
    reliability)
      [ -d "$D/data/rel" ] || "$BIN" simulate --domain phantom --format c3vd --frames 8 --seed 1 \
        --size 518x518 --out "$D/data/rel" >/dev/null
      "$BIN" reliability --data "$D/data/rel" --image-size 518 --device cuda --repeat "$ITERS" \
        --out "$D/rel-cuda" --json "$R/bench-reliability-cuda.json" | grep '^|' |
        tee "$R/bench-reliability.md"
      # The A/B of the one-pass pixel terms: the same window on the operator path.
      echo "operator path (COLON3R_FUSED_RELIABILITY=off):" | tee -a "$R/bench-reliability.md"
      COLON3R_FUSED_RELIABILITY=off "$BIN" reliability --data "$D/data/rel" --image-size 518 \
        --device cuda --repeat "$ITERS" --out "$D/rel-cuda-ops" \
        --json "$R/bench-reliability-cuda-ops.json" | grep '^|' | tee -a "$R/bench-reliability.md"
      "$BIN" reliability --data "$D/data/rel" --image-size 518 --device cpu --repeat 2 \
        --out "$D/rel-cpu" --json "$R/bench-reliability-cpu.json" | grep '^| cpu' |
        tee -a "$R/bench-reliability.md"
      ;;
    ceiling)
      python3 tools/gpu/block_ceiling.py | tee "$R/block-ceiling.md"
      ;;
    update)
      for s in "phantom c3vd 1" "synthetic simcol3d 2" "invivo video 3"; do
        set -- $s
        [ -d "$D/data/$1" ] || "$BIN" simulate --domain "$1" --format "$2" --frames 24 \
          --seed "$3" --size 518x392 --out "$D/data/$1" >/dev/null
      done
      # Each preset in float32 and under bf16 autocast (run.precision), vggt_1b's bf16 update once
      # more with its activations recomputed (run.activation_checkpointing: the student card).
      for variant in ${COLON3R_BENCH_UPDATES:-small small-bf16 vggt_1b vggt_1b-bf16 vggt_1b-bf16-ckpt}; do
        preset=${variant%%-*}
        ckpt=false; case "$variant" in *-ckpt*) ckpt=true ;; esac
        precision=f32
        case "$variant" in *-bf16h*) precision=bf16-heads ;; *-bf16*) precision=bf16 ;; esac
        # *-cudnnb*: cuDNN's benchmark mode (COLON3R_CUDNN_BENCHMARK: the convolutions' algorithms
        # timed, not picked by heuristics): the A/B of the DPT heads' convolutions.
        cudnn_benchmark=${COLON3R_CUDNN_BENCHMARK:-off}; case "$variant" in *-cudnnb*) cudnn_benchmark=on ;; esac
        # run.batch_source_microbatches: on for `small` (host-bound: a third of the operators),
        # off for vggt_1b (three times the source pass's activations) and for *-seq (the A/B).
        size=224; blocks=4; updates=$ITERS; batch=true
        if [ "$preset" = vggt_1b ]; then size=518; blocks=12; updates=$(( ITERS < 5 ? ITERS : 5 )); batch=false; fi
        case "$variant" in *-seq*) batch=false ;; esac
        # run.cuda_graph_training: the student's forward and backward replayed as CUDA graphs.
        graphs=false; case "$variant" in *-graph*) graphs=true ;; esac
        # The source losses in those graphs too (SourceObjectiveGraph) unless *-eagerloss or
        # switched off for the call (session.sh, after their GPU test failed).
        source_graphs=${COLON3R_CUDA_GRAPH_SOURCE_LOSSES:-on}; case "$variant" in *-eagerloss*) source_graphs=off ;; esac
        # The teacher reliability as one graph too (TeacherScorer) unless *-eagerrel or switched off.
        rel_graphs=${COLON3R_CUDA_GRAPH_RELIABILITY:-on}; case "$variant" in *-eagerrel*) rel_graphs=off ;; esac
        # *-overlap*: the teacher beside the student's source terms (COLON3R_OVERLAP_TEACHER).
        overlap=off; case "$variant" in *-overlap*) overlap=${COLON3R_OVERLAP_TEACHER:-on} ;; esac
        # *-trheads*: the student's heads on three streams (unless switched off for the call).
        trheads=off; case "$variant" in *-trheads*) trheads=${COLON3R_CONCURRENT_TRAINING_HEADS:-on} ;; esac
        # Nothing is graphed without run.cuda_graph_training.
        [ "$graphs" = true ] || { source_graphs=off; rel_graphs=off; }
        cat > "$D/$variant.pbtxt" <<CFG
logging { level: "warn" }
seed: 1
window { frames: 8 }
model { preset: "$preset" image_size: $size }
optimizer { peak_lr: 1e-4 warmup_updates: 5 }
lora { rank: 16 alpha: 16 last_global_blocks: $blocks }
adaptation { updates: 100 source_microbatches: 3 mode: "colon3r"
  gate { hold_updates: 5 ema_momentum: 0.996 tau_sup: 0.05 } }
data {
  source { format: "c3vd" root: "$D/data/phantom" stride: 4 }
  source { format: "simcol3d" root: "$D/data/synthetic" stride: 4 }
  target { format: "video" root: "$D/data/invivo" stride: 4 }
}
run { dir: "$D/run-$variant" device: "cuda" precision: "$precision" activation_checkpointing: $ckpt
  batch_source_microbatches: $batch cuda_graph_training: $graphs }
CFG
        echo "### $variant (run.precision $precision, activation checkpointing $ckpt, batched source $batch, CUDA graphs $graphs, source losses graphed $source_graphs, reliability graphed $rel_graphs, cuDNN benchmark $cudnn_benchmark, teacher overlapped $overlap, training heads concurrent $trheads)"
        # A variant that fails (out of memory, a capture error) leaves the others their turn.
        # COLON3R_BENCH_TRACE=1: a Kineto trace of one more update, summarised (GPU busy share of
        # its span, kernel time per family: where a graph-replayed update's time goes).
        # A *-trace* variant traces alone.
        trace=(); { [ "${COLON3R_BENCH_TRACE:-0}" = 1 ] || [[ "$variant" == *-trace* ]]; } &&
          trace=(--trace "$D/trace-$variant.json")
        COLON3R_CUDA_GRAPH_SOURCE_LOSSES=$source_graphs COLON3R_CUDA_GRAPH_RELIABILITY=$rel_graphs \
          COLON3R_CUDNN_BENCHMARK=$cudnn_benchmark COLON3R_OVERLAP_TEACHER=$overlap \
          COLON3R_CONCURRENT_TRAINING_HEADS=$trheads \
          "$BIN" bench-update --config "$D/$variant.pbtxt" --random-theta0 --updates "$updates" \
          --warmup 2 --json "$R/bench-update-$variant.json" "${trace[@]}" |
          tee "$R/bench-update-$variant.md" || echo "gpu/bench: update variant $variant failed (rc $?)"
        if [ ${#trace[@]} -gt 0 ] && [ -f "$D/trace-$variant.json" ]; then
          echo "#### $variant: Kineto trace of one update" && echo
          python3 tools/gpu/trace_summary.py "$D/trace-$variant.json" 1 --top 15 --gaps 15 |
            tee "$R/trace-update-$variant.md" || true
        fi
      done
      ;;
    *) echo "gpu/bench: unknown part '$part' (predict, heads, kernel, split, update, reliability, ceiling)" >&2; exit 2 ;;
  esac
done
nvidia-smi --query-gpu=name,memory.used --format=csv,noheader || true
