"""What limits a motion-field network's reading: its field or its depth. Each part of its dense prediction swapped
for the truth, one at a time, on a labelled split, and the frame's estimate scored.

    python -m benchmarks.field_swap CKPT [CKPT ...] --data DIR [--split val] [--min-blur-px 3]

Rows per checkpoint (the frame's estimate, MotionFieldNet.frame_estimate at sign temperature 0, before the prior's
shrinkage, whose scales were fitted to the network's own output): `network` (its field and depth), `true depth`
(its field, the true depth), `true field` (the true field, in the model's form: its lines through a global
shutter; its depth), `both` (the true field and depth through the model's own solve). Each gives per axis RMSE /
zero-velocity RMSE (aligned as exp10 scores a global shutter: the six-vector or its negative, the nearer) and the
share of frames blurred by --min-blur-px or more whose rotation, and whose forward travel vz, have the true one's
sign with the estimate's own sign. The network's variance head weighs every row's equations. The validation split,
never the test split, chooses what to build next.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

VARIANTS = ("network", "true depth", "true field", "both")


def swapped(model, pred: torch.Tensor, truth: torch.Tensor, variant: str) -> torch.Tensor:
    """The dense prediction pred (N, 4, h, w) with the field (channels 0-1) and/or log depth (2) of truth (N, 3, h, w:
    the signed field in px, the log depth) put in its place; the field in the model's form (doubled-angle where the
    model predicts the lines)."""
    from velnet.ego_solve import doubled

    out = pred.clone()
    if variant in ("true field", "both"):
        out[:, :2] = doubled(truth[:, :2]) if bool(model.doubled_angle) else truth[:, :2]
    if variant in ("true depth", "both"):
        out[:, 2:3] = truth[:, 2:3]
    return out


def main(argv: list[str] | None = None) -> int:
    """Swap each part for the truth, print a row per variant and checkpoint, then the means over checkpoints."""
    from benchmarks.decoder import sign_shares
    from velnet.checkpoint import model_from_checkpoint
    from velnet.data import load_split
    from velnet.inference import batched_forward, exposure_side, prepare
    from velnet.posterior import has_posterior, scored_prediction
    from velnet.train import with_dense

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoints", nargs="+")
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="val", choices=("train", "val", "test"))
    ap.add_argument("--min-blur-px", type=float, default=3.0)
    args = ap.parse_args(argv)
    rows: dict[str, list] = {}
    for ck in args.checkpoints:
        model, cfg = model_from_checkpoint(ck)
        if not has_posterior(model):
            raise SystemExit(f"{ck}: not a motion-field model with a posterior solve")
        s = load_split(args.data, args.split, (cfg.data.image_height, cfg.data.image_width), cfg.data.target)
        truth = with_dense(s, cfg).dense
        y, moving = s.targets.double().numpy(), s.labels.blur_px_max.to_numpy(float) >= args.min_blur_px
        prepare(model)
        with torch.no_grad():
            pred = batched_forward(model.trunk, s.images, 128)
        side = exposure_side(model, s.exposure_s)
        for variant in VARIANTS:
            with torch.no_grad():
                est = model.frame_estimate(swapped(model, pred, truth, variant), side, 0.0)[0].double().numpy()
            aligned = scored_prediction(model, est, y)
            ratio = np.sqrt(((aligned - y) ** 2).mean(axis=0)) / np.sqrt((y ** 2).mean(axis=0))
            rot = sign_shares(est, y, moving)[1]
            vz = float((np.sign(est[:, 2]) == np.sign(y[:, 2]))[moving].mean())
            rows.setdefault(variant, []).append(np.append(ratio, [rot, vz]))
            print(f"{ck}  {variant:10s} " + "  ".join(f"{t} {r:.3f}" for t, r in zip(cfg.data.target, ratio))
                  + f"  rotation sign {rot:.3f}  vz sign {vz:.3f} ({int(moving.sum())} frames)", flush=True)
    for variant, r in rows.items():
        m = np.mean(r, axis=0)
        print(f"mean of {len(r)}  {variant:10s} " + "  ".join(f"{v:.3f}" for v in m[:-2])
              + f"  rotation sign {m[-2]:.3f}  vz sign {m[-1]:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
