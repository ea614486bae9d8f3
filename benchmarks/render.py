"""Render benchmark: frames/s of `sharp` and `blurred` at 128x128 and 224x224, and their cost ratio.

    python -m benchmarks.render [--frames N] [--workers K]

Variants are interleaved and repeated because timings on a shared machine swing.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

from data_tools.presets import preset_config
from data_tools.render import render_dataset


def time_render(preset: str, size: int, frames: int, workers: int, seed: int) -> float:
    """Frames per second for rendering `frames` frames of a preset at size x size."""
    cfg = preset_config(preset, {"width": size, "height": size, "n_sequences": max(2, frames // 10),
                                 "frames_per_sequence": 10, "seed": seed})
    tmp = Path(tempfile.mkdtemp())
    try:
        t0 = time.perf_counter()
        render_dataset(cfg, tmp / "d", workers=workers, progress=False)
        return cfg.n_frames / (time.perf_counter() - t0)
    finally:
        shutil.rmtree(tmp)


def main(argv=None) -> int:
    """Print frames/s per preset and size, and blurred/sharp cost ratios."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--sizes", default="128,224")
    a = ap.parse_args(argv)
    sizes = [int(s) for s in a.sizes.split(",")]
    res = {}
    for r in range(a.repeats):
        for size in sizes:
            for preset in ("sharp", "blurred"):
                res.setdefault((preset, size), []).append(time_render(preset, size, a.frames, a.workers, seed=r))
    print(f"render benchmark: {a.frames} frames per trial, {a.workers} workers, best of {a.repeats}")
    for size in sizes:
        s, b = max(res[("sharp", size)]), max(res[("blurred", size)])
        print(f"{size}x{size}  sharp {s:7.1f} frames/s   blurred {b:7.1f} frames/s   blurred/sharp cost {s / b:5.2f}x")
        if size == 128:
            print(f"           10,000 blurred {size}x{size} frames: {10000 / b / 60:.1f} min at this rate")
    return 0


if __name__ == "__main__":
    sys.exit(main())
