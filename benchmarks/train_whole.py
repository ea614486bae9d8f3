"""Whole training runs at the quickstart's scale: wall time (compilation included) and test MAE per variant.

    python -m benchmarks.train_whole DATASET [--seeds 0,1,2] [--variants fp32,bf16+cl,bf16+cl+compile]

A kernel benchmark (benchmarks.train) measures steady-state steps; what a study pays is a whole
model: data loading, every epoch, evaluation, calibration and, for torch.compile, compilation.
Each (variant, seed) trains the quickstart's model on DATASET in its own process; the table
gives wall seconds, the ratio to the plain fp32 loop (same seed), and test MAE, so a faster
variant can be checked against the seed-to-seed spread of fp32.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

VARIANTS = {"fp32": ["train.precision=\"fp32\"", "train.channels_last=false"],
            "bf16+cl": ["train.precision=\"bf16\"", "train.channels_last=true"],
            "bf16+cl+compile": ["train.precision=\"bf16\"", "train.channels_last=true", "train.compile=true"]}
QUICKSTART = ["model.width=0.25", "train.epochs=12", "train.batch_size=32", "train.lr=1e-3", "train.warmup_epochs=1",
              "data.image_width=64", "data.image_height=64"]


def main(argv=None) -> int:
    """Train every (variant, seed), print wall-time ratios and MAE spread."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dataset")
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    a = ap.parse_args(argv)
    seeds = [int(s) for s in a.seeds.split(",")]
    variants = a.variants.split(",")
    res = {}
    with tempfile.TemporaryDirectory() as tmp:
        for seed in seeds:
            for v in variants:
                out = Path(tmp) / f"{v.replace('+', '_')}-{seed}"
                sets = QUICKSTART + VARIANTS[v] + [f"train.seed={seed}"]
                cmd = [sys.executable, "-m", "velnet.cli", "train", "--data", a.dataset, "--out", str(out), "--quiet"]
                cmd += sum([["--set", s] for s in sets], [])
                t0 = time.perf_counter()
                subprocess.run(cmd, check=True, capture_output=True)
                wall = time.perf_counter() - t0
                mae = json.loads((out / "summary.json").read_text())["mae_mps"]
                res[(v, seed)] = (wall, mae)
                print(f"{v:16s} seed {seed}: {wall:6.1f} s  test MAE {mae:.3f} m/s", flush=True)
    print("\nwhole-model training at the quickstart's scale (wall time includes loading, evaluation, compilation)")
    for v in variants:
        walls = [res[(v, s)][0] for s in seeds]
        ratios = [res[("fp32", s)][0] / res[(v, s)][0] for s in seeds] if "fp32" in variants else [float("nan")]
        maes = [res[(v, s)][1] for s in seeds]
        print(f"{v:16s} wall {np.mean(walls):6.1f} s  speed-up vs fp32 x{np.mean(ratios):.2f}  "
              f"test MAE {np.mean(maes):.3f} (min {min(maes):.3f}, max {max(maes):.3f}) m/s over seeds {seeds}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
