"""Training/inference throughput: fp32 vs bf16 autocast + channels_last (and torch.compile).

    python -m benchmarks.train [--quick-only] [--repeats R]

Each variant runs in its own subprocess (so peak RSS is its own), interleaved and
repeated; the table gives img/s, peak memory and the speed-up over fp32 as ratios.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time

SETTINGS = {"paper": dict(width=1.0, size=224, train_batch=8, infer_batch=16, steps=3),
            "quick": dict(width=0.25, size=64, train_batch=32, infer_batch=64, steps=10)}
VARIANTS = {"fp32": dict(bf16=False, cl=False, compile=False),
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

    step()  # warm-up (and compilation)
    t0 = time.perf_counter()
    for _ in range(s["steps"]):
        step()
    dt = time.perf_counter() - t0
    return {"img_s": batch * s["steps"] / dt, "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def main(argv=None) -> int:
    """Run every variant interleaved in subprocesses and print the ratio table."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--quick-only", action="store_true")
    ap.add_argument("--no-compile", action="store_true")
    ap.add_argument("--worker", nargs=3, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.worker:
        print(json.dumps(_worker(*a.worker)))
        return 0
    settings = ["quick"] if a.quick_only else ["quick", "paper"]
    variants = [v for v in VARIANTS if not (a.no_compile and "compile" in v)]
    res: dict = {}
    for r in range(a.repeats):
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
                print(f"{setting:5s} width {s['width']:<4} {s['size']}px  {mode:5s} {variant:16s} {best:8.2f} img/s"
                      f"  x{best / base:5.2f} vs fp32   peak RSS {mem:7.0f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
