"""Score ego-motion checkpoints on a labelled split: per axis RMSE over zero velocity, and the six-vector's sign.

    python -m benchmarks.ego_val CKPT [CKPT ...] --data DIR [--split val] [--min-blur-px 3]

For comparing variants on the validation split before a study runs them (exp10's rows are on its test split).
A motion-field checkpoint is scored twice: its answer (the posterior, what `velnet predict` gives) and the frame's
own estimate before the prior (MotionFieldNet.frame_estimate). Signed as given: through a global shutter the sign
is the checkpoint's own, not aligned. The sign: the share of frames blurred by at least --min-blur-px whose
predicted six-vector points the true one's way (a dot product in the targets' units, as exp10's sign rows).
"""

from __future__ import annotations

import argparse

import numpy as np
import torch


def scores(pred: np.ndarray, y: np.ndarray, moving: np.ndarray) -> tuple[np.ndarray, float]:
    """(per-axis RMSE / zero-velocity RMSE (D,), the sign's share on frames `moving`) of pred, y (N, D)."""
    ratio = np.sqrt(((pred - y) ** 2).mean(axis=0)) / np.maximum(np.sqrt((y ** 2).mean(axis=0)), 1e-12)
    return ratio, float(((pred * y).sum(axis=1) > 0)[moving].mean()) if moving.any() else float("nan")


def answers(model, s) -> dict[str, np.ndarray]:
    """A checkpoint's answers (N, D) on a Split in target units: `answer` (what `velnet predict` gives) and, for a
    motion-field model, `frame` (its frame estimate before the prior)."""
    from velnet.inference import batched_forward, exposure_side, predict_batches, prepare
    from velnet.posterior import has_posterior

    out = {"answer": np.asarray(predict_batches(model, s.images, 128, exposure_s=s.exposure_s), np.float64)}
    if has_posterior(model):
        with torch.no_grad():
            prepare(model)
            dense = batched_forward(model.trunk, s.images, 128)
            out["frame"] = model.frame_estimate(dense, exposure_side(model, s.exposure_s))[0].double().numpy()
    return out


def main(argv: list[str] | None = None) -> int:
    """Load each checkpoint, predict the split, print a row per answer."""
    from velnet.checkpoint import model_from_checkpoint
    from velnet.data import load_split

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoints", nargs="+")
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="val", choices=("train", "val", "test"))
    ap.add_argument("--min-blur-px", type=float, default=3.0)
    args = ap.parse_args(argv)
    for ck in args.checkpoints:
        model, cfg = model_from_checkpoint(ck)
        s = load_split(args.data, args.split, (cfg.data.image_height, cfg.data.image_width), cfg.data.target)
        y, moving = s.targets.double().numpy(), s.labels.blur_px_max.to_numpy(float) >= args.min_blur_px
        for name, pred in answers(model, s).items():
            ratio, sign = scores(np.asarray(pred, np.float64), y, moving)
            print(f"{ck}  {name:6s}  " + "  ".join(f"{t} {r:.2f}" for t, r in zip(cfg.data.target, ratio))
                  + f"  sign {sign:.3f} ({int(moving.sum())} frames)", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
