"""Building a scaled VGG16: velnet's build against the recipe that builds torchvision's full-size classifier first.

    python -m benchmarks.model_build [--widths 0.125 0.25 0.5] [--repeats 3]

torchvision's VGG constructor always builds and initialises a 25088 x 4096 and a 4096 x 4096 classifier (120 M
weights). A scaled model replaces it, so velnet builds that one on the meta device (velnet.model._scaled_vgg).
The reference builds it on the CPU, as `VGG(make_layers(...), init_weights=True)` does, then replaces it the same
way. Every model is built in this process, one thread, interleaved; CPU-seconds, best of --repeats. A model is
built on every training start, every checkpoint load (each `velnet predict`, each study model read).
"""

from __future__ import annotations

import argparse
import time

import torch
from torch import nn
from torchvision.models import vgg as tv_vgg

from velnet.config import ModelConfig
from velnet.model import build_model, scaled_cfg


def reference_build(cfg: ModelConfig) -> nn.Module:
    """A scaled VGG16 the way torchvision's constructor makes it: the full-size classifier built, then replaced."""
    layers = scaled_cfg(cfg.width)
    vgg = tv_vgg.VGG(tv_vgg.make_layers(layers, batch_norm=cfg.batch_norm), num_classes=1, init_weights=True)
    c, fc = [v for v in layers if v != "M"][-1], max(64, int(round(4096 * cfg.width)))
    vgg.classifier = nn.Sequential(nn.Linear(c * 7 * 7, fc), nn.ReLU(), nn.Dropout(), nn.Linear(fc, fc), nn.ReLU(),
                                   nn.Dropout(), nn.Linear(fc, 1))
    return vgg


def cpu_s(fn) -> float:
    """CPU-seconds of one call of fn."""
    t = time.process_time()
    fn()
    return time.process_time() - t


def main(argv: list[str] | None = None) -> int:
    """Print, per width, the CPU-seconds of each build and their ratio."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--widths", type=float, nargs="+", default=[0.125, 0.25, 0.5])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    print("width  velnet CPU-s  reference CPU-s  reference / velnet")
    for w in args.widths:
        cfg, ours, ref = ModelConfig(width=w), [], []
        for _ in range(args.repeats):
            ours.append(cpu_s(lambda: build_model(cfg)))  # noqa: B023 (called at once, in this iteration)
            ref.append(cpu_s(lambda: reference_build(cfg)))  # noqa: B023
        print(f"{w:5.3f}  {min(ours):12.3f}  {min(ref):15.3f}  {min(ref) / max(min(ours), 1e-9):18.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
