#!/usr/bin/env python3
"""GPU kernel time of a Kineto trace (tools/bench/vggt_profile's Chrome JSON), per forward.

    trace_summary.py TRACE.json FORWARDS [--top N] [--gaps N]

Prints two Markdown tables: kernel families (matrix products, attention, convolutions,
normalisation, the fused q/k norm + RoPE kernel, element-wise, copies, ...) with milliseconds per
forward, share of the GPU time and kernel count per forward; then the top N kernels by time. The
first line gives the span from the first kernel's start to the last one's end and how much of it
the GPU was busy (the rest is launch / host gaps). With --gaps, a third table says what the host
was doing while the GPU idled: the idle time (gaps of 10 us or more between kernels and copies)
by the innermost user scope (RECORD_USER_SCOPE, e.g. colon3r::source_losses) and the outermost
ATen operator running on the host at the gap's middle, the N largest.
"""
import bisect
import json
import re
import sys
from collections import defaultdict

# First match wins: convolutions before matrix products (cuDNN's implicit GEMMs), ours first.
FAMILIES = [
    ("fused q/k norm + rope", r"QkNormRope"),
    ("attention", r"flash|fmha|attention|sdpa|mha"),
    ("convolution", r"conv|fprop|dgrad|wgrad|implicit_gemm|winograd|cudnn"),
    ("matrix product", r"gemm|nvjet|xmma|cutlass|cublas|Kernel2|splitK"),
    ("layer norm", r"layer_norm|LayerNorm"),
    ("upsample / interpolate", r"upsample|interp"),
    ("reduction", r"reduce|Reduce"),
    ("cat / copy", r"CatArray|copy|Copy|transpose"),
    ("element-wise", r"elementwise|vectorized|unrolled|Elementwise"),
]


def family(name):
    for label, pattern in FAMILIES:
        if re.search(pattern, name):
            return label
    return "other"


def outermost_by_thread(ops):
    """Per thread, the host operators not nested in another one: sorted, non-overlapping."""
    by_tid = defaultdict(list)
    for e in ops:
        by_tid[e.get("tid")].append(e)
    out = []
    for evs in by_tid.values():
        evs.sort(key=lambda e: (e["ts"], -e["dur"]))
        level, end = [], -1.0
        for e in evs:
            if e["ts"] >= end:
                level.append(e)
                end = e["ts"] + e["dur"]
        out.append(([e["ts"] for e in level], level))
    return out


def covering(levels, t):
    """The longest outermost operator (over the threads) running at time t, or None."""
    best = None
    for starts, level in levels:
        i = bisect.bisect_right(starts, t) - 1
        if i >= 0 and level[i]["ts"] + level[i]["dur"] >= t:
            if best is None or level[i]["dur"] > best["dur"]:
                best = level[i]
    return best


def idle_table(events, kernels, memops, forwards, n):
    spans = sorted((e["ts"], e["ts"] + e["dur"]) for e in kernels + memops)
    gaps, end = [], spans[0][1]
    for s0, s1 in spans[1:]:
        if s0 - end >= 10.0:
            gaps.append((end, s0))
        end = max(end, s1)
    ops = [e for e in events if e.get("ph") == "X" and e.get("cat") == "cpu_op"]
    scopes = [e for e in events if e.get("ph") == "X" and e.get("cat") == "user_annotation"]
    levels = outermost_by_thread(ops)
    idle = defaultdict(lambda: [0.0, 0])
    for g0, g1 in gaps:
        mid = 0.5 * (g0 + g1)
        inner = [e for e in scopes if e["ts"] <= mid <= e["ts"] + e["dur"]]
        scope = min(inner, key=lambda e: e["dur"])["name"] if inner else "(no scope)"
        op = covering(levels, mid)
        cell = idle[(scope, op["name"] if op else "(no operator: host between operators)")]
        cell[0] += g1 - g0
        cell[1] += 1
    total = sum(v[0] for v in idle.values())
    print()
    print(f"GPU idle {total / 1e3 / forwards:.2f} ms per forward in {len(gaps) / forwards:.0f} gaps "
          f">= 10 us; what the host ran meanwhile (top {n}):")
    print()
    print("| user scope | host operator at the gap's middle | idle ms / forward | gaps / forward |")
    print("|---|---|---:|---:|")
    for (scope, op), (us, k) in sorted(idle.items(), key=lambda kv: -kv[1][0])[:n]:
        print(f"| {scope} | `{op}` | {us / 1e3 / forwards:.2f} | {k / forwards:.0f} |")


def main():
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    path, forwards = sys.argv[1], int(sys.argv[2])
    args = sys.argv[3:]
    top = int(args[args.index("--top") + 1]) if "--top" in args else 25
    gaps = int(args[args.index("--gaps") + 1]) if "--gaps" in args else 0
    with open(path) as f:
        trace = json.load(f)
    events = trace["traceEvents"] if isinstance(trace, dict) else trace
    kernels = [e for e in events if e.get("ph") == "X" and e.get("cat") in ("kernel", "Kernel")]
    memops = [e for e in events if e.get("ph") == "X" and e.get("cat") in ("gpu_memcpy", "gpu_memset")]
    if not kernels:
        sys.exit(f"trace_summary: no kernel events in {path} (was CUDA activity traced?)")
    start = min(e["ts"] for e in kernels)
    end = max(e["ts"] + e["dur"] for e in kernels)
    busy = sum(e["dur"] for e in kernels) + sum(e["dur"] for e in memops)
    print(f"{len(kernels) / forwards:.0f} kernels per forward; span {(end - start) / 1e3 / forwards:.2f} ms "
          f"per forward, GPU busy {100.0 * busy / max(end - start, 1e-9):.1f} % of it "
          f"(memcpy / memset {sum(e['dur'] for e in memops) / 1e3 / forwards:.2f} ms)")
    print()
    by_family = defaultdict(lambda: [0.0, 0])
    by_kernel = defaultdict(lambda: [0.0, 0])
    for e in kernels:
        name = e["name"]
        f = by_family[family(name)]
        f[0] += e["dur"]
        f[1] += 1
        k = by_kernel[name[:110]]
        k[0] += e["dur"]
        k[1] += 1
    total = sum(v[0] for v in by_family.values())
    print("| kernel family | ms / forward | share | kernels / forward |")
    print("|---|---:|---:|---:|")
    for label, (us, n) in sorted(by_family.items(), key=lambda kv: -kv[1][0]):
        print(f"| {label} | {us / 1e3 / forwards:.2f} | {100.0 * us / total:.1f} % | {n / forwards:.0f} |")
    print(f"| **all kernels** | **{total / 1e3 / forwards:.2f}** | 100 % | {len(kernels) / forwards:.0f} |")
    print()
    print(f"| top {top} kernels | family | ms / forward | share | calls / forward | us / call |")
    print("|---|---|---:|---:|---:|---:|")
    for name, (us, n) in sorted(by_kernel.items(), key=lambda kv: -kv[1][0])[:top]:
        clean = name.replace("|", "/")
        print(f"| `{clean}` | {family(name)} | {us / 1e3 / forwards:.2f} | {100.0 * us / total:.1f} % "
              f"| {n / forwards:.0f} | {us / n:.1f} |")
    if gaps > 0:
        idle_table(events, kernels, memops, forwards, gaps)


if __name__ == "__main__":
    main()
