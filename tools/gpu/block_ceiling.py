#!/usr/bin/env python3
"""The PyTorch ceiling of one VGGT-1B transformer block on this card (run ON THE GPU MACHINE).

Times each operator of a pre-norm ViT-L block (d 1024, 16 heads of 64, MLP 4096, q/k LayerNorm,
2-D RoPE as rotate-half, LayerScale) in bf16 at the shapes of VGGT's aggregator for 1 / 8 / 32
frames of 518 x 518 (1,374 tokens a frame): per-frame attention (batch S x 1,374 tokens; the DINO
and the frame blocks) and global attention (batch 1 x 1,374 S tokens), with CUDA events over a
replayed CUDA graph (no host time). Prints a Markdown table: milliseconds per operator and the
24 + 24 + 24 block sum that the aggregator cannot beat with these kernels. PERF.md compares it with
`colon3r bench-predict --parts aggregator`.
"""
import torch
import torch.nn.functional as F

D, HEADS, HD, MLP, TOK = 1024, 16, 64, 4096, 1374
dev = torch.device("cuda")
dt = torch.bfloat16


def timed(fn, iters=20):
    """Mean of `iters` CUDA graph replays of fn, in ms."""
    s = torch.cuda.Stream()
    s.wait_stream(torch.cuda.current_stream())
    with torch.cuda.stream(s):
        for _ in range(3):
            fn()
    torch.cuda.current_stream().wait_stream(s)
    g = torch.cuda.CUDAGraph()
    with torch.cuda.graph(g):
        fn()
    g.replay()
    torch.cuda.synchronize()
    a, b = torch.cuda.Event(enable_timing=True), torch.cuda.Event(enable_timing=True)
    a.record()
    for _ in range(iters):
        g.replay()
    b.record()
    torch.cuda.synchronize()
    return a.elapsed_time(b) / iters


def block_ops(batch, tokens):
    x = torch.randn(batch, tokens, D, device=dev, dtype=dt)
    ln = torch.nn.LayerNorm(D, device=dev, dtype=dt)
    qn = torch.nn.LayerNorm(HD, device=dev, dtype=dt)
    qkv = torch.nn.Linear(D, 3 * D, device=dev, dtype=dt)
    proj = torch.nn.Linear(D, D, device=dev, dtype=dt)
    fc1 = torch.nn.Linear(D, MLP, device=dev, dtype=dt)
    fc2 = torch.nn.Linear(MLP, D, device=dev, dtype=dt)
    gamma = torch.ones(D, device=dev, dtype=dt)
    cos = torch.randn(tokens, HD, device=dev, dtype=dt)
    sin = torch.randn(tokens, HD, device=dev, dtype=dt)
    q = torch.randn(batch, HEADS, tokens, HD, device=dev, dtype=dt)
    h = torch.randn(batch, tokens, MLP, device=dev, dtype=dt)

    def rope(t):
        t1, t2 = t.chunk(2, dim=-1)
        return t * cos + torch.cat((-t2, t1), dim=-1) * sin

    def attention():
        y = qkv(ln(x)).view(batch, tokens, 3, HEADS, HD).permute(2, 0, 3, 1, 4)
        qq, kk, vv = qn(y[0]), qn(y[1]), y[2]
        o = F.scaled_dot_product_attention(rope(qq), rope(kk), vv)
        return x + gamma * proj(o.transpose(1, 2).reshape(batch, tokens, D))

    def mlp(y):
        return y + gamma * fc2(F.gelu(fc1(ln(y))))

    ops = {
        "layernorm": lambda: ln(x),
        "qkv linear": lambda: qkv(x),
        "q/k norm + rope": lambda: (rope(qn(q)), rope(qn(q))),
        "sdpa": lambda: F.scaled_dot_product_attention(q, q, q),
        "proj linear": lambda: proj(x),
        "fc1 + gelu": lambda: F.gelu(fc1(x)),
        "fc2": lambda: fc2(h),
        "whole block": lambda: mlp(attention()),
    }
    return {name: timed(fn) for name, fn in ops.items()}


def cudnn_probe():
    """Whether cuDNN's SDPA takes VGGT's attention inputs (q, k contiguous as the fused q/k norm +
    RoPE kernel writes them; v a strided view of the qkv output), why not if it refuses, and its
    time against flash at the global-attention shapes."""
    import warnings
    from torch.nn.attention import SDPBackend, sdpa_kernel
    print()
    print("| frames | attention | layout of v | flash ms | cudnn ms | cudnn refused because |")
    print("|---|---|---|---|---|---|")
    for frames in (1, 8, 32):
        for kind, batch, tokens in (("frame", frames, TOK), ("global", 1, TOK * frames)):
            q = torch.randn(batch, HEADS, tokens, HD, device=dev, dtype=dt)
            k = torch.randn_like(q)
            qkv = torch.randn(batch, tokens, 3, HEADS, HD, device=dev, dtype=dt)
            for layout, v in (("qkv view", qkv.permute(2, 0, 3, 1, 4)[2]),
                              ("contiguous", torch.randn_like(q))):
                times = {}
                reason = ""
                for name, backend in (("flash", SDPBackend.FLASH_ATTENTION),
                                      ("cudnn", SDPBackend.CUDNN_ATTENTION)):
                    with warnings.catch_warnings(record=True) as caught:
                        warnings.simplefilter("always")
                        try:
                            with sdpa_kernel(backend):
                                times[name] = timed(lambda: F.scaled_dot_product_attention(q, k, v))
                        except RuntimeError as e:
                            times[name] = float("nan")
                            if name == "cudnn":
                                # LibTorch warns "CuDNN attention kernel not used because:" and
                                # then one line per failed check.
                                said = [str(w.message).splitlines()[0] for w in caught]
                                at = [i for i, m in enumerate(said) if "CuDNN attention" in m]
                                reason = "; ".join(said[at[-1] + 1:] if at else said)
                                reason = (reason or str(e).splitlines()[0])[:300]
                print(f"| {frames} | {kind} | {layout} | {times['flash']:.3f} | {times['cudnn']:.3f} "
                      f"| {reason} |")
                torch.cuda.empty_cache()


def main():
    print(f"card: {torch.cuda.get_device_name()}, torch {torch.__version__}, bf16, CUDA graph replay")
    print()
    print("| frames | attention | " + " | ".join(["layernorm", "qkv", "qk-norm+rope", "sdpa", "proj",
                                                "fc1+gelu", "fc2", "block"]) + " |")
    print("|---" * 10 + "|")
    sums = {}
    for frames in (1, 8, 32):
        for kind, batch, tokens in (("frame", frames, TOK), ("global", 1, TOK * frames)):
            t = block_ops(batch, tokens)
            sums[(frames, kind)] = t["whole block"]
            print(f"| {frames} | {kind} | " + " | ".join(f"{v:.3f}" for v in t.values()) + " |")
            torch.cuda.empty_cache()
    print()
    print("| frames | 24 DINO + 24 frame + 24 global blocks, ms |")
    print("|---|---|")
    for frames in (1, 8, 32):
        total = 48 * sums[(frames, "frame")] + 24 * sums[(frames, "global")]
        print(f"| {frames} | {total:.1f} |")
    cudnn_probe()


if __name__ == "__main__":
    main()
