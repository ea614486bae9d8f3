"""What limits a motion-field network's reading: its field or its depth. Each part of its dense prediction swapped
for the truth, one at a time, on a labelled split, and the frame's estimate scored.

    python -m benchmarks.field_swap CKPT [CKPT ...] --data DIR [--split val] [--min-blur-px 3] [--noise-px 1,2,4]

Rows per checkpoint (the frame's estimate, MotionFieldNet.frame_estimate at sign temperature 0, before the prior's
shrinkage, whose scales were fitted to the network's own output): `network` (its field and depth), `true depth`
(its field, the true depth), `true field` (the true field, in the model's form: its lines through a global
shutter; its depth), `both` (the true field and depth through the model's own solve), `travel flipped` (a negative
control: the true field less twice its translation's part, from the labels' v and the true depth, so its lines are
those of the wrong relative sign of v and w; its depth: the rotation's sign must come out wrong). Each gives per
axis RMSE / zero-velocity RMSE (aligned as exp10 scores a global shutter: the six-vector or its negative, the nearer) and the
share of frames blurred by --min-blur-px or more whose rotation, and whose forward travel vz, have the true one's
sign with the estimate's own sign. The network's variance head weighs every row's equations. With --noise-px, rows
`true field + N px`: the true field's form with white Gaussian noise of N px a component and cell added (seeded),
the network's depth: how much field error the reading stands. Each checkpoint's line `field` gives the network's
field error (RMS over cells and components, px, in the model's form) beside the true field's RMS, and the slope and
correlation of the network's field on the truth (a field shrunk towards 0 reads a slower rotation), and the share of
frames whose predicted field is nearer the true field than the travel-flipped one (in the model's form: the
information the rotation's sign rests on). The validation split, never the test split, chooses what to build next.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

VARIANTS = ("network", "true depth", "true field", "both", "travel flipped")


def model_field(model, truth: torch.Tensor) -> torch.Tensor:
    """The true field of dense targets truth (N, 3, h, w) in the model's form (N, 2, h, w) px: its doubled-angle form
    where the model predicts the lines, else signed."""
    from velnet.ego_solve import doubled

    return doubled(truth[:, :2]) if bool(model.doubled_angle) else truth[:, :2]


def swapped(model, pred: torch.Tensor, truth: torch.Tensor, variant: str, noise_px: float = 0.0,
            seed: int = 0) -> torch.Tensor:
    """The dense prediction pred (N, 4, h, w) with the field (channels 0-1, in the model's form, plus white noise of
    noise_px a component where given) and/or log depth (2) of truth (N, 3, h, w: the signed field in px, the log
    depth) put in its place."""
    out = pred.clone()
    if variant in ("true field", "both", "travel flipped"):
        out[:, :2] = model_field(model, truth)
        if noise_px:
            gen = torch.Generator().manual_seed(seed)
            out[:, :2] += noise_px * torch.randn(out[:, :2].shape, generator=gen).to(out)
    if variant in ("true depth", "both"):
        out[:, 2:3] = truth[:, 2:3]
    return out


def share(hit: np.ndarray, moving: np.ndarray) -> float:
    """The share of frames `moving` (N,) bool where hit (N,) bool holds; NaN where none moves."""
    return float(hit[moving].mean()) if moving.any() else float("nan")


def main(argv: list[str] | None = None) -> int:
    """Swap each part for the truth, print a row per variant and checkpoint, then the means over checkpoints."""
    from benchmarks.decoder import sign_shares
    from benchmarks.ego_val import scores
    from velnet.checkpoint import model_from_checkpoint
    from velnet.data import load_split
    from velnet.field_losses import travel_flipped
    from velnet.inference import batched_forward, exposure_side, prepare
    from velnet.posterior import has_posterior, scored_prediction
    from velnet.train import with_dense

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoints", nargs="+")
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="val", choices=("train", "val", "test"))
    ap.add_argument("--min-blur-px", type=float, default=3.0)
    ap.add_argument("--noise-px", default="", help="comma-separated noise levels (px) added to the true field")
    args = ap.parse_args(argv)
    try:
        noises = [float(v) for v in args.noise_px.split(",") if v.strip()]
    except ValueError:
        raise SystemExit(f"--noise-px: comma-separated numbers, got '{args.noise_px}'") from None
    variants = [(v, 0.0) for v in VARIANTS] + [("true field", n) for n in noises]
    rows: dict[str, list] = {}
    for ck in args.checkpoints:
        model, cfg = model_from_checkpoint(ck)
        if not has_posterior(model):
            raise SystemExit(f"{ck}: not a motion-field model with a posterior solve")
        s = load_split(args.data, args.split, (cfg.data.image_height, cfg.data.image_width), cfg.data.target)
        truth, side = with_dense(s, cfg).dense, exposure_side(model, s.exposure_s)
        flipped = travel_flipped(model, truth, s.targets[:, :3], side)
        y, moving = s.targets.double().numpy(), s.labels.blur_px_max.to_numpy(float) >= args.min_blur_px
        prepare(model)
        with torch.no_grad():
            pred = batched_forward(model.trunk, s.images, 128)
        field = model_field(model, truth)
        p, t = pred[:, :2].double(), field.double()
        nearer = ((p - t).pow(2).mean(dim=(1, 2, 3)) < (p - model_field(model, flipped).double()).pow(2).mean(
            dim=(1, 2, 3))).numpy()
        slope, corr = float((p * t).sum() / (t * t).sum()), float(torch.corrcoef(torch.stack([p.flatten(),
                                                                                             t.flatten()]))[0, 1])
        print(f"{ck}  field error {float((p - t).pow(2).mean().sqrt()):.3f} px RMS, the true field "
              f"{float(t.pow(2).mean().sqrt()):.3f} px RMS ({'doubled-angle' if model.doubled_angle else 'signed'}"
              f" form, {field.shape[-2]}x{field.shape[-1]} cells); the network's on the truth: slope {slope:.3f}, "
              f"correlation {corr:.3f}; nearer the true field than the travel-flipped on {share(nearer, moving):.3f} "
              f"of frames")
        for variant, noise in variants:
            name = f"{variant} + {noise:g} px" if noise else variant
            with torch.no_grad():
                src = flipped if variant == "travel flipped" else truth
                est = model.frame_estimate(swapped(model, pred, src, variant, noise), side, 0.0)[0].double().numpy()
            ratio, _ = scores(scored_prediction(model, est, y), y, moving)
            rot = sign_shares(est, y, moving)[1]
            vz = share(np.sign(est[:, 2]) == np.sign(y[:, 2]), moving)
            rows.setdefault(name, []).append(np.append(ratio, [rot, vz]))
            print(f"{ck}  {name:10s} " + "  ".join(f"{t} {r:.3f}" for t, r in zip(cfg.data.target, ratio))
                  + f"  rotation sign {rot:.3f}  vz sign {vz:.3f} ({int(moving.sum())} frames)", flush=True)
    for variant, r in rows.items():
        m = np.mean(r, axis=0)
        print(f"mean of {len(r)}  {variant:10s} " + "  ".join(f"{v:.3f}" for v in m[:-2])
              + f"  rotation sign {m[-2]:.3f}  vz sign {m[-1]:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
