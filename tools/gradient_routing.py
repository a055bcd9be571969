#!/usr/bin/env python3
"""Where the gradient of stage 2 went: reads the "grad" record of each update in one or more
update logs (logs/<mode>.jsonl of `colon3r adapt`, `colon3r launch` or `colon3r study`) and prints,
per log, the median over updates after the hold period K_h (and over all updates) of

  * the gradient norm that the source terms and the target terms give LoRA and the depth head,
  * the target's share of each (|g_tgt| / (|g_src| + |g_tgt|)),
  * LoRA's step per update and its final weight change ||(alpha / r) B A||.

    python3 tools/gradient_routing.py runs/study-cpu/seed0/logs/{source_only,colon3r}.jsonl
"""
import json
import statistics
import sys


def rows(path):
    with open(path) as f:
        for line in f:
            line = line.strip()
            if line:
                j = json.loads(line)
                if "grad" in j:
                    yield j


def median(values):
    values = [v for v in values if v is not None]
    return statistics.median(values) if values else float("nan")


def share(t, s):
    return t / (t + s) if t + s > 0 else None


def main(paths):
    print("| log | updates | lambda_t (end) | |g_src| LoRA | |g_tgt| LoRA | target share LoRA "
          "| |g_src| depth | |g_tgt| depth | target share depth | LoRA step | LoRA ||dW|| final |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for path in paths:
        rs = list(rows(path))
        if not rs:
            print(f"| {path} | 0 | no grad records | | | | | | | | |")
            continue
        hold = [r for r in rs if r.get("action") not in ("hold", None)] or rs
        src_l = median([r["grad"]["source"]["lora"] for r in hold])
        src_d = median([r["grad"]["source"]["depth"] for r in hold])
        tgt = [r for r in hold if "target" in r["grad"]]
        tgt_l = median([r["grad"]["target"]["lora"] for r in tgt]) if tgt else 0.0
        tgt_d = median([r["grad"]["target"]["depth"] for r in tgt]) if tgt else 0.0
        sh_l = median([share(r["grad"]["target"]["lora"], r["grad"]["source"]["lora"]) for r in tgt])
        sh_d = median([share(r["grad"]["target"]["depth"], r["grad"]["source"]["depth"]) for r in tgt])
        step = median([r["grad"]["lora_step"] for r in hold])
        lam = rs[-1].get("lambda_t", 0.0)
        print(f"| {path} | {len(rs)} | {lam:.3g} | {src_l:.3g} | {tgt_l:.3g} | "
              f"{sh_l:.2%} | {src_d:.3g} | {tgt_d:.3g} | {sh_d:.2%} | {step:.3g} | "
              f"{rs[-1]['grad']['lora_delta']:.3g} |".replace("nan%", "—"))


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(sys.argv[1:])
