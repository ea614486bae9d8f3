"""Training/inference throughput against the machine's own peak: a roofline table.

    python -m benchmarks.train [--quick-only] [--repeats R] [--no-compile]

First the machine's matmul peak (GFLOP/s of torch.matmul on large square matrices, fp32 and bf16 where the CPU
has bf16 arithmetic, with the thread count training uses). Then each variant (fp32; fp32 + channels_last; bf16
autocast; + channels_last; + torch.compile) runs in its own subprocess (so peak RSS is its own), interleaved
and repeated; the table gives img/s, the model's FLOPs per image (counted by torch.utils.flop_counter), the
achieved GFLOP/s and its fraction of the peak of that precision, peak memory, and the speed-up over fp32 as a
ratio.
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import subprocess
import sys
import time

from velnet.study.timing import matmul_peak_gflops

SETTINGS = {"paper": dict(width=1.0, size=224, train_batch=8, infer_batch=16, steps=3),
            "quick": dict(width=0.25, size=64, train_batch=32, infer_batch=64, steps=10)}
VARIANTS = {"fp32": dict(bf16=False, cl=False, compile=False),
            "fp32+cl": dict(bf16=False, cl=True, compile=False),
            "fp32+cl+compile": dict(bf16=False, cl=True, compile=True),  # what compile is where bf16 is emulated
            "bf16": dict(bf16=True, cl=False, compile=False),
            "bf16+cl": dict(bf16=True, cl=True, compile=False),
            "bf16+cl+compile": dict(bf16=True, cl=True, compile=True),
            # inference only: weights and inputs stored in bf16 (no autocast casts per layer)
            "bf16w+cl": dict(bf16=False, cl=True, compile=False, bf16_weights=True)}


def _worker(setting: str, variant: str, mode: str) -> dict:
    """Measure one (setting, variant, mode) in this process: img/s and peak RSS."""
    import torch

    from velnet.config import ModelConfig
    from velnet.model import build_model, euclidean_loss

    s, v = SETTINGS[setting], VARIANTS[variant]
    torch.manual_seed(0)
    model = build_model(ModelConfig(width=s["width"], batch_norm=True))
    fmt = torch.channels_last if v["cl"] else torch.contiguous_format
    model = model.to(memory_format=fmt)
    batch = s["train_batch"] if mode == "train" else s["infer_batch"]
    x = torch.rand(batch, 3, s["size"], s["size"]).contiguous(memory_format=fmt)
    if v.get("bf16_weights"):
        model = model.to(torch.bfloat16)
        x = x.to(torch.bfloat16)
    y = torch.randn(batch)
    fwd = torch.compile(model) if v["compile"] else model
    ctx = (lambda: torch.autocast("cpu", dtype=torch.bfloat16)) if v["bf16"] else (lambda: torch.autocast("cpu", enabled=False))
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4)

    def step():
        if mode == "train":
            model.train()
            with ctx():
                out = fwd(x)
            loss = euclidean_loss(out.float(), y)
            opt.zero_grad()
            loss.backward()
            opt.step()
        else:
            model.eval()
            with torch.no_grad(), ctx():
                fwd(x)

    t0 = time.perf_counter()
    step()  # warm-up (and compilation)
    first_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    for _ in range(s["steps"]):
        step()
    dt = time.perf_counter() - t0
    from torch.utils.flop_counter import FlopCounterMode

    counter = FlopCounterMode(display=False)
    plain = model  # FLOPs are the model's, whatever wraps it
    with counter:
        if mode == "train":
            with ctx():
                out = plain(x)
            euclidean_loss(out.float(), y).backward()
        else:
            with torch.no_grad(), ctx():
                plain(x)
    opt.zero_grad()
    return {"img_s": batch * s["steps"] / dt, "first_step_s": first_s, "flops_per_img": counter.get_total_flops() / batch,
            "threads": torch.get_num_threads(),
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def main(argv=None) -> int:
    """Run every variant interleaved in subprocesses and print the ratio table."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--quick-only", action="store_true")
    ap.add_argument("--no-compile", action="store_true")
    ap.add_argument("--worker", nargs=3, help=argparse.SUPPRESS)
    ap.add_argument("--peak", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.worker:
        print(json.dumps(_worker(*a.worker)))
        return 0
    if a.peak:
        import torch

        from velnet.inference import native_bf16

        # An emulated bf16 matmul (a CPU without AMX or AVX512-BF16) took over 10 minutes here: not measured.
        bf16 = matmul_peak_gflops("bf16") if native_bf16() else float("nan")
        print(json.dumps({"fp32": matmul_peak_gflops("fp32"), "bf16": bf16, "threads": torch.get_num_threads()}))
        return 0
    out = subprocess.run([sys.executable, "-m", "benchmarks.train", "--peak"], capture_output=True, text=True)
    peak = json.loads(out.stdout.strip().splitlines()[-1])
    bf16_peak = "not native (emulated), not measured" if math.isnan(peak["bf16"]) else f"{peak['bf16']:.0f} GFLOP/s"
    print(f"machine peak ({peak['threads']} threads, 2048x2048 torch.matmul): fp32 {peak['fp32']:.0f} GFLOP/s, "
          f"bf16 {bf16_peak}")
    settings = ["quick"] if a.quick_only else ["quick", "paper"]
    variants = [v for v in VARIANTS if not (a.no_compile and "compile" in v)]
    res: dict = {}
    for _ in range(a.repeats):
        for setting in settings:
            for mode in ("train", "infer"):
                for variant in variants:
                    if mode == "train" and VARIANTS[variant].get("bf16_weights"):
                        continue
                    out = subprocess.run([sys.executable, "-m", "benchmarks.train", "--worker", setting, variant, mode],
                                         capture_output=True, text=True)
                    if out.returncode != 0:
                        print(f"{setting} {mode} {variant}: failed: {out.stderr.strip().splitlines()[-1:]}")
                        continue
                    res.setdefault((setting, mode, variant), []).append(json.loads(out.stdout.strip().splitlines()[-1]))
    print(f"train benchmark (best of {a.repeats} interleaved runs, one process per run)")
    for setting in settings:
        s = SETTINGS[setting]
        for mode in ("train", "infer"):
            base = max((m["img_s"] for m in res.get((setting, mode, "fp32"), [])), default=float("nan"))
            for variant in variants:
                runs = res.get((setting, mode, variant))
                if not runs:
                    continue
                best = max(m["img_s"] for m in runs)
                mem = max(m["peak_rss_mb"] for m in runs)
                flops = runs[0]["flops_per_img"]
                v = VARIANTS[variant]
                prec = "bf16" if v["bf16"] or v.get("bf16_weights") else "fp32"
                achieved = best * flops / 1e9
                print(f"{setting:5s} width {s['width']:<4} {s['size']}px  {mode:5s} {variant:16s} {best:8.2f} img/s"
                      f"  x{best / base:5.2f} vs fp32  {flops / 1e9:7.2f} GFLOP/img  {achieved:7.1f} GFLOP/s"
                      f" = {achieved / peak[prec]:6.1%} of {prec} peak  first step {runs[0]['first_step_s']:6.1f} s"
                      f"  peak RSS {mem:6.0f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
