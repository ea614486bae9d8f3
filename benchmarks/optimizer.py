"""AdamW's implementations over whole training steps of the study's networks: the for-loop, foreach and fused.

    python -m benchmarks.optimizer [--config experiments/quickstart.toml] [--steps 20] [--repeats 3]

Each variant trains its own copy of the network (same seed) on one fixed batch at the config's size,
batch and threads per training job; the variants take turns, `repeats` rounds of `steps` steps, and the
best round counts. Printed: CPU-ms per step, each variant's speed over the for-loop, and the largest
weight difference from the for-loop after the same steps (the implementations round differently).
"""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import replace

import torch

from velnet.experiment_config import load_experiment
from velnet.inference import CPU
from velnet.model import build_model
from velnet.steps import make_optimizer, train_step
from velnet.study.timing import cpu_seconds

VARIANTS = ("for-loop", "foreach", "fused")  # velnet.config.ADAMW_IMPLS, the reference first


def _copy(cfg, impl: str):
    """(model, optimizer) of the config's network at seed 0 with AdamW's implementation `impl` (train.adamw_impl)."""
    torch.manual_seed(0)
    model = build_model(cfg.model).to(memory_format=torch.channels_last)
    return model.train(), make_optimizer(model, replace(cfg.train, adamw_impl=impl))


def main(argv=None) -> int:
    """Print each AdamW implementation's CPU-ms per training step and its ratio to the for-loop."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--config", default="experiments/quickstart.toml")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args(argv)
    cfg = load_experiment(a.config, a.set)
    threads = max(1, (os.cpu_count() or 1) // max(1, cfg.study.train_jobs))
    torch.set_num_threads(threads)
    b, h, w = cfg.train.batch_size, cfg.study.height, cfg.study.width
    gen = torch.Generator().manual_seed(0)
    x, y = torch.rand(b, 3, h, w, generator=gen), torch.randn(b, generator=gen)
    runs = {name: _copy(cfg, name) for name in VARIANTS}
    best = {name: float("inf") for name in runs}
    for _ in range(a.repeats):
        for name, (model, opt) in runs.items():
            c0 = cpu_seconds()
            for _ in range(a.steps):
                train_step(model, opt, x, y, cfg.train, CPU)
            best[name] = min(best[name], (cpu_seconds() - c0) / a.steps)
    ref = dict(runs["for-loop"][0].named_parameters())
    n_params = sum(p.numel() for p in ref.values())
    print(f"optimizer {a.config}: width {cfg.model.width}, {w}x{h}, batch {b}, {threads} thread(s), "
          f"{n_params / 1e6:.2f} M parameters, {a.repeats} x {a.steps} steps (best round)")
    for name, (model, _) in runs.items():
        diff = max((p - ref[k]).abs().max().item() for k, p in model.named_parameters())
        print(f"  {name:<9} {best[name] * 1e3:8.2f} CPU-ms a step   {best['for-loop'] / best[name]:5.3f}x the for-loop"
              f"   max |weight - for-loop's| {diff:.2e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
